"""The privileged teacher's imitation term (`scannav.agent.teacher`, `PPOConfig.imitation_coef`,
`scannav train --imitate`): the hand-computed loss, the paper's loss unchanged at c_im = 0, labels that
are the route follower's actions at the poses the env reported, on one course and on generated courses
whose sub-envs change course, a pull toward the teacher that PPO alone does not give, the decay
schedule, and the CLI with its refusals."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from scannav import runs
from scannav.agent.config import NetworkConfig, PPOConfig, TrainConfig
from scannav.agent.networks import ActorCritic
from scannav.agent.ppo import PPOBatch, imitation_loss, ppo_loss, ppo_update
from scannav.agent.rollout import RolloutCollector
from scannav.agent.teacher import RouteTeacher
from scannav.agent.trainer import Trainer
from scannav.cli import main
from scannav.config import WorldConfig
from scannav.env.config import EnvConfig
from scannav.env.procgen_env import ProcgenEnvConfig, ProcgenVectorEnv
from scannav.env.vector_env import ScanNavVectorEnv
from scannav.eval.scripted import MoverAwareFollower, RouteFollower

SMALL = NetworkConfig(conv1_channels=8, conv2_channels=8, hidden_units=32)
FLIGHT = WorldConfig().flight


def test_imitation_loss_by_hand():
    """Row 1: gas 0.5 vs 0 (0.25), rotation 1.3 vs a teacher at the bound 1 (clipped to the same action: 0),
    elevation -0.2 vs -1 (0.64) -> 0.89. Row 2: gas -1.5 vs -1 (0), rotation 0.9 vs 1 (0.01), elevation
    2 vs 0 (4) -> 4.01. Mean 2.45."""
    mean = torch.tensor([[0.5, 1.3, -0.2], [-1.5, 0.9, 2.0]])
    teacher = torch.tensor([[0.0, 1.0, -1.0], [-1.0, 1.0, 0.0]])
    assert float(imitation_loss(mean, teacher)) == pytest.approx(2.45)
    # A mean beyond the bound on the other side of the teacher is pulled all the way.
    assert float(imitation_loss(torch.tensor([[1.5, 0.0, 0.0]]), torch.tensor([[-1.0, 0.0, 0.0]]))) == pytest.approx(6.25)


def _batch(n=16, seed=0):
    from gymnasium import spaces

    obs_space = spaces.Dict({"depth": spaces.Box(0.0, 10.0, (64, 64, 1), np.float32)})
    act_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
    torch.manual_seed(seed)
    model = ActorCritic(obs_space, act_space, SMALL)
    g = torch.Generator().manual_seed(seed)
    batch = PPOBatch(obs={"depth": torch.rand(n, 64, 64, 1, generator=g) * 10}, actions=torch.randn(n, 3, generator=g),
                     logprobs=torch.randn(n, generator=g) - 3, means=torch.randn(n, 3, generator=g) * 0.1,
                     log_std=torch.full((3,), -0.5), advantages=torch.randn(n, generator=g),
                     returns=torch.randn(n, generator=g), values=torch.randn(n, generator=g),
                     teacher_actions=torch.rand(n, 3, generator=g) * 2 - 1)
    return model, batch


def test_zero_coefficient_is_the_papers_loss_and_a_positive_one_adds_the_term():
    model, batch = _batch()
    idx = torch.arange(batch.size)
    cfg = PPOConfig()
    paper, parts = ppo_loss(model, dataclasses.replace(batch, teacher_actions=None), idx, 1.0, cfg)
    zero, _ = ppo_loss(model, batch, idx, 1.0, cfg, imitation_coef=0.0)
    assert torch.equal(paper, zero) and parts["im"] is None
    with torch.no_grad():
        want = imitation_loss(model.policy(batch.obs), batch.teacher_actions)
    _, parts = ppo_loss(model, batch, idx, 1.0, cfg, imitation_coef=0.0)  # logged, not added
    assert parts["im"] == pytest.approx(float(want), rel=1e-5)
    with_im, parts = ppo_loss(model, batch, idx, 1.0, cfg, imitation_coef=0.7)
    assert parts["im"] == pytest.approx(float(want), rel=1e-5)
    assert float(with_im) == pytest.approx(float(paper) + 0.7 * float(want), rel=1e-5)


def _labels_match_followers(collector, envs, info, followers_of, steps, rng):
    """Step with random actions; before each step the teacher's labels must equal fresh followers' actions at
    the poses the env last reported (``info``)."""
    checked = 0
    for _ in range(steps):
        got, w = collector.teacher(None)
        assert np.all(w == 1.0)
        for i in range(envs.num_envs):
            want = followers_of(i).act_pose(np.asarray(info["pos_world_m"][i]), float(info["yaw_rad"][i]))
            np.testing.assert_allclose(got[i], want, atol=1e-6, err_msg=f"sub-env {i}")
            checked += 1
        _, _, _, _, info = envs.step(rng.uniform(-1, 1, (envs.num_envs, 3)).astype(np.float32))
    return checked


@pytest.mark.parametrize("course", ["static", "dynamic"])
def test_labels_are_the_route_followers_actions_at_the_reported_poses(course):
    envs = ScanNavVectorEnv(course, num_envs=3, config=EnvConfig(obs_mode="depth"))
    collector = RolloutCollector(envs, ("collision",), 0.99, False, teacher=RouteTeacher(envs))
    _, info = envs.reset(seed=5)
    if course == "static":
        def followers_of(i):
            return RouteFollower(envs.course.route_m, FLIGHT)
    else:  # moving walls and nets: the follower that holds for them, reading drone i's mover state
        fs = [MoverAwareFollower(envs.course, envs.task.world, FLIGHT, index=i) for i in range(3)]
        def followers_of(i):
            return fs[i]
    assert _labels_match_followers(collector, envs, info, followers_of, 40, np.random.default_rng(0)) == 120


def test_labels_follow_each_sub_env_onto_its_next_generated_course():
    """Random actions end episodes fast; a pool of 2 refreshed every episode moves sub-envs onto new courses,
    and each label is still the follower of the course that sub-env flies now."""
    envs = ProcgenVectorEnv(3, config=EnvConfig(obs_mode="depth"),
                            procgen=ProcgenEnvConfig(seed=3, pool_size=2, refresh_every_episodes=1))
    collector = RolloutCollector(envs, ("collision",), 0.99, False, teacher=RouteTeacher(envs))
    _, info = envs.reset(seed=1)
    seen = {c.name for c in envs.task.courses}

    def followers_of(i):
        seen.add(envs.task.courses[i].name)
        return MoverAwareFollower(envs.task.courses[i], envs.task.tasks[i].world, FLIGHT)

    _labels_match_followers(collector, envs, info, followers_of, 120, np.random.default_rng(1))
    assert len(seen) >= 5, seen  # the check ran across course changes


def test_rollout_records_one_label_per_observation():
    envs = ScanNavVectorEnv("static", num_envs=2, config=EnvConfig(obs_mode="depth"))
    cfg = TrainConfig(seed=0, total_env_steps=10**6, torch_threads=1, network=SMALL,
                      ppo=PPOConfig(horizon_steps=8, imitation_coef=1.0))
    tr = Trainer(envs, cfg, None)
    tr.collector.reset(3)
    _, info = envs.reset(seed=3)  # the collector's reset, redone to read the start poses
    rollout, _ = tr.collector.collect(tr.model, tr.rng, 8)
    assert rollout.teacher_actions.shape == (8, 2, 3) and torch.equal(rollout.teacher_weights, torch.ones(8, 2))
    rf = RouteFollower(envs.course.route_m, FLIGHT)
    for i in range(2):
        np.testing.assert_allclose(rollout.teacher_actions[0, i].numpy(),
                                   rf.act_pose(info["pos_world_m"][i], float(info["yaw_rad"][i])), atol=1e-6)
    batch = rollout.to_batch(0.99, 0.95)
    assert batch.teacher_actions.shape == (16, 3)
    assert torch.equal(batch.teacher_actions[:2], rollout.teacher_actions[0])


def _imitation_after(coef: float, updates: int) -> tuple[float, float]:
    """Imitation loss on one labelled rollout (static course, 4 envs x 32 steps of the initial policy) before
    and after ``updates`` PPO updates on that same rollout with c_im = ``coef``."""
    envs = ScanNavVectorEnv("static", num_envs=4, config=EnvConfig(obs_mode="depth"))
    cfg = TrainConfig(seed=1, total_env_steps=10**6, torch_threads=1, network=SMALL,
                      ppo=PPOConfig(horizon_steps=32, imitation_coef=1.0, learning_rate=1e-3))
    tr = Trainer(envs, cfg, None)
    tr.collector.reset(11)
    rollout, _ = tr.collector.collect(tr.model, tr.rng, 32)
    batch = rollout.to_batch(0.99, 0.95)

    def loss() -> float:
        with torch.no_grad():
            return float(imitation_loss(tr.model.policy(batch.obs), batch.teacher_actions))

    before, rng = loss(), np.random.default_rng(0)
    for _ in range(updates):
        ppo_update(tr.model, tr.optimizer, batch, 1.0, cfg.ppo, rng, imitation_coef=coef)
    return before, loss()


def test_the_term_pulls_the_policy_toward_the_teacher():
    """30 updates (480 Adam steps) on one labelled rollout: with c_im = 1 the imitation loss falls under 60% of
    its start and under 60% of what PPO alone leaves (c_im = 0, same seed and data). Measured (AMD EPYC, AVX2):
    1.87 -> 0.73 with the term, 1.84 without (0.39 and 0.98 of the start)."""
    (b1, with_im), (b0, without) = _imitation_after(1.0, 30), _imitation_after(0.0, 30)
    assert b1 == b0
    assert with_im < 0.6 * b1 and with_im < 0.6 * without, (b1, with_im, without)


def test_decay_schedule_by_hand(tmp_path):
    """c_im (1 - n / N) with n the steps collected before the update: 2 envs x 16 steps, N = 96."""
    from fake_env import make_envs

    envs = ScanNavVectorEnv("tiny", num_envs=2, config=EnvConfig(obs_mode="depth"))
    cfg = TrainConfig(seed=0, total_env_steps=128, torch_threads=1, network=SMALL,
                      ppo=PPOConfig(horizon_steps=16, update_epochs=1, imitation_coef=0.6, imitation_decay_steps=96))
    stats = Trainer(envs, cfg, None).train()
    assert [s.imitation_coef for s in stats] == pytest.approx([0.6 * max(0.0, 1 - n / 96) for n in (32, 64, 96, 128)])
    assert all(s.imitation_loss is not None and np.isfinite(s.imitation_loss) for s in stats)
    with pytest.raises(ValueError, match="RouteTeacher needs a native scannav vector env"):
        Trainer(make_envs(2), cfg, tmp_path / "x")
    assert not (tmp_path / "x").exists()


def test_bad_coefficients_and_collectors_are_refused(tmp_path):
    with pytest.raises(ValueError, match="imitation_coef must be >= 0"):
        PPOConfig(imitation_coef=-0.1)
    with pytest.raises(ValueError, match="imitation_decay_steps must be >= 0"):
        PPOConfig(imitation_decay_steps=-5)
    envs = ScanNavVectorEnv("tiny", num_envs=2, config=EnvConfig(obs_mode="depth"))
    cfg = TrainConfig(seed=0, torch_threads=1, network=SMALL, ppo=PPOConfig(imitation_coef=1.0))
    with pytest.raises(ValueError, match="needs the local rollout collector"):
        Trainer(envs, cfg, tmp_path / "r", collector=RolloutCollector(envs, ("collision",), 0.99, False))
    assert not (tmp_path / "r").exists()


ARGS = ["--course", "tiny", "--obs", "depth", "--envs", "2", "--horizon", "32", "--threads", "1", "--no-progress"]


def test_cli_flags_reach_the_run_and_bad_uses_are_refused(tmp_path, capsys):
    rd = str(tmp_path)
    assert main(["train", *ARGS, "--total-steps", "128", "--imitate", "0.5", "--imitate-decay-steps", "1000",
                 "--imitate-when", "unsafe", "--name", "r", "--runs-dir", rd]) == 0
    ppo = runs.read_run_config(tmp_path / "r")["train"]["ppo"]
    assert ppo["imitation_coef"] == 0.5 and ppo["imitation_decay_steps"] == 1000 and ppo["imitation_only_unsafe"]
    assert ppo["imitation_label"] == "route"
    # --imitate-label nearest-safe implies --imitate-when unsafe.
    assert main(["train", *ARGS, "--total-steps", "128", "--imitate", "2", "--imitate-label", "nearest-safe",
                 "--name", "ns", "--runs-dir", rd, "--no-progress"]) == 0
    ppo_ns = runs.read_run_config(tmp_path / "ns")["train"]["ppo"]
    assert ppo_ns["imitation_label"] == "nearest_safe" and ppo_ns["imitation_only_unsafe"]
    assert ppo_ns["imitation_stall_gain_m"] == 0.0
    assert main(["train", *ARGS, "--total-steps", "128", "--imitate", "2", "--imitate-label", "nearest-safe",
                 "--imitate-stall", "0.3", "--name", "st", "--runs-dir", rd, "--no-progress"]) == 0
    assert runs.read_run_config(tmp_path / "st")["train"]["ppo"]["imitation_stall_gain_m"] == 0.3
    before = sorted(p.name for p in (tmp_path / "r" / "checkpoints").iterdir())
    for argv, msg in (
        (["--resume", "--imitate", "1.0", "--name", "r"], "--imitate, --imitate-when, --imitate-label,"),
        (["--resume", "--imitate-stall", "0.3", "--name", "r"], "belong to a fresh run"),
        ([*ARGS, "--imitate", "1", "--imitate-stall", "0.3", "--name", "n7"], "--imitate-stall needs --imitate-label"),
        ([*ARGS, "--imitate", "1", "--imitate-label", "nearest-safe", "--imitate-stall", "-0.1", "--name", "n8"],
         "--imitate-stall must be >= 0"),
        (["--resume", "--imitate-label", "nearest-safe", "--name", "r"], "belong to a fresh run"),
        ([*ARGS, "--imitate", "-1", "--name", "n1"], "imitation_coef must be >= 0"),
        ([*ARGS, "--imitate-decay-steps", "100", "--name", "n2"], "--imitate-movers need --imitate C"),
        ([*ARGS, "--imitate-when", "unsafe", "--name", "n4"], "--imitate-movers need --imitate C"),
        ([*ARGS, "--imitate-label", "nearest-safe", "--name", "n5"], "--imitate-movers need --imitate C"),
        ([*ARGS, "--imitate", "1", "--imitate-label", "nearest-safe", "--imitate-when", "always", "--name", "n6"],
         "cannot be combined with --imitate-when always"),
        ([*ARGS, "--imitate", "1", "--backend", "ray", "--name", "n3"], "--imitate needs --backend local"),
    ):
        assert main(["train", *argv, "--total-steps", "128", "--runs-dir", rd, "--no-progress"]) == 2, argv
        assert msg in capsys.readouterr().err, argv
    assert sorted(p.name for p in (tmp_path / "r" / "checkpoints").iterdir()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ns", "r", "st"]  # the refused runs wrote no folder


def _corridor_follower():
    """The corridor's follower on a 1-drone world: walls' inner faces at y = +-1.5 m, floor z = 0, 12 m long."""
    from scannav.world.course_yaml import load_course
    from scannav.world.world import WorldBatch

    course = load_course("corridor")
    return MoverAwareFollower(course, WorldBatch(course, WorldConfig(), 1), FLIGHT)


def test_held_action_clearance_by_closed_form():
    """At (2, 0.9, 1.5) heading +x the side wall is 0.6 m away all the way down the corridor; heading +y at
    0.1 m per action (gas -2/3), 1 action ends 0.5 m from it, 5 actions 0.1 m; hovering at the centre, 1.5 m
    (walls and floor)."""
    from scannav.agent.teacher import held_action_clearance_m

    f = _corridor_follower()
    p = np.array([2.0, 0.9, 1.5])
    assert held_action_clearance_m(f, p, 0.0, np.array([1.0, 0.0, 0.0]), 5) == pytest.approx(0.6)
    slow = np.array([-2.0 / 3.0, 0.0, 0.0])
    assert held_action_clearance_m(f, p, np.pi / 2, slow, 1) == pytest.approx(0.5)
    assert held_action_clearance_m(f, p, np.pi / 2, slow, 5) == pytest.approx(0.1)
    assert held_action_clearance_m(f, np.array([2.0, 0.0, 1.5]), 0.0, np.array([-1.0, 0.0, 0.0]), 5) == pytest.approx(1.5)


def test_unsafe_mode_labels_only_where_the_policys_action_would_collide():
    envs = ScanNavVectorEnv("corridor", num_envs=2, config=EnvConfig(obs_mode="depth"))
    teacher = RouteTeacher(envs, only_when_unsafe=True)
    envs.reset(seed=0)
    envs.task.world.pos_world_m[:] = [[2.0, 0.0, 1.5], [2.0, 0.9, 1.5]]
    envs.task.world.yaw_rad[:] = [0.0, np.pi / 2]
    labels, w = teacher(np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]], dtype=np.float32))
    assert w.tolist() == [0.0, 1.0]  # straight down the middle: 1.5 m clear; full gas at the wall: into it
    rf = RouteFollower(envs.course.route_m, FLIGHT)
    np.testing.assert_allclose(labels[1], rf.act_pose(np.array([2.0, 0.9, 1.5]), np.pi / 2), atol=1e-6)
    with pytest.raises(ValueError, match="needs the policy's actions"):
        teacher(None)
    with pytest.raises(ValueError, match="horizon_steps must be >= 1"):
        RouteTeacher(envs, horizon_steps=0)
    # Moving walls and nets: the weights are still 0 or 1, and some states are judged unsafe.
    dyn = ScanNavVectorEnv("dynamic", num_envs=3, config=EnvConfig(obs_mode="depth"))
    t_dyn, rng, seen = RouteTeacher(dyn, only_when_unsafe=True), np.random.default_rng(2), []
    dyn.reset(seed=4)
    for _ in range(30):
        a = np.tile([1.0, 0.0, 0.0], (3, 1)).astype(np.float32)
        seen.append(t_dyn(a)[1])
        dyn.step(rng.uniform(-1, 1, (3, 3)).astype(np.float32))
    seen = np.concatenate(seen)
    assert set(np.unique(seen)) <= {0.0, 1.0} and 0 < seen.mean() < 1


def test_weighted_loss_by_hand():
    """Per-sample losses 0.89 and 4.01 (test_imitation_loss_by_hand), weights 0 and 1: (0 + 4.01) / 2."""
    mean = torch.tensor([[0.5, 1.3, -0.2], [-1.5, 0.9, 2.0]])
    teacher = torch.tensor([[0.0, 1.0, -1.0], [-1.0, 1.0, 0.0]])
    assert float(imitation_loss(mean, teacher, weights=torch.tensor([0.0, 1.0]))) == pytest.approx(2.005)


PILLAR_HALL = """
name: pillar_hall
bounds: {lo: [0.0, -3.0, 0.0], hi: [12.0, 3.0, 3.0]}
elements:
  - {type: floor, name: floor}
  - {type: boundary_walls, name: walls}
  - {type: cylinder, name: pillar, center: [6.0, 0.0, 1.5], radius: 0.6, height: 3.0}
  - {type: sign, name: goal_sign, center: [11.95, 0.0, 1.5], width: 1.2, height: 1.0, thickness: 0.1}
