"""PolicyCore: rate, waypoint mapping, onboard detection and the hold-position safety, on a fake clock.

Frames are rendered by the embedded camera in the ``tiny`` course, whose
pillar (vertical cylinder, centre (4, 0.4), radius 0.5 m) is the nearest
obstacle seen from the start: the onboard obstacle distance must equal the
closed-form distance from the drone centre to the pillar surface.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from scannav.config import CameraConfig
from scannav.ros.core import FLY, HOLD, CoreConfig, PolicyCore
from scannav.ros.image_codec import ImageFormatError, intrinsics_from_ros_k, ros_k_from_config
from scannav.ros.safety import Pose
from scannav.ros.spatial import rot_from_quat, quat_from_yaw
from scannav.sensors.camera import Camera
from scannav.world.course_yaml import load_course

DT = 0.02  # the watchdog tick (50 Hz)


@pytest.fixture(scope="module")
def tiny():
    return load_course("tiny")


def pillar_distance_m(pos) -> float:
    return math.hypot(4.0 - pos[0], 0.4 - pos[1]) - 0.5


class Scripted:
    """A fixed action; remembers every observation it was given."""

    obs_keys = ("rgb", "depth")

    def __init__(self, action=(0.5, 0.2, -0.4)):
        self.action = np.array(action, dtype=np.float64)
        self.seen = []

    def act(self, obs):
        self.seen.append(obs)
        return self.action


def pose_at(x, y=0.0, z=1.5, yaw=0.0) -> Pose:
    return Pose(np.array([x, y, z]), rot_from_quat(quat_from_yaw(yaw)), yaw)


class Feeder:
    """Renders the tiny course from a pose and feeds the core like the ROS callbacks do."""

    def __init__(self, course, cam: CameraConfig = CameraConfig()):
        self.cam_cfg = cam
        self.camera = Camera(course.geometry, cam)
        self.intr = intrinsics_from_ros_k(ros_k_from_config(cam), cam.width_px, cam.height_px)

        self._frames = {}

    def frame(self, pose: Pose):
        key = (tuple(pose.pos_world_m), pose.yaw_rad)
        if key not in self._frames:
            self._frames[key] = self.camera.render_one(pose.pos_world_m, pose.rot_world_body)
        return self._frames[key]

    def feed(self, core, t, pose, images=True, odom=True):
        if images:
            f = self.frame(pose)
            core.set_camera_info(self.intr, t)
            core.set_rgb(f.rgb[0], t)
            core.set_depth(f.depth_m[0], t)
        if odom:
            core.set_odometry(pose, t)


def run(core, feeder, t0, t1, pose_fn, images=lambda t: True, odom=lambda t: True):
    """Tick at 50 Hz over [t0, t1), feeding inputs first; returns [(t, Command)]."""
    out = []
    for k in range(round(t0 / DT), round(t1 / DT)):
        t = k * DT
        feeder.feed(core, t, pose_fn(t), images(t), odom(t))
        cmd = core.tick(t)
        if cmd is not None:
            out.append((t, cmd))
    return out


def test_waypoints_at_the_rate_with_closed_form_mapping(tiny):
    pol = Scripted()
    core = PolicyCore(pol, CoreConfig(rate_hz=5.0))
    pose = pose_at(1.0, yaw=0.3)
    cmds = run(core, Feeder(tiny), 0.0, 2.0, lambda t: pose)
    assert all(c.mode == FLY for _, c in cmds)
    times = np.array([t for t, _ in cmds])
    assert len(cmds) == 10  # 5 Hz for 2 s
    np.testing.assert_allclose(np.diff(times), 0.2, atol=DT + 1e-9)
    # gas 0.5 -> step 0.45 m; rotation 0.2 -> +0.1 rad; elevation -0.4 -> -0.12 m (FlightConfig defaults).
    c = cmds[0][1]
    np.testing.assert_allclose(c.pos_world_m, [1 + 0.45 * math.cos(0.4), 0.45 * math.sin(0.4), 1.38], atol=1e-12)
    assert c.yaw_rad == pytest.approx(0.4)
    obs = pol.seen[0]
    assert obs["rgb"].shape == (64, 64, 3) and obs["rgb"].dtype == np.uint8
    assert obs["depth"].shape == (64, 64, 1) and obs["depth"].dtype == np.float32
    assert c.detection.min_distance_m == pytest.approx(pillar_distance_m(pose.pos_world_m), abs=0.01)
    assert c.reward_terms == {"collision": 0.0}


def test_hold_within_one_tick_of_the_image_limit_at_the_latched_pose(tiny):
    core = PolicyCore(Scripted(), CoreConfig(rate_hz=5.0))
    drift = lambda t: pose_at(1.0 + 0.1 * t)  # odometry keeps moving during the hold
    cut = 1.0
    cmds = run(core, Feeder(tiny), 0.0, 3.0, drift, images=lambda t: t <= cut + 1e-9 or t >= 2.0)
    holds = [(t, c) for t, c in cmds if c.mode == HOLD]
    t_hold, first = holds[0]
    # The last image arrived at t = 1.0; 100 ms later the stream is stale; the check runs every 20 ms.
    assert cut + 0.1 - 1e-9 <= t_hold <= cut + 0.1 + DT + 1e-9
    assert first.reason.startswith("rgb stale")
    assert not [c for t, c in cmds if cut < t < t_hold and c.mode == FLY]
    # Every hold is at the pose latched when the hold began, at the command rate.
    for t, c in holds:
        np.testing.assert_array_equal(c.pos_world_m, drift(t_hold).pos_world_m)
    hold_times = [t for t, _ in holds if t < 2.0]
    np.testing.assert_allclose(np.diff(hold_times), 0.2, atol=DT + 1e-9)
    # Images are back at t = 2.0: flying resumes within one command period.
    resumed = [t for t, c in cmds if t >= 2.0 and c.mode == FLY]
    assert resumed and resumed[0] <= 2.0 + 0.2 + 1e-9
    assert not [t for t, c in cmds if t > resumed[0] and c.mode == HOLD]


def test_stale_or_missing_odometry_holds(tiny):
    core = PolicyCore(Scripted(), CoreConfig(rate_hz=5.0))
    f = Feeder(tiny)
    assert run(core, f, 0.0, 0.5, lambda t: pose_at(1.0), odom=lambda t: False) == []  # nothing to hold at
    cmds = run(core, f, 0.5, 1.5, lambda t: pose_at(1.0), odom=lambda t: t < 1.0)
    holds = [(t, c) for t, c in cmds if c.mode == HOLD]
    assert holds[0][1].reason.startswith("odom stale")
    assert 1.0 - DT + 0.2 - 1e-9 <= holds[0][0] <= 1.0 + 0.2 + 1e-9  # last odom at 0.98, limit 0.2 s


@pytest.mark.parametrize("bad", [RuntimeError("boom"), np.array([np.nan, 0, 0]), np.zeros(4)])
def test_policy_failures_hold_and_the_core_survives(tiny, bad):
    class Bad(Scripted):
        def act(self, obs):
            if isinstance(bad, Exception):
                raise bad
            return bad

    logs = []
    core = PolicyCore(Bad(), CoreConfig(rate_hz=5.0), log=lambda lvl, m: logs.append((lvl, m)))
    cmds = run(core, Feeder(tiny), 0.0, 0.5, lambda t: pose_at(1.0))
    assert cmds and all(c.mode == HOLD and c.reason.startswith("policy error") for _, c in cmds)
    assert any(lvl == "error" and "policy failed" in m for lvl, m in logs)


def test_rejected_camera_info_holds_and_mismatched_depth_raises(tiny):
    core = PolicyCore(Scripted(), CoreConfig(rate_hz=5.0))
    f = Feeder(tiny)
    f.intr = type(f.intr)(64, 64, 32.0, 40.0, 32.0, 32.0)  # non-square pixels
    cmds = run(core, f, 0.0, 0.3, lambda t: pose_at(1.0))
    assert cmds and all(c.mode == HOLD and "camera_info rejected" in c.reason for _, c in cmds)
    fresh = PolicyCore(Scripted(), CoreConfig())
    assert fresh.set_depth(np.ones((64, 64), np.float32), 0.0) is False  # dropped until the calibration
    assert fresh.watchdog.age_s("depth", 0.0) == math.inf
    fresh.set_camera_info(Feeder(tiny).intr, 0.0)
    with pytest.raises(ImageFormatError, match="64x48 but camera_info says 64x64"):
        fresh.set_depth(np.ones((48, 64), np.float32), 0.0)


def test_larger_camera_is_fitted_to_the_policy_input(tiny):
    pol = Scripted()
    core = PolicyCore(pol, CoreConfig(rate_hz=5.0))
    feeder = Feeder(tiny, CameraConfig(width_px=128, height_px=128))
    pose = pose_at(2.0, 0.1)
    cmds = run(core, feeder, 0.0, 0.1, lambda t: pose)
    assert pol.seen[0]["depth"].shape == (64, 64, 1) and pol.seen[0]["rgb"].shape == (64, 64, 3)
    # Min-pooled depth with the fitted intrinsics still measures the pillar.
    assert cmds[0][1].detection.min_distance_m == pytest.approx(pillar_distance_m(pose.pos_world_m), abs=0.03)


@pytest.mark.parametrize("hold_on_collision", [False, True])
def test_onboard_collision(tiny, hold_on_collision):
    core = PolicyCore(Scripted(), CoreConfig(rate_hz=5.0, hold_on_collision=hold_on_collision))
    pose = pose_at(3.15)  # 0.439 m from the pillar surface < 0.45 m threshold
    assert pillar_distance_m(pose.pos_world_m) < core.cfg.detector.threshold_m
    (t, c), *_ = run(core, Feeder(tiny), 0.0, 0.1, lambda t: pose)
    if hold_on_collision:
        assert c.mode == HOLD and c.reason.startswith("onboard collision")
    else:
        assert c.mode == FLY and c.detection.collision and c.reward_terms == {"collision": -1.0}


def test_listeners_get_every_flown_step(tiny):
    logs = []
    core = PolicyCore(Scripted(), CoreConfig(rate_hz=5.0), log=lambda lvl, m: logs.append((lvl, m)))
    got = []

    def broken(record):
        raise RuntimeError("learner bug")

    core.listeners += [broken, got.append]  # a failing listener neither stops the others nor the waypoints
    cmds = run(core, Feeder(tiny), 0.0, 1.0, lambda t: pose_at(1.0))
    assert cmds and [r.command for r in got] == [c for _, c in cmds if c.mode == FLY]
    assert got[0].obs["depth"].shape == (64, 64, 1)
    assert any("learner bug" in m for lvl, m in logs if lvl == "error")


def test_rgb_only_policy_without_detection_needs_no_depth(tiny):
    class RgbOnly(Scripted):
        obs_keys = ("rgb",)

    core = PolicyCore(RgbOnly(), CoreConfig(detect=False))
    assert core.required == ("rgb", "odom")
    f = Feeder(tiny)
    frame = f.frame(pose_at(1.0))
    core.set_rgb(frame.rgb[0], 0.0)
    core.set_odometry(pose_at(1.0), 0.0)
    c = core.tick(0.0)
    assert c.mode == FLY and c.detection is None and c.reward_terms == {}


def test_core_with_the_detector_runs_numba_on_one_thread(tiny):
    """One frame per tick: the detector's numba pool would only add latency (scannav.threads). numba's
    thread count is per thread, so it must hold on the thread that ticks, like the node's tick thread."""
    import threading

    import numba

    seen = []

    class Spy(Scripted):
        def act(self, obs):  # called by the tick right after the detector ran
            seen.append(numba.get_num_threads())
            return super().act(obs)

    core = PolicyCore(Spy(), CoreConfig(detect=True, rate_hz=5.0))

    def tick_thread():
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        run(core, Feeder(tiny), 0.0, 0.5, lambda t: pose_at(1.0))

    t = threading.Thread(target=tick_thread)
    t.start()
    t.join()
    assert seen and all(n == 1 for n in seen), seen


