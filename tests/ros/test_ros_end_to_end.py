"""End to end on a real roscore: the sim node (a subprocess) flies the ``tiny`` course for a policy node.

1. A scripted policy object served by :class:`PolicyNode` in this process:
   commands arrive at the configured rate, each waypoint is the closed-form
   step from the pose it was computed at, the drone advances along +x, the
   onboard obstacle distance equals the distance to the pillar, and
   ``rosbag record`` captures every topic.
2. The real command line, ``python -m scannav ros node --policy X.onnx``, as a
   subprocess: it flies the drone and exits cleanly on SIGINT.
"""

from __future__ import annotations

import math
import os
import subprocess
import time

import numpy as np
import pytest

from scannav.ros import INSTALL_HINT, ros_available

if not ros_available():
    if os.environ.get("SCANNAV_REQUIRE_ROS") == "1":
        raise ImportError(INSTALL_HINT)
    pytest.skip(INSTALL_HINT, allow_module_level=True)

import rosbag  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from std_msgs.msg import Bool, Float32  # noqa: E402

from scannav.ros.core import FLY, CoreConfig  # noqa: E402
from scannav.ros.node import PolicyNode, PolicyNodeConfig  # noqa: E402
from scannav.ros.sim_world import TickedWorld  # noqa: E402
from scannav.ros.topics import Topics  # noqa: E402
from scannav.world.course_yaml import load_course  # noqa: E402

TOPICS = Topics(mav="e2e")
RATE_HZ = 4.0
GAS = -0.5  # forward step 0 + 0.5 * (GAS + 1) * 0.6 = 0.15 m per command
STEP_M = 0.15
FLY_S = 3.0


def pillar_distance_m(pos) -> float:
    """Drone centre to the tiny course's pillar surface (vertical cylinder at (4, 0.4), r = 0.5 m)."""
    return math.hypot(4.0 - pos[0], 0.4 - pos[1]) - 0.5


class ScriptedForward:
    """Slow, straight, level flight."""

    obs_keys = ("rgb", "depth")

    def act(self, obs):
        assert obs["rgb"].shape == (64, 64, 3) and obs["depth"].shape == (64, 64, 1)
        return np.array([GAS, 0.0, 0.0])


@pytest.fixture(scope="module")
def sim(roscore, ros_node, ros_helpers, tmp_path_factory):
    """``scannav.ros.sim_node`` on the tiny course as a subprocess; yields its log path."""
    TickedWorld(load_course("tiny")).render()  # compile / fill the numba cache here, not in the child
    cmd = ros_helpers.python_module_cmd("scannav.ros.sim_node", "--course", "tiny", "--mav", TOPICS.mav)
    with ros_helpers.sim_process(roscore, cmd, TOPICS, tmp_path_factory.mktemp("sim") / "sim.log") as log_path:
        yield log_path


def reset_sim(ros_helpers) -> np.ndarray:
    """Put the drone back at the start; returns the start position once odometry shows it."""
    return ros_helpers.reset_sim(TOPICS, load_course("tiny").start.region.center_m)


def xyz(p) -> np.ndarray:
    return np.array([p.x, p.y, p.z])