areas:
  - {name: area1, lo: [0.0, -3.0, 0.0], hi: [6.0, 3.0, 3.0]}
  - {name: area2, lo: [6.0, -3.0, 0.0], hi: [12.0, 3.0, 3.0]}
start: {lo: [0.7, -0.3, 1.2], hi: [1.3, 0.3, 1.8], yaw_deg: 0}
goal: {lo: [10.4, -0.6, 0.9], hi: [11.4, 0.6, 2.1]}
route: [[1.0, 0.0, 1.5], [4.0, -1.8, 1.5], [8.0, -1.8, 1.5], [10.9, 0.0, 1.5]]
"""


def test_nearest_safe_label_by_hand_in_the_corridor():
    """At (2, 0.9, 1.5) heading +x, 0.6 m from the left wall, hard left at full gas ([1, 1, 0]) hits the wall
    within 3 actions. Of the 5^3 grid, [1, 0, 0] (straight on, 0.6 m clear, 1.8 m of route gained: the most) is
    the nearest safe action: [1, 0.5, 0] reaches y = 0.9 + 0.6 (sin 0.25 + sin 0.5 + sin 0.75) = 1.75 > 1.5,
    and every slower left turn ends nearer the wall than 0.45 m or is farther from [1, 1, 0] than 1."""
    from scannav.agent.teacher import candidate_actions, held_action_clearance_m, nearest_safe_action

    f = _corridor_follower()
    p, student = np.array([2.0, 0.9, 1.5]), np.array([1.0, 1.0, 0.0])
    assert held_action_clearance_m(f, p, 0.0, student, 3) < 0.45
    label = nearest_safe_action(f, p, 0.0, student, candidate_actions(), 3, 0.45)
    np.testing.assert_allclose(label, [1.0, 0.0, 0.0])
    # Facing the wall 0.6 m away, every moving action comes within 0.45 m: the only safe label is a hover.
    label = nearest_safe_action(f, p, np.pi / 2, student, candidate_actions(), 3, 0.45)
    assert label[0] == -1.0
    assert held_action_clearance_m(f, p, np.pi / 2, label, 3) >= 0.45
    with pytest.raises(ValueError, match="levels must be >= 2"):
        candidate_actions(1)


def test_nearest_safe_label_keeps_the_policys_side_of_a_pillar(tmp_path):
    """The route passes a pillar (radius 0.6 m at x = 6) on the right; a drone at (4, 0.3, 1.5) heading +x that
    turns gently left ([1, 0.2, 0]: 0.11 m clear after 3 actions) is corrected to the nearest safe left turn
    [1, 0.5, 0], not sent across the pillar's front to the route's side as the route follower's label does."""
    from scannav.agent.teacher import candidate_actions, held_action_clearance_m, nearest_safe_action
    from scannav.world.course_yaml import load_course
    from scannav.world.world import WorldBatch

    path = tmp_path / "pillar_hall.yaml"
    path.write_text(PILLAR_HALL)
    course = load_course(str(path))
    f = MoverAwareFollower(course, WorldBatch(course, WorldConfig(), 1), FLIGHT)
    p, student = np.array([4.0, 0.3, 1.5]), np.array([1.0, 0.2, 0.0])
    assert held_action_clearance_m(f, p, 0.0, student, 3) < 0.45
    assert held_action_clearance_m(f, p, 0.0, np.array([1.0, 0.0, 0.0]), 3) < 0.45  # straight on: into it
    label = nearest_safe_action(f, p, 0.0, student, candidate_actions(), 3, 0.45)
    np.testing.assert_allclose(label, [1.0, 0.5, 0.0])
    assert held_action_clearance_m(f, p, 0.0, label, 3) >= 0.45
    assert f.act_pose(p, 0.0)[1] < 0  # the route's label turns right, across the pillar's front


