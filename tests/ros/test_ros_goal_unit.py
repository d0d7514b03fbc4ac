"""Navigator goal input without ROS: goal/path messages to waypoints, the target's states, and the hold logic
of :class:`PolicyCore` for a policy that reads ``goal`` (fake clock, no roscore).

Messages are stand-ins with the attributes of ``geometry_msgs/PoseStamped`` and
``nav_msgs/Path`` (the conversions read attributes only); the ROS end-to-end
test (test_ros_goal.py) sends the real ones.
"""

from __future__ import annotations

import math
from types import SimpleNamespace as NS

import numpy as np
import pytest
import torch

from scannav.config import CameraConfig
from scannav.env.goal import GoalConfig, goal_observation
from scannav.ros.core import FLY, HOLD, CoreConfig, PolicyCore
from scannav.ros.goal_input import (ACTIVE, CLEARED, NONE, REACHED, GoalInput, goal_config_of, waypoints_from_goal,
                                    waypoints_from_path)
from scannav.ros.image_codec import intrinsics_from_ros_k, ros_k_from_config
from scannav.ros.policy import policy_obs_keys, policy_wants_goal, smoke_test
from scannav.ros.safety import Pose
from scannav.ros.spatial import quat_from_yaw, rot_from_quat

DT = 0.02


def pose_msg(x, y, z, frame=""):
    return NS(header=NS(frame_id=frame), pose=NS(position=NS(x=x, y=y, z=z), orientation=NS(x=0, y=0, z=0, w=1)))


def path_msg(points, frame="world", pose_frames=None):
    pose_frames = pose_frames or [""] * len(points)
    return NS(header=NS(frame_id=frame), poses=[pose_msg(*p, frame=f) for p, f in zip(points, pose_frames)])


# ----- messages -> waypoints ---------------------------------------------------------------------

def test_goal_message_gives_one_waypoint_in_the_world_frame():
    w = waypoints_from_goal(pose_msg(1.0, -2.0, 1.5, "world"), "world")
    np.testing.assert_array_equal(w, [[1.0, -2.0, 1.5]])
    np.testing.assert_array_equal(waypoints_from_goal(pose_msg(1, 2, 3, "/world"), "world"), [[1, 2, 3]])


@pytest.mark.parametrize("frame, words", [("map", "'map' is not the world (odometry) frame 'world'"),
                                          ("base_link", "transform the goal into 'world'"),
                                          ("", "frame_id is empty")])
def test_goal_in_another_frame_is_rejected_with_the_reason(frame, words):
    with pytest.raises(ValueError, match="goal") as e:
        waypoints_from_goal(pose_msg(1, 2, 3, frame), "world")
    assert words in str(e.value)


def test_goal_must_be_finite():
    with pytest.raises(ValueError, match="goal: waypoints: point 0 is not finite"):
        waypoints_from_goal(pose_msg(1, math.nan, 3, "world"), "world")


def test_path_gives_its_waypoints_in_order():
    pts = [(1, 0, 1.5), (2, 0.5, 1.5), (3, 1, 2)]
    np.testing.assert_array_equal(waypoints_from_path(path_msg(pts), "world"), pts)
    # each pose may repeat the world frame
    np.testing.assert_array_equal(waypoints_from_path(path_msg(pts, pose_frames=["world", "", "/world"]), "world"),
                                  pts)


def test_path_frames_and_values_are_checked():
    with pytest.raises(ValueError, match="path: frame_id 'odom' is not the world"):
        waypoints_from_path(path_msg([(1, 0, 1)], frame="odom"), "world")
    with pytest.raises(ValueError, match="path: header.frame_id is empty"):
        waypoints_from_path(path_msg([(1, 0, 1)], frame=""), "world")
    with pytest.raises(ValueError, match="path pose 1: frame_id 'base_link'"):
        waypoints_from_path(path_msg([(1, 0, 1), (2, 0, 1)], pose_frames=["", "base_link"]), "world")
    with pytest.raises(ValueError, match="point 1 is not finite"):
        waypoints_from_path(path_msg([(1, 0, 1), (2, math.inf, 1)]), "world")
    assert waypoints_from_path(path_msg([]), "world").shape == (0, 3)  # empty: clear the list


# ----- the target ---------------------------------------------------------------------------------