class Stacked(Scripted):
    """A policy trained on the last 3 frames (EnvConfig.frame_stack = 3)."""

    frame_stack = 3


def test_frame_stack_policy_gets_the_rolling_buffer_refilled_after_a_hold(tiny):
    """Slot 0 is the frame a single-frame policy gets at the same decision; slot j + 1 is slot j of the
    decision before; the first decision, and the first after a hold, have every slot equal."""
    k, drift = 3, lambda t: pose_at(1.0 + 0.2 * t, yaw=0.1 * t)
    images = lambda t: t <= 1.0 + 1e-9 or t >= 1.6  # noqa: E731  (a stale camera holds in between)
    one, many = Scripted(), Stacked()
    c1 = run(PolicyCore(one, CoreConfig(rate_hz=5.0)), Feeder(tiny), 0.0, 2.4, drift, images)
    core = PolicyCore(many, CoreConfig(rate_hz=5.0))
    ck = run(core, Feeder(tiny), 0.0, 2.4, drift, images)
    assert core.frame_stack == k and [c.mode for _, c in c1] == [c.mode for _, c in ck]
    flown = [c.mode == FLY for _, c in ck]
    assert HOLD in [c.mode for _, c in ck] and len(many.seen) == sum(flown) >= 8
    slot = lambda o, key, j: o[key][..., (3 if key == "rgb" else 1) * j:(3 if key == "rgb" else 1) * (j + 1)]  # noqa: E731
    # A decision starts a fresh history when it is the first or follows a hold.
    fresh = [i == 0 or not ck[i - 1][1].mode == FLY for i, (_, c) in enumerate(ck) if c.mode == FLY]
    assert fresh.count(True) == 2
    for n, (o1, ok) in enumerate(zip(one.seen, many.seen)):
        assert ok["rgb"].shape == (64, 64, 9) and ok["depth"].shape == (64, 64, 3)
        for key in ("rgb", "depth"):
            assert slot(ok, key, 0).tobytes() == o1[key].tobytes()
            for j in range(k - 1):
                want = slot(ok, key, 0) if fresh[n] else slot(many.seen[n - 1], key, j)
                assert slot(ok, key, j + 1).tobytes() == want.tobytes()
        if not fresh[n]:
            assert slot(ok, "depth", 0).tobytes() != slot(ok, "depth", 1).tobytes()  # the drone moved