def test_nearest_safe_teacher_on_generated_courses():
    """Perturbed route-follower flights on generated courses: where the policy's action is unsafe, the
    nearest-safe label is safe to hold whenever any grid action is, and is nearer the policy's action than
    the route follower's label is; elsewhere the weight is 0."""
    from scannav.agent.teacher import candidate_actions, held_action_clearance_m, held_actions_clearance_m

    envs = ProcgenVectorEnv(4, config=EnvConfig(obs_mode="depth"),
                            procgen=ProcgenEnvConfig(seed=3, difficulty=0.7))
    ns = RouteTeacher(envs, only_when_unsafe=True, label="nearest_safe")
    route = RouteTeacher(envs, only_when_unsafe=True)
    envs.reset(seed=1)
    rng, grid, d_ns, d_route, checked = np.random.default_rng(0), candidate_actions(), [], [], 0
    for _ in range(60):
        lr, _ = route(np.zeros((4, 3), np.float32))
        a = np.clip(lr + rng.normal(0.0, 0.5, (4, 3)), -1, 1).astype(np.float32)
        lab, w = ns(a)
        lab_r, w_r = route(a)
        np.testing.assert_array_equal(w, w_r)
        for i in np.flatnonzero(w):
            f = MoverAwareFollower(envs.task.courses[i], envs.task.tasks[i].world, FLIGHT)
            pos, yaw = envs.task.world.pos_world_m[i].copy(), float(envs.task.world.yaw_rad[i])
            if held_actions_clearance_m(f, pos, yaw, grid, 3)[0].max() >= ns.margin_m:
                assert held_action_clearance_m(f, pos, yaw, lab[i], 3) >= ns.margin_m
                checked += 1
            d_ns.append(np.abs(lab[i] - a[i]).mean())
            d_route.append(np.abs(lab_r[i] - a[i]).mean())
        np.testing.assert_array_equal(lab[w == 0], lab_r[w == 0])
        envs.step(a)
    assert checked >= 10, checked
    assert np.mean(d_ns) < 0.85 * np.mean(d_route), (np.mean(d_ns), np.mean(d_route))