def test_goal_input_states_and_advancing_at_the_radius():
    g = GoalInput(reach_radius_m=1.0, max_distance_m=10.0)
    assert g.status().state == NONE and g.status().hold_reason == "no goal yet"
    g.set_waypoints(np.array([[5.0, 0, 1.5], [10.0, 0, 1.5]]), "path")
    s = g.update(np.array([0.0, 0, 1.5]))
    assert (s.state, s.index, s.count, s.source) == (ACTIVE, 0, 2, "path") and s.distance_m == pytest.approx(5.0)
    assert s.has_target and s.hold_reason == ""
    s = g.update(np.array([3.99, 0, 1.5]))
    assert s.index == 0  # 1.01 m away: not yet
    s = g.update(np.array([4.0, 0, 1.5]))
    assert s.index == 1 and s.distance_m == pytest.approx(6.0)  # exactly at the radius: advanced
    s = g.update(np.array([9.2, 0.5, 1.5]))
    assert (s.state, s.index, s.reached, s.hold_reason) == (REACHED, 1, True, "goal reached")
    np.testing.assert_array_equal(s.target_world_m, [10.0, 0, 1.5])
    # reached stays reached even when the drone drifts away; a new goal replaces the list
    assert g.update(np.array([0.0, 0, 1.5])).state == REACHED
    s = g.set_waypoints(np.array([[0.0, 3.0, 1.5]]), "goal")
    assert (s.state, s.index, s.count, s.source, s.received) == (ACTIVE, 0, 1, "goal", 2)
    s = g.set_waypoints(np.zeros((0, 3)), "path")
    assert (s.state, s.hold_reason, s.count) == (CLEARED, "goal cleared", 0)
    assert g.update(np.zeros(3)).state == CLEARED


def test_goal_input_passes_several_waypoints_in_one_update():
    g = GoalInput(1.0, 10.0)
    g.set_waypoints(np.array([[1.0, 0, 0], [1.5, 0, 0], [6.0, 0, 0]]), "path")
    assert g.update(np.array([1.2, 0, 0])).index == 2


def test_goal_vector_is_the_training_one():
    g = GoalInput(1.0, 4.0)
    yaw = 0.7
    rot = rot_from_quat(quat_from_yaw(yaw))
    pos, tgt = np.array([1.0, 2.0, 1.5]), np.array([4.0, 6.0, 1.5])
    v = g.observation(pos, rot, tgt)
    np.testing.assert_allclose(v, goal_observation(pos[None], rot[None], tgt[None], 4.0)[0])
    bearing = math.atan2(4.0, 3.0) - yaw  # target to the left of the heading by this
    np.testing.assert_allclose(v, [math.cos(bearing), math.sin(bearing), 0.0, 4.0], atol=1e-6)  # 5 m clipped to 4
    assert v.dtype == np.float32 and v.shape == (4,)


def test_bad_radius_is_refused():
    with pytest.raises(ValueError, match="reach radius"):
        GoalInput(0.0, 5.0)
    with pytest.raises(ValueError, match="goal_reach_radius_m"):
        CoreConfig(goal_reach_radius_m=-1.0)


# ----- policies ------------------------------------------------------------------------------------

class Navigator:
    """Depth + goal: gas from the distance, rotation toward the target; remembers what it saw."""

    obs_keys = ("depth", "goal")

    def __init__(self):
        self.seen = []

    def act(self, obs):
        self.seen.append({k: np.array(v) for k, v in obs.items()})
        g = obs["goal"]
        return np.array([1.0, float(np.clip(math.atan2(g[1], g[0]) / 0.5, -1, 1)), 0.0])


class DepthOnly:
    obs_keys = ("depth",)

    def act(self, obs):
        assert set(obs) == {"depth"}
        return np.zeros(3)


class FakeSession:
    def __init__(self, names):
        self.names = names

    def get_inputs(self):
        return [NS(name=n) for n in self.names]


class SessionPolicy(DepthOnly):
    """obs_keys without goal, but an ONNX session with a 'goal' input (what a navigator export looks like)."""

    def __init__(self):
        self.session = FakeSession(["depth", "goal"])

    def act(self, obs):
        assert obs["goal"].shape == (4,)
        return np.zeros(3)


