"""The auxiliary mover task: privileged labels, the head, its loss and the CLI.

Independent truth: the label of a hovering drone beside the dynamic course's sliding wall is the wall's
axis times its direction rotated into the body frame by hand (yaw 0: world y is body y; yaw 90 deg:
world y is body x); far from every mover, and on a course without movers, the weight is 0; the loss is
the weighted mean squared error computed by hand; trained on labelled states of the dynamic course, the
head's error falls; the head changes neither the actions nor the export.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from scannav import runs
from scannav.agent.config import NetworkConfig, PPOConfig, TrainConfig
from scannav.agent.inference import load_policy
from scannav.agent.mover_labels import MoverLabeler, visible_mover_direction
from scannav.agent.networks import ActorCritic, obs_to_torch
from scannav.agent.ppo import mover_aux_loss, ppo_update
from scannav.agent.rollout import RolloutCollector
from scannav.agent.warm_start import warm_start_state
from scannav.cli import main as cli_main
from scannav.env.config import EnvConfig
from scannav.env.procgen_env import ProcgenEnvConfig, ProcgenVectorEnv
from scannav.env.scan_env import make_spaces
from scannav.env.vector_env import ScanNavVectorEnv
from scannav.sensors.camera import Camera
from scannav.world.course_yaml import load_course
from scannav.world.world import WorldBatch, WorldConfig

SMALL = NetworkConfig(conv1_channels=4, conv2_channels=8, hidden_units=32)
SMALL_AUX = NetworkConfig(conv1_channels=4, conv2_channels=8, hidden_units=32, mover_head=True)


def _world(n: int) -> WorldBatch:
    return WorldBatch(load_course("dynamic"), WorldConfig(), n)


def _labels(world: WorldBatch, range_m: float = 5.0) -> list[tuple[np.ndarray, float]]:
    """Each drone's label from its own camera frame's primitive ids."""
    camera = Camera(world.course.geometry, EnvConfig().world.camera)
    ids = world.render(camera, with_ids=True).prim_id
    return [visible_mover_direction(world, i, ids[i], range_m) for i in range(world.n)]


def test_label_is_the_direction_of_the_wall_in_view_in_the_body_frame():
    w = _world(4)
    # moving_wall_1: a 0.2 x 4.5 x 4 m box at x = 19.5 sliding along world y, s0 = -2.25 (it spans y -4.5..0),
    # direction +1; moving_wall_2 at x = 24.5, s0 = +2.25 (y 0..4.5).
    w.reset(0, [17.5, 0.0, 2.0], 0.0, None)              # facing +x: wall 1 ahead, 1.9 m
    w.reset(1, [17.5, 1.5, 2.0], -math.pi / 4, None)     # facing +x -y at 45 deg: wall 1 ahead
    w.reset(2, [17.5, 0.0, 2.0], math.pi, None)          # facing -x: wall 1, the nearest mover, behind
    w.reset(3, [23.0, 0.0, 2.0], 0.0, None)              # past wall 1 and a window wall: wall 2 ahead
    w.mover_dir[3, 1] = -1.0
    (l0, w0), (l1, w1), (_, w2), (l3, w3) = _labels(w)
    assert (w0, w1, w2, w3) == (1.0, 1.0, 0.0, 1.0)
    np.testing.assert_allclose(l0, [0.0, 1.0, 0.0], atol=1e-6)   # yaw 0: world +y is body +y (left)
    s = math.sqrt(0.5)  # yaw -45 deg: body x = (s, -s, 0), body y = (s, s, 0) in the world
    np.testing.assert_allclose(l1, [-s, s, 0.0], atol=1e-6)
    np.testing.assert_allclose(l3, [0.0, -1.0, 0.0], atol=1e-6)  # wall 2's reversed direction, not wall 1's
    w.mover_dir[0, 0] = -1.0
    np.testing.assert_allclose(_labels(w)[0][0], [0.0, -1.0, 0.0], atol=1e-6)


def test_label_of_a_rising_net_and_of_states_far_from_movers():
    w = _world(2)
    w.reset(0, [36.0, 0.0, 2.5], 0.0, None)  # moving_net_1 at x = 37.5 rises along world z
    w.reset(1, [3.0, 0.0, 2.0], 0.0, None)   # the course start, 16 m before the first wall
    (lab, weight), (lab1, weight1) = _labels(w)
    assert weight == 1.0
    np.testing.assert_allclose(lab, [0.0, 0.0, 1.0], atol=1e-6)
    assert weight1 == 0.0 and not lab1.any()
    static = WorldBatch(load_course("static"), WorldConfig(), 1)
    assert _labels(static, 100.0)[0][1] == 0.0
    assert visible_mover_direction(w, 0, np.full((64, 64), -1), 5.0)[1] == 0.0


def test_labeler_reads_single_and_multi_course_vector_envs():
    env = ScanNavVectorEnv("dynamic", num_envs=3)
    env.reset(seed=0)
    w = env.task.world
    for i, pos in enumerate(([17.5, 0.0, 2.0], [36.0, 0.0, 2.5], [3.0, 0.0, 2.0])):
        w.reset(i, pos, 0.0, None)
    lab = MoverLabeler(env, 5.0)
    labels, weights = lab()
    assert labels.shape == (3, 3) and weights.tolist() == [1.0, 1.0, 0.0]
    for i, (want, _) in enumerate(_labels(w)):
        np.testing.assert_array_equal(labels[i], want)
    assert lab.take_counts() == {"labels": 3, "labelled": 2} and lab.take_counts()["labels"] == 0
    pv = ProcgenVectorEnv(2, EnvConfig(), ProcgenEnvConfig(pool_size=2, mix_courses=("dynamic",), mix_prob=1.0))
    pv.reset(seed=1)
    for i in range(2):
        pv.task.tasks[i].world.reset(0, [17.5, 0.0, 2.0], 0.0, None)
    labels, weights = MoverLabeler(pv, 5.0)()
    assert labels.shape == (2, 3) and weights.tolist() == [1.0, 1.0]
    np.testing.assert_allclose(np.abs(labels[:, 1]), 1.0, atol=1e-6)  # the wall's axis is world y: body y at yaw 0
    with pytest.raises(ValueError, match="native scannav vector env"):
        MoverLabeler(object(), 5.0)
    with pytest.raises(ValueError, match="range_m"):
        MoverLabeler(env, 0.0)


def test_loss_is_the_weighted_mean_over_labelled_states():
    pred = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.5, 0.5, 0.0]])
    lab = torch.tensor([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.5, 0.5, 0.0]])
    w = torch.tensor([1.0, 0.0, 1.0])
    assert float(mover_aux_loss(pred, lab, w)) == pytest.approx((2.0 + 0.0) / 2)
    assert float(mover_aux_loss(pred, lab, torch.zeros(3))) == 0.0


def test_configs_refuse_a_coefficient_without_a_head_and_bad_ranges():
    with pytest.raises(ValueError, match="needs NetworkConfig.mover_head"):
        TrainConfig(ppo=PPOConfig(mover_aux_coef=1.0))
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="mover_aux_range_m"):
            PPOConfig(mover_aux_range_m=bad)
    with pytest.raises(ValueError, match="mover_aux_coef"):
        PPOConfig(mover_aux_coef=-1.0)


def test_head_leaves_actions_init_and_warm_starts_alone():
    obs_space, act_space = make_spaces(EnvConfig())
    torch.manual_seed(0)
    plain = ActorCritic(obs_space, act_space, SMALL)
    torch.manual_seed(0)
    aux = ActorCritic(obs_space, act_space, SMALL_AUX)
    for name, t in plain.state_dict().items():  # the head draws in a forked RNG: every other tensor is the same
        torch.testing.assert_close(aux.state_dict()[name], t)
    space = obs_space
    space.seed(3)
    obs = obs_to_torch({k: np.stack([space.sample()[k] for _ in range(4)]) for k in space.spaces}, aux.obs_keys)
    mean, pred = aux.policy.mean_and_mover(obs)
    torch.testing.assert_close(mean, plain.policy(obs))
    assert pred.shape == (4, 3)
    with pytest.raises(ValueError, match="no mover head"):
        plain.policy.mean_and_mover(obs)
    state, report = warm_start_state(aux.state_dict(), plain.state_dict())
    assert sorted(report["kept"]) == ["policy.mover_head.bias", "policy.mover_head.weight"]
    state, report = warm_start_state(plain.state_dict(), aux.state_dict())
    assert sorted(report["dropped"]) == ["policy.mover_head.bias", "policy.mover_head.weight"]


def test_the_head_learns_the_labels_of_the_dynamic_course():
    """Updates with the auxiliary loss alone (PPO's terms zeroed) lower the head's error on the same states."""
    torch.manual_seed(0)
    env = ScanNavVectorEnv("dynamic", num_envs=8)
    labeler = MoverLabeler(env, 5.0)
    model = ActorCritic(env.single_observation_space, env.single_action_space, SMALL_AUX)
    col = RolloutCollector(env, ("reward",), 0.99, False, mover_labeler=labeler)
    col.reset(0)
    rollout, _ = col.collect(model, np.random.default_rng(0), horizon=48)
    batch = rollout.to_batch(0.99, 0.95)
    assert float(batch.mover_weights.sum()) >= 20  # CSS starts along the route: many states near movers
    cfg = PPOConfig(mover_aux_coef=1.0, learning_rate=3e-3, vf_coef=0.0, ent_coef=0.0, clip_eps=1e-6,
                    kl_beta_init=1e-4, kl_beta_min=1e-4, update_epochs=8, num_minibatches=2)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate)

    def error() -> float:
        with torch.no_grad():
            return float(mover_aux_loss(model.policy.mean_and_mover(batch.obs)[1], batch.mover_labels,
                                        batch.mover_weights))

    before = error()
    for k in range(6):
        stats = ppo_update(model, opt, batch, 1e-4, cfg, np.random.default_rng(k))
        assert stats.mover_aux_loss is not None
    after = error()
    print(f"mover head error {before:.3f} -> {after:.3f}")
    assert after < 0.5 * before


def test_cli_train_mover_aux_logs_resumes_and_exports(tmp_path, capsys):
    rd = str(tmp_path / "runs")
    base = ["train", "--course", "dynamic", "--envs", "2", "--horizon", "8", "--threads", "1", "--no-progress",
            "--total-steps", "16", "--runs-dir", rd]
    assert cli_main([*base, "--name", "mv", "--frame-stack", "2", "--mover-aux", "2", "--mover-aux-range", "6"]) == 0, \
        capsys.readouterr().err
    run = tmp_path / "runs" / "mv"
    cfg = runs.read_run_config(run)["train"]
    assert cfg["network"]["mover_head"] is True and cfg["ppo"]["mover_aux_coef"] == 2.0
    assert cfg["ppo"]["mover_aux_range_m"] == 6.0
    pol = load_policy(run)
    assert pol.model.policy.mover_head is not None
    out = tmp_path / "mv.onnx"
    assert cli_main(["export", str(run), "--out", str(out)]) == 0
    space = make_spaces(EnvConfig(frame_stack=2))[0]
    space.seed(5)
    obs = {k: np.stack([space.sample()[k] for _ in range(3)]) for k in space.spaces}
    np.testing.assert_allclose(load_policy(out).act_batch(obs), pol.act_batch(obs), rtol=1e-4, atol=1e-4)
    assert cli_main(["train", "--resume", "--total-steps", "32", "--name", "mv", "--runs-dir", rd,
                     "--no-progress"]) == 0
    capsys.readouterr()
    assert cli_main(["train", "--resume", "--mover-aux", "1", "--name", "mv", "--runs-dir", rd]) == 2
    assert "--mover-aux and --mover-aux-range belong to a fresh run" in capsys.readouterr().err
    assert cli_main([*base, "--name", "x", "--mover-aux-range", "3"]) == 2
    assert "--mover-aux-range needs --mover-aux" in capsys.readouterr().err
    assert cli_main([*base, "--name", "x", "--mover-aux", "0"]) == 2
    assert "--mover-aux must be a weight > 0" in capsys.readouterr().err
    assert cli_main([*base, "--name", "x", "--mover-aux", "1", "--mover-aux-range", "-1"]) == 2
    assert "--mover-aux-range: PPOConfig.mover_aux_range_m" in capsys.readouterr().err