def test_frame_stack_policy_smoke_test_feeds_stacked_blanks():
    from scannav.ros.policy import policy_frame_stack, smoke_test

    class Checks(Stacked):
        def act(self, obs):
            assert obs["rgb"].shape == (64, 64, 9) and obs["depth"].shape == (64, 64, 3)
            return super().act(obs)

    smoke_test(Checks(), (64, 64), "stacked")
    assert policy_frame_stack(Scripted()) == 1
    with pytest.raises(ValueError, match="frame_stack"):
        policy_frame_stack(type("Bad", (Scripted,), {"frame_stack": 0})())


def test_online_learning_policy_reports_its_networks_stack():
    """The node's --learn policy (SamplingPolicy) tells the core how many frames its network reads."""
    import torch

    from scannav.agent.config import NetworkConfig
    from scannav.agent.networks import PolicyNet
    from scannav.env.config import EnvConfig
    from scannav.env.scan_env import make_spaces
    from scannav.ros.online.acting import SamplingPolicy
    from scannav.ros.policy import smoke_test

    torch.manual_seed(0)
    net = PolicyNet(make_spaces(EnvConfig(frame_stack=2))[0], 3, NetworkConfig(conv1_channels=4, conv2_channels=8,
                                                                                hidden_units=16))
    pol = SamplingPolicy(net, ("rgb", "depth"), (64, 64), np.random.default_rng(0))
    assert pol.frame_stack == 2 and PolicyCore(pol, CoreConfig(detect=False)).frame_stack == 2
    smoke_test(pol, (64, 64), "learner")  # stacked blanks: the network runs on them