def test_navigators_are_recognised_by_obs_keys_or_onnx_inputs():
    assert policy_wants_goal(Navigator()) and policy_obs_keys(Navigator()) == ("depth", "goal")
    assert not policy_wants_goal(DepthOnly()) and policy_obs_keys(DepthOnly()) == ("depth",)
    assert policy_wants_goal(SessionPolicy()) and policy_obs_keys(SessionPolicy()) == ("depth", "goal")
    smoke_test(SessionPolicy(), (64, 64), "x")  # the blank observation has a goal vector
    with pytest.raises(ValueError, match="subset"):
        policy_obs_keys(NS(obs_keys=("goal", "imu"), act=lambda o: np.zeros(3)))


def test_goal_config_comes_from_the_policy_run_config():
    pol = NS(run_config={"env": {"goal": {"reach_radius_m": 2.5, "waypoint_spacing_m": 4.0, "new_field": 1}}})
    assert goal_config_of(pol) == GoalConfig(reach_radius_m=2.5, waypoint_spacing_m=4.0)
    assert goal_config_of(NS()) == GoalConfig()
    assert goal_config_of(NS(run_config={"env": {"goal": {"reach_radius_m": -1}}})) == GoalConfig()
    core = PolicyCore(NS(obs_keys=("depth", "goal"), act=None, max_range_m=7.0, run_config=pol.run_config),
                      CoreConfig(detect=False))
    assert (core.goal.reach_radius_m, core.goal.max_distance_m) == (2.5, 7.0)
    core = PolicyCore(Navigator(), CoreConfig(detect=False, goal_reach_radius_m=0.5, goal_max_distance_m=3.0))
    assert (core.goal.reach_radius_m, core.goal.max_distance_m) == (0.5, 3.0)
    assert PolicyCore(DepthOnly(), CoreConfig(detect=False)).goal is None


# ----- the core's hold logic --------------------------------------------------------------------------

class Feeder:
    """Constant 5 m depth, its camera_info, and odometry at a pose the test moves."""

    def __init__(self):
        cam = CameraConfig()
        self.intr = intrinsics_from_ros_k(ros_k_from_config(cam), cam.width_px, cam.height_px)
        self.depth = np.full((cam.height_px, cam.width_px), 5.0, np.float32)
        self.pose = Pose(np.array([0.0, 0.0, 1.5]), np.eye(3), 0.0)

    def move_to(self, pos, yaw=0.0):
        self.pose = Pose(np.asarray(pos, float), rot_from_quat(quat_from_yaw(yaw)), yaw)

    def tick(self, core, t):
        core.set_camera_info(self.intr, t)
        core.set_depth(self.depth, t)
        core.set_odometry(self.pose, t)
        return core.tick(t)


def run(core, feeder, t0, t1):
    out = []
    for k in range(round(t0 / DT), round(t1 / DT)):
        cmd = feeder.tick(core, k * DT)
        if cmd is not None:
            out.append((k * DT, cmd))
    return out