def test_nearest_safe_teacher_flies_the_dynamic_course_whatever_the_movers_phase():
    """The labels on the dynamic course are worth learning: flown as a pilot, the teacher reaches the goal from
    the start with the movers' phases drawn (measured 60 of 60), where on the static course's route, which
    crosses moving wall 1 where it is open 3 actions in 18, it waited there for good (8 of 20 reached the goal;
    here 2 of 8)."""
    from course_helpers import fly_privileged, teacher_pilot

    from scannav.world.course_yaml import load_course

    dyn = load_course("dynamic")
    old = dataclasses.replace(dyn, route_m=load_course("static").route_m)
    pilot = teacher_pilot()
    new_runs = [fly_privileged(dyn, 400, pilot, np.random.default_rng(k))[0] for k in range(12)]
    old_runs = [fly_privileged(old, 400, pilot, np.random.default_rng(k))[0] for k in range(8)]
    assert new_runs.count("ok") >= 11, new_runs
    assert old_runs.count("ok") <= 6 and "timeout" in old_runs, old_runs


def test_stalled_policy_is_labelled_only_where_the_way_on_is_open():
    """Hovering (gas -1) in the corridor's middle at (2, 0, 1.5) heading +x is safe (1.5 m clear) but gains no
    route: with stall_gain_m = 0.3 the label counts, and it gains at least half of full gas's 3 x 0.6 = 1.8 m (the
    best) and at least 2 x 0.3 m. Full gas there is neither unsafe nor stalled. With stall_gain_m = 1.0 no action
    gains the 2 m asked for, so the hover stays PPO's choice; facing the wall 0.6 m away every safe action is a
    turn or a hover that gains nothing, so there is no label either."""
    from scannav.agent.teacher import STALL_FACTOR, held_actions_clearance_m, route_gain_m

    envs = ScanNavVectorEnv("corridor", num_envs=3, config=EnvConfig(obs_mode="depth"))
    teacher = RouteTeacher(envs, only_when_unsafe=True, label="nearest_safe", stall_gain_m=0.3)
    plain = RouteTeacher(envs, only_when_unsafe=True, label="nearest_safe")
    envs.reset(seed=0)
    pos = np.array([[2.0, 0.0, 1.5], [2.0, 0.0, 1.5], [2.0, 0.9, 1.5]])
    envs.task.world.pos_world_m[:] = pos
    envs.task.world.yaw_rad[:] = [0.0, 0.0, np.pi / 2]
    hover, full = [-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]
    student = np.array([hover, full, hover], dtype=np.float32)
    labels, w = teacher(student)
    assert w.tolist() == [1.0, 0.0, 0.0]
    assert plain(student)[1].tolist() == [0.0, 0.0, 0.0]  # without the stall test: never unsafe here
    f = teacher._follower(envs.task, 0)
    clear, end = held_actions_clearance_m(f, pos[0], 0.0, labels[0], 3)
    gain = float(route_gain_m(f, pos[0], end)[0])
    assert clear[0] >= 0.45 and labels[0][0] > -1.0
    assert gain >= 0.5 * 1.8 - 1e-9 and gain >= STALL_FACTOR * 0.3
    assert teacher.take_counts() == {"labels": 3, "unsafe": 0, "stalled": 1, "mover_zone": 0}
    assert teacher.counts == {"labels": 0, "unsafe": 0, "stalled": 0, "mover_zone": 0}
    strict = RouteTeacher(envs, only_when_unsafe=True, label="nearest_safe", stall_gain_m=1.0)
    assert strict(student)[1].tolist() == [0.0, 0.0, 0.0]
    for bad, msg in ((dict(stall_gain_m=-0.1), "stall_gain_m must be >= 0"),
                     (dict(stall_gain_m=0.3, label="route"), "needs label='nearest_safe'")):
        with pytest.raises(ValueError, match=msg):
            RouteTeacher(envs, only_when_unsafe=True, **{"label": "nearest_safe", **bad})
    with pytest.raises(ValueError, match="imitation_stall_gain_m must be >= 0"):
        PPOConfig(imitation_coef=1.0, imitation_only_unsafe=True, imitation_stall_gain_m=0.3)


