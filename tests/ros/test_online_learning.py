"""Learning after deployment (``scannav ros node --learn``, :mod:`scannav.ros.online`).

Without ROS, on synthetic StepRecords: the onboard rewards against hand
computation (heading displacement, route arc length, area, goal, collision),
termination and the new episode after a collision, holds and gaps cutting the
step, GAE bootstrapping across a cut, the update running off the calling
thread with the weights swapped into the acting policy, and the checkpoint
loading with ``load_policy``.

On a real roscore with the ``tiny`` sim node: the CLI learns for two updates
from a random-init checkpoint, commands keep arriving at the rate while each
update runs, and the final checkpoint loads and differs from the start.
"""

from __future__ import annotations

import argparse
import csv
import math
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from scannav.agent.config import PPOConfig, TrainConfig
from scannav.agent.inference import load_policy
from scannav.agent.obs_spec import describe_observation_space
from scannav.agent.trainer import Trainer
from scannav.env.rewards import RewardConfig
from scannav.perception.obstacles import Detection
from scannav.ros.core import FLY, HOLD, Command, StepRecord
from scannav.ros.online.batch import build_batch
from scannav.ros.online.config import LearnerConfig, add_learn_args, learner_config_from_args
from scannav.ros.online.learner import OnlineLearner, learner_from_path
from scannav.ros.policy import check_action
from scannav.ros.safety import Pose
from scannav.world.course_yaml import load_course

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from fake_env import make_envs  # noqa: E402

SIZE = 16
LOG_2PI = math.log(2 * math.pi)


def random_init_run(path: Path, size_px: int = SIZE, seed: int = 1) -> Path:
    """A run folder whose only checkpoint is the Trainer's random initialisation (RGB-D ``size_px``)."""
    envs = make_envs(1, obs_mode="rgbd", size_px=size_px)
    tr = Trainer(envs, TrainConfig(seed=seed, ppo=PPOConfig(horizon_steps=8)), path,
                 run_config={"observation_space": describe_observation_space(envs.single_observation_space)})
    tr.save_checkpoint()
    return path


def det(collision: bool, dist_m: float = 2.0) -> Detection:
    return Detection(min_distance_m=0.2 if collision else dist_m, collision=collision, floor_found=True,
                     floor_normal_world=np.array([0.0, 0.0, 1.0]), floor_height_m=1.5, n_obstacle_points=100)


class Pilot:
    """Plays PolicyCore's part: act with the learner's policy, then hand the same obs to the listener."""

    def __init__(self, learner: OnlineLearner, seed: int = 0):
        self.learner, self.rng, self.t = learner, np.random.default_rng(seed), 0.0
        self.sent: list[tuple[dict, np.ndarray]] = []

    def fly(self, pos, yaw_deg: float = 0.0, collision: bool = False, dt_s: float = 0.5) -> dict:
        self.t += dt_s
        obs = {"rgb": self.rng.integers(0, 256, (SIZE, SIZE, 3), dtype=np.uint8),
               "depth": self.rng.uniform(0.0, 10.0, (SIZE, SIZE, 1)).astype(np.float32)}
        action = check_action(self.learner.policy.act(obs))
        yaw = math.radians(yaw_deg)
        rot = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1.0]])
        pose = Pose(np.asarray(pos, dtype=np.float64), rot, yaw)
        cmd = Command(FLY, pose.pos_world_m + [0.3, 0, 0], yaw, "", action, det(collision), {})
        self.learner.on_step(StepRecord(self.t, obs, pose, cmd))
        self.sent.append((obs, action))
        return obs

    def hold(self, reason: str, pos) -> None:
        self.t += 0.5
        self.learner.on_command(self.t, Command(HOLD, np.asarray(pos, dtype=np.float64), 0.0, reason))


@pytest.fixture(autouse=True)
def keep_torch_threads():
    """The learner sets the process's torch threads (1 by default); give the other tests theirs back."""
    n = torch.get_num_threads()
    yield
    torch.set_num_threads(n)


@pytest.fixture
def run(tmp_path) -> Path:
    return random_init_run(tmp_path / "run")