def test_core_holds_without_a_target_flies_to_it_and_holds_when_reached():
    pol, f = Navigator(), Feeder()
    core = PolicyCore(pol, CoreConfig(rate_hz=2.0, detect=False, goal_reach_radius_m=1.0))
    # 1. No goal yet: hold at the start pose at once, then at the command rate; the policy never runs.
    cmds = run(core, f, 0.0, 1.0)
    assert [c.mode for _, c in cmds] == [HOLD, HOLD] and [t for t, _ in cmds] == [0.0, 0.5]
    assert all(c.reason == "no goal yet" and c.goal.state == NONE for _, c in cmds)
    np.testing.assert_array_equal(cmds[0][1].pos_world_m, [0, 0, 1.5])
    assert not pol.seen
    # 2. A path: flying resumes at once, with the goal vector of the current target.
    core.goal.set_waypoints(np.array([[3.0, 4.0, 1.5], [6.0, 4.0, 1.5]]), "path")
    cmds = run(core, f, 1.0, 1.6)
    assert [c.mode for _, c in cmds] == [FLY, FLY]
    np.testing.assert_allclose(pol.seen[0]["goal"], [0.6, 0.8, 0.0, 5.0], atol=1e-6)
    assert set(pol.seen[0]) == {"depth", "goal"}
    assert cmds[0][1].goal.state == ACTIVE and cmds[0][1].goal.index == 0
    # 3. Within the radius of the first waypoint: the target advances, the drone keeps flying.
    f.move_to([2.5, 3.5, 1.5], yaw=0.9)
    cmds = run(core, f, 1.6, 2.1)
    assert cmds and all(c.mode == FLY and c.goal.index == 1 for _, c in cmds)
    np.testing.assert_allclose(pol.seen[-1]["goal"][3], math.dist([2.5, 3.5, 1.5], [6.0, 4.0, 1.5]), rtol=1e-6)
    # 4. At the last one: "goal reached" at once (not at the next command time), held where it was reached.
    n_seen = len(pol.seen)
    f.move_to([5.5, 4.2, 1.5])
    t_reach = 2.1
    cmds = run(core, f, t_reach, 3.1)
    assert cmds[0][0] == pytest.approx(t_reach) and cmds[0][1].mode == HOLD
    assert all(c.mode == HOLD and c.reason == "goal reached" and c.goal.reached for _, c in cmds)
    assert cmds[0][1].goal.index == 1 and cmds[0][1].goal.distance_m == pytest.approx(math.dist([5.5, 4.2], [6, 4]))
    f.move_to([5.0, 4.0, 1.5])  # drifting does not move the hold point, and does not un-reach the goal
    cmds += run(core, f, 3.1, 4.0)
    assert all(np.array_equal(c.pos_world_m, [5.5, 4.2, 1.5]) for _, c in cmds)
    assert len(pol.seen) == n_seen
    # 5. A new goal flies again; an empty path clears it: hold with "goal cleared".
    core.goal.set_waypoints(np.array([[0.0, 0.0, 1.5]]), "goal")
    cmds = run(core, f, 4.0, 4.5)
    assert [c.mode for _, c in cmds] == [FLY]
    core.goal.set_waypoints(np.zeros((0, 3)), "path")
    cmds = run(core, f, 4.5, 5.0)
    assert cmds[0][1].mode == HOLD and cmds[0][1].reason == "goal cleared"


def test_stale_inputs_still_take_precedence_and_report_the_goal():
    pol, f = Navigator(), Feeder()
    core = PolicyCore(pol, CoreConfig(detect=False))
    core.goal.set_waypoints(np.array([[9.0, 0, 1.5]]), "goal")
    cmd = core.tick(0.0)  # no inputs at all yet: no odometry, nothing to hold at
    assert cmd is None
    core.set_odometry(f.pose, 0.0)
    cmd = core.tick(0.01)
    assert cmd.mode == HOLD and cmd.reason == "no depth yet" and cmd.goal.state == ACTIVE


def test_policy_without_goal_is_unchanged():
    core = PolicyCore(DepthOnly(), CoreConfig(detect=False))
    cmds = run(core, Feeder(), 0.0, 1.0)
    assert [c.mode for _, c in cmds] == [FLY, FLY] and all(c.goal is None for _, c in cmds)


def test_goal_distance_clip_comes_from_the_policy_where_recorded():
    from scannav.ros.policy import policy_goal_max_distance_m

    class Loaded:  # like scannav.agent.inference.LoadedPolicy: a spec field, has_goal
        obs_keys = ("depth",)
        has_goal = True

        def __init__(self):
            self.spec = NS(goal_max_distance_m=6.0)

        def act(self, obs):
            return np.zeros(3)

    assert policy_wants_goal(Loaded()) and policy_obs_keys(Loaded()) == ("depth", "goal")
    assert policy_goal_max_distance_m(Loaded()) == 6.0
    assert policy_goal_max_distance_m(NS(goal_max_distance_m=8.0)) == 8.0  # OnnxPolicy's attribute
    assert policy_goal_max_distance_m(NS(metadata={"goal_max_distance_m": 9.0})) == 9.0
    assert policy_goal_max_distance_m(NS(goal_max_distance_m=None, metadata={})) is None
    assert PolicyCore(Loaded(), CoreConfig(detect=False)).goal.max_distance_m == 6.0
    # a session decides by its inputs alone
    onnx_like = NS(session=FakeSession(["rgb", "depth"]), obs_keys=("rgb", "depth"), has_goal=True)
    assert not policy_wants_goal(onnx_like)


# ----- a real navigator export (scannav export --format onnx) through the node's loader -----------------