def test_trainer_logs_the_teachers_shares(tmp_path):
    """A short nearest-safe run with the stall test logs the share of labels that counted for each reason."""
    from scannav.agent.config import TrainConfig

    envs = ScanNavVectorEnv("tiny", num_envs=2, config=EnvConfig(obs_mode="depth"))
    ppo = PPOConfig(horizon_steps=32, imitation_coef=1.0, imitation_only_unsafe=True, imitation_label="nearest_safe",
                    imitation_stall_gain_m=0.3)
    trainer, seen = Trainer(envs, TrainConfig(total_env_steps=64, network=SMALL, ppo=ppo, torch_threads=1)), []
    trainer.train(num_updates=1, callback=seen.append)
    metrics = seen[0]
    assert 0.0 <= metrics["charts/teacher_unsafe_share"] <= 1.0
    assert 0.0 < metrics["charts/teacher_stall_share"] <= 1.0  # an untrained policy hovers and wanders


def test_nearest_safe_needs_unsafe_mode():
    envs = ScanNavVectorEnv("corridor", num_envs=1, config=EnvConfig(obs_mode="depth"))
    with pytest.raises(ValueError, match="needs only_when_unsafe=True"):
        RouteTeacher(envs, label="nearest_safe")
    with pytest.raises(ValueError, match="label must be one of"):
        RouteTeacher(envs, only_when_unsafe=True, label="nearest")
    with pytest.raises(ValueError, match="needs imitation_only_unsafe=True"):
        PPOConfig(imitation_coef=1.0, imitation_label="nearest_safe")
    with pytest.raises(ValueError, match="imitation_label must be"):
        PPOConfig(imitation_label="safe")