def test_scripted_policy_flies_the_sim_and_rosbag_records_it(sim, roscore, recorder, ros_helpers, tmp_path):
    start = reset_sim(ros_helpers)
    odom = recorder(TOPICS.resolve("odometry"), Odometry)
    poses = recorder(TOPICS.resolve("command_pose"), PoseStamped)
    dists = recorder(TOPICS.resolve("obstacle_distance"), Float32)
    gt = recorder(TOPICS.resolve("gt_collision"), Bool)
    diags = recorder(TOPICS.resolve("diagnostics"), DiagnosticArray)
    names = ["command_pose", "command_trajectory", "odometry", "rgb", "depth", "camera_info", "obstacle_distance",
             "collision", "diagnostics"]
    bag_path = tmp_path / "e2e.bag"
    bag = subprocess.Popen(["rosbag", "record", "-O", str(bag_path), "/tf", *[TOPICS.resolve(n) for n in names]],
                           env=roscore.env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT,
                           start_new_session=True)
    node = PolicyNode(ScriptedForward(), PolicyNodeConfig(core=CoreConfig(rate_hz=RATE_HZ), topics=TOPICS))
    records = []
    node.core.listeners.append(records.append)
    out_cmds = []  # every command the node published, in order: decisions and watchdog holds alike
    node.command_listeners.append(lambda t, cmd: out_cmds.append(cmd))
    try:
        ros_helpers.wait_connected(node.pub_pose, 2)  # our recorder and rosbag
        ros_helpers.wait_connected(node.pub_dist, 2)
        node.start()
        assert poses.wait_for(lambda t, m: True, 10.0), "no command within 10 s"
        time.sleep(FLY_S)
    finally:
        node.shutdown()
        rc = ros_helpers.stop_process(bag)
    time.sleep(0.3)  # let the last messages land

    fly = [r for r in records if r.command.mode == FLY]
    cmds = poses.snapshot()
    # 1. Commands at the configured rate (the sim streams at 30 Hz, so no holds in between).
    t = np.array([tt for tt, _ in cmds])
    assert len(cmds) >= FLY_S * RATE_HZ - 1
    assert np.mean(np.diff(t)) == pytest.approx(1.0 / RATE_HZ, rel=0.1)
    assert len(fly) >= 0.9 * len(records)
    # 2. Each waypoint is the pose it was computed from plus STEP_M along the heading, same height.
    for r in fly:
        p, yaw = r.pose.pos_world_m, r.pose.yaw_rad
        np.testing.assert_allclose(r.command.pos_world_m, p + [STEP_M * math.cos(yaw), STEP_M * math.sin(yaw), 0.0],
                                   atol=1e-9)
    sent = [xyz(m.pose.position) for _, m in cmds]
    made = [c.pos_world_m for c in out_cmds][:len(sent)]
    # What went over the wire is what the node published. (Not only the core's decisions: on a loaded
    # machine a late frame makes the watchdog publish a hold, which PolicyCore.listeners do not see.)
    np.testing.assert_allclose(sent, made, atol=1e-12)
    decided = {tuple(r.command.pos_world_m) for r in fly}
    assert sum(tuple(c.pos_world_m) in decided for c in out_cmds) >= len(fly) - 1
    # 3. The drone advanced along +x, straight and level, without touching anything.
    end = xyz(odom.snapshot()[-1][1].pose.pose.position)
    print(f"flew {end[0] - start[0]:.2f} m along +x in {FLY_S} s at {RATE_HZ} Hz")
    assert end[0] - start[0] >= 1.0
    assert abs(end[1] - start[1]) < 0.05 and abs(end[2] - start[2]) < 0.05
    assert not gt.snapshot()
    # 4. Onboard obstacle distance: the pillar, in closed form, at the pose of each decision.
    published = [m.data for _, m in dists.snapshot()]
    assert len(published) == len(fly)
    for r, d in zip(fly, published):
        assert d == pytest.approx(pillar_distance_m(r.pose.pos_world_m), abs=0.03)
    assert published[-1] < published[0] - 0.5  # getting closer to the pillar
    assert diags.snapshot()[-1][1].status[0].values[0].value in ("fly", "hold")
    # 5. rosbag record captured every topic with the right types and about the right counts.
    assert bag_path.exists(), f"rosbag did not write its bag on SIGINT (exit status {rc})"
    assert rc == 0, f"rosbag record exited with {rc} on SIGINT (its bag was written)"
    with rosbag.Bag(str(bag_path)) as b:
        info = b.get_type_and_topic_info().topics
        bag_cmds = [m for _, m, _ in b.read_messages(topics=[TOPICS.resolve("command_pose")])]
    want_types = {"command_pose": "geometry_msgs/PoseStamped",
                  "command_trajectory": "trajectory_msgs/MultiDOFJointTrajectory",
                  "odometry": "nav_msgs/Odometry", "rgb": "sensor_msgs/Image", "depth": "sensor_msgs/Image",
                  "camera_info": "sensor_msgs/CameraInfo", "obstacle_distance": "std_msgs/Float32",
                  "collision": "std_msgs/Bool", "diagnostics": "diagnostic_msgs/DiagnosticArray"}
    for n, typ in want_types.items():
        assert info[TOPICS.resolve(n)].msg_type == typ, n
    assert info["/tf"].msg_type == "tf2_msgs/TFMessage"
    assert abs(len(bag_cmds) - len(cmds)) <= 1
    np.testing.assert_allclose([xyz(m.pose.position) for m in bag_cmds[:3]], sent[:3], atol=1e-12)
    assert info[TOPICS.resolve("odometry")].message_count >= 0.8 * 50 * FLY_S
    assert info[TOPICS.resolve("depth")].message_count >= 0.8 * 30 * FLY_S



def test_cli_node_serves_an_onnx_policy_and_stops_on_sigint(sim, roscore, recorder, ros_helpers, tmp_path):
    start = reset_sim(ros_helpers)
    ros_helpers.write_constant_onnx(tmp_path / "fwd.onnx", [GAS, 0.0, 0.0])
    poses = recorder(TOPICS.resolve("command_pose"), PoseStamped)
    odom = recorder(TOPICS.resolve("odometry"), Odometry)
    log_path = tmp_path / "node.log"
    cmd = ros_helpers.python_module_cmd("scannav", "ros", "node", "--policy", str(tmp_path / "fwd.onnx"),
                                        "--mav", TOPICS.mav, "--rate", str(RATE_HZ), "--course", "tiny")
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(cmd, env=roscore.env, cwd=ros_helpers.repo, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True)
        try:
            got = poses.wait_for(lambda t, m: xyz(m.pose.position)[0] > start[0] + 0.05, 60.0)
            assert got is not None, f"no waypoint from the CLI node; log:\n{log_path.read_text()[-3000:]}"
            time.sleep(1.0)
        finally:
            t_int = time.monotonic()
            rc = ros_helpers.stop_process(proc)
    assert rc == 0, f"node exited with {rc}; log:\n{log_path.read_text()[-3000:]}"
    assert time.monotonic() - t_int < 10.0
    assert xyz(odom.snapshot()[-1][1].pose.pose.position)[0] - start[0] > 0.3
    assert "scannav policy node up" in log_path.read_text()