def _goal_export_available() -> bool:
    from scannav.agent.obs_spec import ObsSpec

    return "has_goal" in ObsSpec.__dataclass_fields__


@pytest.fixture(scope="module")
def navigator_export(tmp_path_factory):
    """A goal-conditioned checkpoint (one PPO update on a fake env with a ``goal`` key, distance clip 7 m) and
    its ONNX export, written by scannav's own exporter."""
    if not _goal_export_available():
        pytest.skip("the goal-conditioned network/exporter (agent side of issue 17) is not in this tree")
    import gymnasium as gym
    from gymnasium import spaces

    from fake_env import FlyForwardEnv
    from scannav.agent import export as E
    from scannav.agent.config import NetworkConfig, PPOConfig, TrainConfig
    from scannav.agent.obs_spec import describe_observation_space
    from scannav.agent.rollout import make_vector_env
    from scannav.agent.trainer import Trainer
    from scannav.env.goal import GOAL_DIM, GOAL_KEY, goal_space_bounds

    class WithGoal(gym.ObservationWrapper):
        def __init__(self, env):
            super().__init__(env)
            lo, hi = goal_space_bounds(7.0)
            self.observation_space = spaces.Dict({**env.observation_space.spaces,
                                                  GOAL_KEY: spaces.Box(lo, hi, (GOAL_DIM,), np.float32)})

        def observation(self, obs):
            d = float(np.clip(self.env.unwrapped.goal_x_m - self.env.unwrapped.x_m, 0.0, 7.0))
            return {**obs, GOAL_KEY: np.array([1.0, 0.0, 0.0, d], np.float32)}

    cfg = TrainConfig(seed=3, total_env_steps=1000, torch_threads=1, checkpoint_every_updates=0,
                      ppo=PPOConfig(horizon_steps=8, num_minibatches=2, update_epochs=1),
                      network=NetworkConfig(conv1_channels=4, conv2_channels=8, hidden_units=32))
    envs = make_vector_env([lambda: WithGoal(FlyForwardEnv("depth", 16, 10.0)) for _ in range(2)])
    tr = Trainer(envs, cfg, None, run_config={"observation_space": describe_observation_space(
        envs.single_observation_space)})
    tr.train(num_updates=1)
    root = tmp_path_factory.mktemp("nav_export")
    ckpt = tr.save_checkpoint(root / "run" / "checkpoints" / "ckpt_000001.pt")
    return ckpt, E.export_onnx(ckpt, root / "navigator.onnx")


def test_exported_navigator_is_served_with_the_goal_vector(navigator_export):
    from scannav.agent.onnx_policy import OnnxPolicy
    from scannav.ros.policy import load_policy, policy_goal_max_distance_m

    ckpt, path = navigator_export
    for src in (path, ckpt):  # the ONNX export and its checkpoint
        pol = load_policy(src, (64, 64))  # includes the smoke test with a goal vector
        assert policy_wants_goal(pol) and policy_obs_keys(pol) == ("depth", "goal")
        assert policy_goal_max_distance_m(pol) == 7.0
        core = PolicyCore(pol, CoreConfig(detect=False))
        assert core.goal.max_distance_m == 7.0 and core.image_hw == (16, 16)
    assert isinstance(load_policy(path, (64, 64)), OnnxPolicy)
    # The node feeds the env's goal vector: the action is the policy's on exactly that observation.
    pol = load_policy(path, (64, 64))
    seen = []

    class Spy:
        obs_keys, image_hw, goal_max_distance_m = pol.obs_keys, pol.image_hw, pol.goal_max_distance_m
        session = pol.session

        def act(self, obs):
            seen.append({k: np.array(v) for k, v in obs.items()})
            return pol.act(obs)

    core = PolicyCore(Spy(), CoreConfig(detect=False))
    f = Feeder()
    f.move_to([1.0, 0.5, 1.5], yaw=0.4)
    core.goal.set_waypoints(np.array([[20.0, -3.0, 2.0]]), "goal")
    cmd = f.tick(core, 0.0)
    assert cmd.mode == FLY
    want_goal = goal_observation(f.pose.pos_world_m[None], f.pose.rot_world_body[None], np.array([[20.0, -3.0, 2.0]]),
                                 7.0)[0]
    np.testing.assert_array_equal(seen[0]["goal"], want_goal)
    assert want_goal[3] == 7.0  # 19 m away, clipped as in training
    np.testing.assert_allclose(cmd.action, np.clip(pol.act(seen[0]), -1, 1), atol=1e-6)