class Strided(Scripted):
    """A policy trained on 2 frames 2 decisions apart (EnvConfig.frame_stack = 2, frame_stride = 2)."""

    frame_stack = 2
    frame_stride = 2


def test_strided_policy_gets_every_other_frame_of_a_three_frame_buffer(tiny):
    """A stride-2 two-frame policy sees slots 0 and 2 of what a three-frame policy sees at the same decision,
    holds and refills included."""
    drift = lambda t: pose_at(1.0 + 0.2 * t, yaw=0.1 * t)  # noqa: E731
    images = lambda t: t <= 1.0 + 1e-9 or t >= 1.6  # noqa: E731  (a stale camera holds in between)
    three, strided = Stacked(), Strided()
    run(PolicyCore(three, CoreConfig(rate_hz=5.0)), Feeder(tiny), 0.0, 2.4, drift, images)
    core = PolicyCore(strided, CoreConfig(rate_hz=5.0))
    run(core, Feeder(tiny), 0.0, 2.4, drift, images)
    assert (core.frame_stack, core.frame_stride) == (2, 2) and len(strided.seen) == len(three.seen) >= 8
    for o3, o2 in zip(three.seen, strided.seen):
        assert o2["rgb"].shape == (64, 64, 6) and o2["depth"].shape == (64, 64, 2)
        assert o2["rgb"].tobytes() == np.concatenate([o3["rgb"][..., 0:3], o3["rgb"][..., 6:9]], -1).tobytes()
        assert o2["depth"].tobytes() == o3["depth"][..., [0, 2]].tobytes()
    assert sum(o["depth"][..., 0].tobytes() != o["depth"][..., 1].tobytes() for o in strided.seen) >= 4


def test_policy_frame_stride_is_read_and_checked():
    from scannav.ros.online.acting import SamplingPolicy
    from scannav.ros.policy import policy_frame_stride

    assert policy_frame_stride(Scripted()) == 1 and policy_frame_stride(Strided()) == 2
    with pytest.raises(ValueError, match="policy.frame_stride must be an int"):
        policy_frame_stride(type("Bad", (Strided,), {"frame_stride": 0})())
    with pytest.raises(ValueError, match="needs a frame stack"):
        policy_frame_stride(type("Bad", (Scripted,), {"frame_stride": 2})())

    class Net:  # just what SamplingPolicy reads of a PolicyNet before acting
        pre = type("Pre", (), {"frame_stack": 2})()

    pol = SamplingPolicy(Net(), ("rgb", "depth"), (64, 64), np.random.default_rng(0), frame_stride=3)
    assert pol.frame_stride == 3 and PolicyCore(pol, CoreConfig(detect=False)).frame_stride == 3