def test_clearance_cutoff_leaves_out_only_what_cannot_matter():
    """With ``cutoff_m`` the far static primitives are left out: on generated courses (movers included) every
    clearance below the cutoff equals the full query's bit for bit, and every other one stays at or above it."""
    from scannav.agent.teacher import candidate_actions, held_actions_clearance_m
    from scannav.world.procgen import generate_course
    from scannav.world.world import WorldBatch

    rng, grid, below, above = np.random.default_rng(5), candidate_actions(), 0, 0
    for seed in range(6):
        course = generate_course(seed, 0.8)
        f = MoverAwareFollower(course, WorldBatch(course, WorldConfig(), 1), FLIGHT)
        for s in rng.uniform(0.0, 1.0, 8) * (len(course.route_m) - 1):
            k = int(s)
            pos = course.route_m[k] + (s - k) * (course.route_m[min(k + 1, len(course.route_m) - 1)] - course.route_m[k])
            pos = pos + rng.normal(0.0, 0.3, 3)
            yaw = float(rng.uniform(-np.pi, np.pi))
            full, end_full = held_actions_clearance_m(f, pos, yaw, grid, 3)
            cut, end_cut = held_actions_clearance_m(f, pos, yaw, grid, 3, cutoff_m=0.45)
            np.testing.assert_array_equal(end_cut, end_full)
            lo = full < 0.45
            np.testing.assert_array_equal(cut[lo], full[lo])
            assert np.all(cut[~lo] >= 0.45)
            below, above = below + int(lo.sum()), above + int((~lo).sum())
    assert below > 100 and above > 100, (below, above)