def test_online_learning_trains_a_navigator_toward_its_commanded_goal(navigator_export, tmp_path):
    """``--learn`` on a navigator, through a real PolicyCore: every transition holds the goal vector, the
    motivation is the decrease of the path still to fly (distance to the decision's target plus the list
    after it, hand-computed), the node's "goal reached" hold ends the episode with the goal reward, a new
    path cuts the step in flight, and the PPO update runs on the goal-conditioned batch and checkpoints."""
    from scannav.agent.inference import load_policy as load_torch_policy
    from scannav.env.rewards import RewardConfig
    from scannav.ros.online.config import LearnerConfig
    from scannav.ros.online.learner import learner_from_path

    ckpt, _ = navigator_export
    learner = learner_from_path(ckpt, tmp_path / "online", LearnerConfig(horizon_steps=3, max_step_gap_s=5.0),
                                image_hw=(16, 16))
    core = PolicyCore(learner.policy, CoreConfig(rate_hz=2.0, detect=True, goal_reach_radius_m=1.0))
    learner.attach(core)
    f = Feeder()

    def tick(t, pos):
        f.move_to(pos)
        cmd = f.tick(core, t)
        if cmd is not None and cmd.mode == HOLD:
            learner.on_command(t, cmd)  # what the node's command listener does
        return cmd

    m = RewardConfig().motivation_per_m
    before = {k: v.clone() for k, v in learner.model.state_dict().items()}
    core.goal.set_waypoints(np.array([[3.0, 0.0, 1.5], [3.0, 4.0, 1.5]]), "path")
    assert tick(0.0, [0.0, 0.0, 1.5]).mode == FLY  # to fly: 3 + 4 = 7 m
    assert tick(0.5, [1.0, 0.0, 1.5]).mode == FLY  # 2 + 4 = 6 m
    assert tick(1.0, [2.5, 0.5, 1.5]).mode == FLY  # 0.71 m from the first waypoint: the target advances
    hold = tick(1.5, [3.0, 3.5, 1.5])  # 0.5 m from the last one
    assert hold.mode == HOLD and hold.reason == "goal reached"
    learner.process_queued()
    trs = learner.transitions
    assert len(trs) == 3
    d2 = math.hypot(0.5, 0.5)  # (2.5, 0.5) to the first waypoint
    d3 = math.hypot(0.5, 3.5)  # (2.5, 0.5) to the last
    want = [m * 1.0, m * (6.0 - (d2 + 4.0)), m * (d3 - 0.5)]  # the third step is measured to the new target
    assert [tr.terms["motivation"] for tr in trs] == pytest.approx(want, abs=1e-9)
    assert [tr.terms["goal"] for tr in trs] == [0.0, 0.0, RewardConfig().goal]
    assert [tr.terminated for tr in trs] == [False, False, True]
    np.testing.assert_allclose(trs[0].obs["goal"], [1.0, 0.0, 0.0, 3.0], atol=1e-6)
    np.testing.assert_allclose(trs[2].obs["goal"], [0.5 / d3, 3.5 / d3, 0.0, d3], atol=1e-6)  # yaw 0: body = world
    (ep,) = learner.episodes
    assert ep["success"] and ep["length"] == 3
    # A new path while a step is in flight: that step's reward would compare two targets, so it is cut.
    core.goal.set_waypoints(np.array([[10.0, 0.0, 1.5]]), "goal")
    assert tick(2.0, [3.0, 3.5, 1.5]).mode == FLY
    core.goal.set_waypoints(np.array([[3.0, 10.0, 1.5]]), "goal")
    assert tick(2.5, [3.5, 3.5, 1.5]).mode == FLY
    learner.process_queued()  # the batch of 3 was full: this step event ran the update
    assert learner.n_cut == 1 and len(learner.updates) == 1 and learner.transitions == []
    assert any(not torch.equal(before[k], v) for k, v in learner.model.state_dict().items())
    learner.close()
    from scannav import runs

    pol = load_torch_policy(runs.list_checkpoints(learner.run_dir)[-1])  # the learner's own checkpoint
    assert pol.spec.has_goal and pol.spec.goal_max_distance_m == 7.0