M = RewardConfig().motivation_per_m
"""Motivation reward per metre of progress (the env default the learner uses)."""


def make_learner(run: Path, course=None, **kw) -> OnlineLearner:
    cfg = LearnerConfig(**{"horizon_steps": 1000, "max_step_gap_s": 2.0, **kw})
    return learner_from_path(run, None, cfg, course=course, image_hw=(SIZE, SIZE))


def test_onboard_rewards_heading_motivation_and_collision_ends_the_episode(run):
    learner = make_learner(run)
    pilot = Pilot(learner)
    o = np.array([1.0, 0.5, 1.5])
    u30 = np.array([math.cos(math.radians(30)), math.sin(math.radians(30)), 0.0])
    v30 = np.array([-u30[1], u30[0], 0.0])
    pilot.fly(o, yaw_deg=30)                                          # episode 1 starts, heading 30 deg
    p1 = o + 0.4 * u30 + 0.3 * v30 + [0, 0, 0.2]                     # 0.4 m along the heading, sideways, up
    pilot.fly(p1, yaw_deg=50)
    p2 = p1 + 0.1 * u30
    pilot.fly(p2, yaw_deg=90, collision=True)                        # onboard collision: episode 1 ends here
    pilot.fly(p2 + [0.0, 0.2, 0.0], yaw_deg=90)                      # episode 2: heading is +y now
    assert learner.process_queued() == 4
    trs = learner.transitions
    assert len(trs) == 3
    want = [{"collision": 0.0, "area": 0.0, "goal": 0.0, "motivation": M * 0.4},
            {"collision": -1.0, "area": 0.0, "goal": 0.0, "motivation": M * 0.1},
            {"collision": 0.0, "area": 0.0, "goal": 0.0, "motivation": M * 0.2}]  # along the old heading
    for tr, w in zip(trs, want):
        assert tr.terms == pytest.approx(w, abs=1e-12)
        assert tr.reward == pytest.approx(sum(w.values()), abs=1e-12)
    assert [tr.terminated for tr in trs] == [False, True, False]
    assert trs[0].next_obs is trs[1].obs and trs[1].next_obs is trs[2].obs
    (ep,) = learner.episodes
    assert ep["length"] == 2 and ep["return"] == pytest.approx(M * 0.4 + (-1.0 + M * 0.1)) and ep["collision"]
    assert ep["reward_collision"] == -1.0 and not ep["success"]
    # Each transition holds what the policy sampled: the raw Gaussian draw, clipped for the node, and its
    # log-density, checked here in closed form with numpy from the network's own mean and std.
    net = learner.model.policy
    std = np.exp(net.log_std.detach().numpy().astype(np.float64))
    for tr, (obs, action) in zip(trs, pilot.sent):
        assert tr.obs["depth"] is not obs["depth"]
        np.testing.assert_array_equal(tr.obs["depth"], obs["depth"])
        with torch.no_grad():
            mean = net({k: torch.from_numpy(v[None]) for k, v in obs.items()})[0].numpy().astype(np.float64)
        np.testing.assert_allclose(tr.mean, mean, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(action, np.clip(tr.action_raw, -1, 1), atol=1e-6)
        z = (tr.action_raw - mean) / std
        assert tr.logprob == pytest.approx(float(-0.5 * z @ z - np.log(std).sum() - 1.5 * LOG_2PI), abs=1e-4)
    assert np.abs(trs[0].action_raw - trs[0].mean).max() > 1e-3  # really stochastic


def test_course_rewards_route_progress_area_and_goal(run):
    learner = make_learner(run, course=load_course("tiny"))
    pilot = Pilot(learner)
    a, b = np.array([1.0, 0.0, 1.5]), np.array([2.8, -0.9, 1.5])  # the tiny route's first segment
    u = (b - a) / np.linalg.norm(b - a)
    pilot.fly(a + 0.2 * u)                                   # area1 (x < 5)
    pilot.fly(a + 0.7 * u)                                   # 0.5 m along the route
    pilot.fly([5.6, 0.0, 1.5])                               # into area2: +1
    pilot.fly([6.0, 0.0, 1.5])                               # still area2: nothing more
    pilot.fly([8.9, 0.0, 1.5])                               # in the goal box: +5 and the episode ends
    pilot.fly([8.9, 0.1, 1.5])                               # new episode inside the goal: staying pays nothing
    pilot.fly([8.9, 0.2, 1.5])
    learner.process_queued()
    trs = learner.transitions
    assert trs[0].terms == pytest.approx({"collision": 0.0, "area": 0.0, "goal": 0.0, "motivation": M * 0.5}, abs=1e-12)
    assert trs[1].terms["area"] == 1.0 and trs[1].terms["motivation"] > 0
    assert trs[2].terms["area"] == 0.0 and trs[2].terms["goal"] == 0.0
    assert trs[3].terms["goal"] == 5.0 and trs[3].terminated
    assert trs[4].terms["goal"] == 0.0
    assert trs[5].terms["goal"] == 0.0
    assert [tr.terminated for tr in trs] == [False, False, False, True, False, False]
    assert learner.episodes[0]["success"] and learner.episodes[0]["reward_area"] == 1.0


def test_holds_and_gaps_cut_the_step_and_gae_bootstraps_across_the_cut(run):
    learner = make_learner(run)
    pilot = Pilot(learner)
    x = lambda m: [1.0 + m, 0.0, 1.5]  # noqa: E731
    o0 = pilot.fly(x(0.0))
    o1 = pilot.fly(x(0.3))
    pilot.hold("rgb stale (0.150 s > 0.100 s)", x(0.3))     # the step flown from o1 is never seen: cut
    o2 = pilot.fly(x(0.6))
    pilot.fly(x(0.9))
    pilot.hold("onboard collision (obstacle at 0.20 m)", x(1.2))  # ends the episode like a detected collision
    pilot.hold("onboard collision (obstacle at 0.20 m)", x(1.2))  # repeated holds change nothing
    pilot.fly(x(2.0))
    pilot.fly(x(2.5), dt_s=5.0)                               # a 5 s gap (> max_step_gap_s = 2 s): cut
    pilot.fly(x(2.8))
    learner.process_queued()
    trs = learner.transitions
    assert learner.n_cut == 2 and len(trs) == 4
    np.testing.assert_array_equal(trs[0].obs["depth"], o0["depth"])
    np.testing.assert_array_equal(trs[0].next_obs["depth"], o1["depth"])
    np.testing.assert_array_equal(trs[1].obs["depth"], o2["depth"])
    assert trs[2].terminated and trs[2].next_obs is None
    assert trs[2].terms == pytest.approx({"collision": -1.0, "area": 0.0, "goal": 0.0, "motivation": M * 0.3})
    assert len(learner.episodes) == 1 and learner.episodes[0]["length"] == 3
    # GAE: transition 0 is cut (its successor o1 is not transition 1), so it bootstraps from V(o1) alone;
    # 2 is terminal; 3 is the horizon end, bootstrapped from V of the step after it.
    g, lam = 0.9, 0.8
    batch, values, next_values = build_batch(trs, learner.model, g, lam)
    with torch.no_grad():
        def v(o):
            return float(learner.model.value({k: torch.from_numpy(o[k][None]) for k in ("rgb", "depth")})[0])

        np.testing.assert_allclose(values, [v(tr.obs) for tr in trs], rtol=1e-5, atol=1e-6)
        r = [tr.reward for tr in trs]
        a0 = r[0] + g * v(trs[0].next_obs) - v(trs[0].obs)
        a2 = r[2] - v(trs[2].obs)
        a1 = r[1] + g * v(trs[2].obs) - v(trs[1].obs) + g * lam * a2
        a3 = r[3] + g * v(trs[3].next_obs) - v(trs[3].obs)
    np.testing.assert_allclose(batch.advantages.numpy(), [a0, a1, a2, a3], rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(batch.returns.numpy(), batch.advantages.numpy() + values, rtol=1e-5, atol=1e-5)


def test_update_runs_off_thread_swaps_weights_and_checkpoints(run):
    learner = make_learner(run, horizon_steps=32, update_epochs=8, checkpoint_every_updates=1)
    start = {k: v.clone() for k, v in learner.model.state_dict().items()}
    pilot = Pilot(learner)
    learner.start()
    calls, i, deadline = [], 0, time.monotonic() + 60.0
    while not learner.updates and time.monotonic() < deadline:
        t0 = time.perf_counter()
        pilot.fly([1.0 + 0.01 * i, 0.0, 1.5], dt_s=0.01)
        busy = learner.busy.is_set()  # sampled after the call: True if an update overlapped it
        calls.append((time.perf_counter() - t0, busy))
        i += 1
        time.sleep(0.002)
    assert learner.wait_for_updates(1, 1.0), "no update within 60 s"
    rec = learner.updates[0]
    print(f"update of {rec.batch_steps} steps took {rec.t_end_s - rec.t_start_s:.2f} s; "
          f"{rec.steps_during_update} steps queued meanwhile; max listener call "
          f"{1000 * max(c for c, _ in calls):.1f} ms")
    during = [c for c, b in calls if b]
    assert rec.thread_id != threading.get_ident() and rec.batch_steps == 32
    # The control loop kept going: many steps were handed over during the update, each call quick.
    assert len(during) >= 5 and rec.steps_during_update >= 5
    assert max(during) < 0.05 < rec.t_end_s - rec.t_start_s
    learner.close()
    # New weights: changed, and the acting copy is exactly the trained one (version 1).
    trained = learner.model.state_dict()
    assert any(not torch.equal(start[k], trained[k]) for k in start)
    assert learner.policy.version == 1
    acting = learner.policy.net.state_dict()
    assert all(torch.equal(acting[k], trained["policy." + k]) for k in acting)
    # The steps flown with version-0 weights during the update are not learned from (on-policy).
    pilot.fly([2.0, 0.0, 1.5])
    assert learner.policy.take(pilot.sent[-1][0]).version == 1
    # The checkpoint is a training checkpoint that load_policy reads back, with the new weights.
    loaded = load_policy(learner.run_dir)
    assert loaded.counters["update"] == 1 and loaded.counters["global_step"] >= 32
    assert all(torch.equal(loaded.model.state_dict()[k], trained[k]) for k in trained)
    assert (learner.run_dir / "online.csv").read_text().count("\n") == 2


def test_onnx_foreign_folders_and_stray_options_are_refused(run, tmp_path):
    (tmp_path / "p.onnx").write_bytes(b"\0")
    with pytest.raises(ValueError, match="an ONNX export cannot be trained"):
        learner_from_path(tmp_path / "p.onnx")
    learner = make_learner(run)
    learner.save_checkpoint()
    other = random_init_run(tmp_path / "other", seed=2)
    with pytest.raises(ValueError, match="already holds checkpoints"):
        learner_from_path(other, learner.run_dir)
    again = learner_from_path(learner.run_dir)  # an online folder continues in place
    assert again.run_dir == learner.run_dir and again.base_counters["update"] == 0
    p = argparse.ArgumentParser()
    p.add_argument("--no-detect", action="store_true")
    add_learn_args(p)
    with pytest.raises(ValueError, match="--learn-horizon needs --learn"):
        learner_config_from_args(p.parse_args(["--learn-horizon", "8"]))
    with pytest.raises(ValueError, match="drop --no-detect"):
        learner_config_from_args(p.parse_args(["--learn", "--no-detect"]))
    cfg = learner_config_from_args(p.parse_args(["--learn", "--learn-horizon", "32", "--learn-epochs", "2"]))
    assert (cfg.horizon_steps, cfg.update_epochs, cfg.checkpoint_every_updates) == (32, 2, 1)


# ------------------------------------------------------------------------------------- on a real roscore
MAV = "online"
RATE_HZ = 8.0


@pytest.fixture(scope="module")
def sim(roscore, ros_node, ros_helpers, tmp_path_factory):
    """``scannav.ros.sim_node`` on the tiny course as a subprocess."""
    from scannav.ros.topics import Topics

    cmd = ros_helpers.python_module_cmd("scannav.ros.sim_node", "--course", "tiny", "--mav", MAV)
    log_path = tmp_path_factory.mktemp("sim_online") / "sim.log"
    with ros_helpers.sim_process(roscore, cmd, Topics(mav=MAV), log_path, check_rc=False) as path:
        yield path


def read_updates(path: Path) -> list[dict[str, float]]:
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def test_cli_learns_on_the_sim_without_blocking_the_control_loop(sim, roscore, recorder, ros_helpers, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped

    from scannav.ros.topics import Topics

    src = random_init_run(tmp_path / "run", size_px=64)
    start = {k: v.clone() for k, v in load_policy(src).model.state_dict().items()}
    out = tmp_path / "learned"
    poses = recorder(Topics(mav=MAV).resolve("command_pose"), PoseStamped)
    diags = recorder(Topics(mav=MAV).resolve("diagnostics"), DiagnosticArray)
    log_path = tmp_path / "node.log"
    # 32 epochs make each update last about 2 s here (AMD EPYC) and about 1.5 s on the fastest CI machine seen
    # (8 epochs took 0.36 s there, under the 3-period floor below), so a blocking update would show as a gap.
    cmd = ros_helpers.python_module_cmd(
        "scannav", "ros", "node", "--policy", str(src), "--mav", MAV, "--rate", str(RATE_HZ), "--course", "tiny",
        "--learn", "--learn-run-dir", str(out), "--learn-horizon", "32", "--learn-epochs", "32",
        "--checkpoint-every", "1")
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(cmd, env=roscore.env, cwd=ros_helpers.repo, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True)
        try:
            deadline = time.monotonic() + 120.0
            while len(read_updates(out / "online.csv")) < 2 and time.monotonic() < deadline and proc.poll() is None:
                time.sleep(0.2)
            assert len(read_updates(out / "online.csv")) >= 2, f"no 2 updates; log:\n{log_path.read_text()[-3000:]}"
        finally:
            rc = ros_helpers.stop_process(proc, timeout_s=30.0)
    assert rc == 0, f"node exited with {rc}; log:\n{log_path.read_text()[-3000:]}"
    t_cmd = np.array([t for t, _ in poses.snapshot()])
    period = 1.0 / RATE_HZ
    updates = read_updates(out / "online.csv")
    # Decision latency (detector + sampling policy + waypoint) of flown steps, inside and outside updates.
    lat = {True: [], False: []}
    for t, m in diags.snapshot():
        kv = {x.key: x.value for x in m.status[0].values}
        if kv["mode"] == "fly":
            lat[any(u["t_start_s"] <= t <= u["t_end_s"] for u in updates)].append(float(kv["latency_ms"]))
    print("latency ms (median, max): during updates "
          f"{np.median(lat[True]):.1f}, {max(lat[True]):.1f}; "
          f"otherwise {np.median(lat[False]):.1f}, {max(lat[False]):.1f}")
    for u in updates[:2]:
        t0, t1 = u["t_start_s"], u["t_end_s"]
        # Commands inside the update window, plus the last before and the first after it.
        inside = t_cmd[(t_cmd >= t0) & (t_cmd <= t1)]
        window = np.concatenate([t_cmd[t_cmd < t0][-1:], inside, t_cmd[t_cmd > t1][:1]])
        max_gap = float(np.diff(window).max())
        print(f"update {int(u['update'])}: {t1 - t0:.2f} s, {len(inside)} commands, "
              f"{int(u['steps_during_update'])} flown steps, max gap {1000 * max_gap:.0f} ms "
              f"(period {1000 * period:.0f} ms)")
        assert t1 - t0 > 3 * period  # long enough that a blocking update would show as a gap
        assert max_gap < 3 * period
        assert len(inside) >= (t1 - t0) * RATE_HZ - 2
        assert u["steps_during_update"] >= 0.7 * (t1 - t0) * RATE_HZ - 2  # flown, not held
    loaded = load_policy(out)
    assert loaded.counters["update"] >= 2
    final = loaded.model.state_dict()
    assert any(not torch.equal(start[k], final[k]) for k in start)
    assert "scannav online learning stopped after" in log_path.read_text()
