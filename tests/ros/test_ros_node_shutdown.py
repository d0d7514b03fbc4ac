"""The real ``scannav ros node`` process on SIGINT/SIGTERM: one last hold at the current pose, then exit 0.

The node (a subprocess, as deployed) flies a constant depth-only ONNX policy
on fake sensors published from this process: odometry at a fixed pose, a
constant depth image and its camera_info. While it is flying it gets the signal;
the last ``command_pose`` it sends must be a hold at that pose (not one more
waypoint), its diagnostics must say why, and its stderr must be free of
rospy's "publish() to a closed topic" and of tracebacks.
"""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time

import numpy as np
import pytest

from scannav.ros import INSTALL_HINT, ros_available

if not ros_available():
    if os.environ.get("SCANNAV_REQUIRE_ROS") == "1":
        raise ImportError(INSTALL_HINT)
    pytest.skip(INSTALL_HINT, allow_module_level=True)

import rospy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image  # noqa: E402

from scannav.config import CameraConfig  # noqa: E402
from scannav.ros import msgs  # noqa: E402
from scannav.ros.topics import Topics  # noqa: E402
from scannav.ros.spatial import quat_from_yaw, rot_from_quat  # noqa: E402

TOPICS = Topics(mav="shutdown_test")
POSE = np.array([1.25, -0.5, 1.5])
YAW = 0.3
PERIOD_S = 0.05  # fake sensors at 20 Hz
RATE_HZ = 5.0



class FakeSensors:
    """Odometry at POSE/YAW, a constant 5 m depth image and its camera_info, at 20 Hz on a daemon thread."""

    def __init__(self):
        cam = CameraConfig()
        self.depth = np.full((cam.height_px, cam.width_px), 5.0, np.float32)
        self.cam = cam
        self.pubs = {k: rospy.Publisher(TOPICS.resolve(k), m, queue_size=5) for k, m in
                     (("depth", Image), ("camera_info", CameraInfo), ("odometry", Odometry))}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def _loop(self):
        rot = rot_from_quat(quat_from_yaw(YAW))
        while not self._stop.is_set():
            stamp = rospy.Time.now()
            self.pubs["odometry"].publish(msgs.odometry(POSE, rot, np.zeros(3), stamp, "world", "base_link"))
            self.pubs["camera_info"].publish(msgs.camera_info(self.cam, stamp, "cam"))
            self.pubs["depth"].publish(msgs.depth_image(self.depth, stamp, "cam"))
            self._stop.wait(PERIOD_S)

    def start(self):
        self._thread.start()
        return self

    def stop(self):
        self._stop.set()
        self._thread.join(2.0)
        for p in self.pubs.values():
            p.unregister()


def xyz(p) -> np.ndarray:
    return np.array([p.x, p.y, p.z])


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_publishes_a_final_hold_at_the_current_pose_and_exits_cleanly(sig, roscore, ros_node, recorder,
                                                                             ros_helpers, tmp_path):
    ros_helpers.write_constant_onnx(tmp_path / "fwd.onnx", [-0.5, 0.0, 0.0])
    poses = recorder(TOPICS.resolve("command_pose"), PoseStamped)
    diags = recorder(TOPICS.resolve("diagnostics"), DiagnosticArray)
    sensors = FakeSensors().start()
    out_path, err_path = tmp_path / "node.out", tmp_path / "node.err"
    cmd = ros_helpers.python_module_cmd("scannav", "ros", "node", "--policy", str(tmp_path / "fwd.onnx"),
                                        "--mav", TOPICS.mav, "--rate", str(RATE_HZ), "--no-detect",
                                        "--no-trajectory")
    try:
        with open(out_path, "wb") as out, open(err_path, "wb") as err:
            proc = subprocess.Popen(cmd, env=roscore.env, cwd=ros_helpers.repo, stdout=out, stderr=err,
                                    start_new_session=True)
            try:
                # Flying (a waypoint ahead of the pose): the tick thread is busy when the signal lands.
                flying = poses.wait_for(lambda t, m: not np.allclose(xyz(m.pose.position), POSE), 60.0)
                assert flying is not None, (f"the node never flew; stderr:\n{err_path.read_text()[-3000:]}\n"
                                            f"stdout:\n{out_path.read_text()[-2000:]}")
                time.sleep(0.5)
            finally:
                t_sig = time.monotonic()
                if proc.poll() is None:
                    os.killpg(proc.pid, sig)
                try:
                    rc = proc.wait(10.0)
                except subprocess.TimeoutExpired:
                    rc = ros_helpers.stop_process(proc)
                exit_s = time.monotonic() - t_sig
        time.sleep(0.3)  # let the last messages land
    finally:
        sensors.stop()
    stderr = err_path.read_text()
    print(f"exited {exit_s:.2f} s after {sig.name}")
    assert exit_s < 10.0
    assert rc == 0, f"node exited with {rc}; stderr:\n{stderr[-3000:]}"
    assert "closed topic" not in stderr and "Traceback" not in stderr, stderr[-3000:]
    # The last command is the hold at the current pose (the node never moved, so also at its heading).
    sent = poses.snapshot()
    assert len(sent) >= 2
    last = sent[-1][1]
    np.testing.assert_allclose(xyz(last.pose.position), POSE, atol=1e-12)
    assert msgs.yaw_of_quaternion_msg(last.pose.orientation) == pytest.approx(YAW, abs=1e-9)
    assert not np.allclose(xyz(sent[-2][1].pose.position), POSE), "the node was holding before the signal"
    status = diags.snapshot()[-1][1].status[0]
    values = {kv.key: kv.value for kv in status.values}
    assert values["mode"] == "hold" and values["reason"].startswith("shutdown"), values
    assert status.level == status.WARN
