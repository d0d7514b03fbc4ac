"""The policy node on a real roscore: hold-position on input loss, and survival of malformed input.

A fake sensor thread in this process publishes RGB-D frames rendered in the
``tiny`` course, the depth CameraInfo and odometry at 50 Hz; the node under
test runs in the same process (one rospy node hosts both) and talks to it over
TCPROS like any other node.
"""

from __future__ import annotations

import os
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
from scannav.ros.core import CoreConfig  # noqa: E402
from scannav.ros.node import PolicyNode, PolicyNodeConfig  # noqa: E402
from scannav.ros.topics import Topics  # noqa: E402
from scannav.sensors.camera import Camera  # noqa: E402
from scannav.world.course_yaml import load_course  # noqa: E402

POSE = np.array([1.0, 0.0, 1.5])
PERIOD_S = 0.02  # fake sensor rate 50 Hz
RATE_HZ = 5.0


class Forward:
    """Scripted policy: gas 0 (half the maximum forward step, 0.3 m), no turn, no climb."""

    def act(self, obs):
        return np.array([0.0, 0.0, 0.0])


class FakeSensors:
    """Publishes rgb, depth, camera_info and odometry at 50 Hz; streams can be cut or corrupted."""

    def __init__(self, topics: Topics, helpers):
        cam = CameraConfig()
        frame = Camera(load_course("tiny").geometry, cam).render_one(POSE, np.eye(3))
        self.rgb, self.depth = frame.rgb[0], frame.depth_m[0]
        self.cam = cam
        self.images_on = self.odom_on = True
        self.bad_rgb: Image | None = None  # published between good frames when set
        self.bad_depth: Image | None = None
        self.only_bad = False
        self.bad_info: CameraInfo | None = None  # published instead of the true calibration when set
        self.depth_encoding = "32FC1"
        self.last_image_t = 0.0
        self._n = 0
        t = topics
        self.pubs = {k: rospy.Publisher(t.resolve(k), m, queue_size=5) for k, m in
                     (("rgb", Image), ("depth", Image), ("camera_info", CameraInfo), ("odometry", Odometry))}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self.helpers = helpers

    def start(self, n_subscribers=1):
        for p in self.pubs.values():
            self.helpers.wait_connected(p, n_subscribers)
        self._thread.start()
        return self

    def _loop(self):
        next_t = time.monotonic()
        while not self._stop.is_set():
            now, stamp = time.monotonic(), rospy.Time.now()
            if self.odom_on:
                self.pubs["odometry"].publish(msgs.odometry(POSE, np.eye(3), np.zeros(3), stamp, "world", "base_link"))
            if self.images_on:
                info = self.bad_info or msgs.camera_info(self.cam, stamp, "cam")
                self.pubs["camera_info"].publish(info)
                if not self.only_bad:
                    self.pubs["rgb"].publish(msgs.rgb_image(self.rgb, stamp, "cam"))
                    self.pubs["depth"].publish(msgs.depth_image(self.depth, stamp, "cam", self.depth_encoding))
                    self.last_image_t = time.monotonic()
                # Bad frames every other period (every period when only_bad), between the good ones.
                if self.only_bad or self._n % 2:
                    if self.bad_rgb is not None:
                        self.pubs["rgb"].publish(self.bad_rgb)
                    if self.bad_depth is not None:
                        self.pubs["depth"].publish(self.bad_depth)
            self._n += 1
            next_t = max(next_t + PERIOD_S, now)
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def stop(self):
        self._stop.set()
        self._thread.join(2.0)
        for p in self.pubs.values():
            p.unregister()


@pytest.fixture
def rig(ros_node, recorder, ros_helpers, request):
    """A policy node + fake sensors on their own namespace, with recorders on its outputs."""
    topics = Topics(mav=request.node.name.replace("[", "_").replace("]", "").replace("-", "_")[:40])
    node = PolicyNode(Forward(), PolicyNodeConfig(core=CoreConfig(rate_hz=RATE_HZ), topics=topics)).start()
    poses = recorder(topics.resolve("command_pose"), PoseStamped)
    diags = recorder(topics.resolve("diagnostics"), DiagnosticArray)
    sensors = FakeSensors(topics, ros_helpers).start()
    ros_helpers.wait_connected(node.pub_pose)
    ros_helpers.wait_connected(node.pub_diag)
    yield node, sensors, poses, diags
    sensors.stop()
    node.shutdown()


def is_hold(msg: PoseStamped) -> bool:
    p = msg.pose.position
    return bool(np.allclose([p.x, p.y, p.z], POSE, atol=1e-12))


def diag_values(msg: DiagnosticArray) -> dict[str, str]:
    return {kv.key: kv.value for kv in msg.status[0].values}


def wait_flying(node, poses, diags, timeout_s=30.0):
    """Wait for the first real waypoint; on failure say what the node was doing."""
    if poses.wait_for(lambda t, m: not is_hold(m), timeout_s) is None:
        last = diags.snapshot()[-1:]
        why = last[0][1].status[0].message if last else "no diagnostics at all"
        now = time.monotonic()
        ages = {k: node.core.watchdog.age_s(k, now) for k in node.core.required}
        raise AssertionError(f"the node never flew: {why}; rejected {node.n_rejected}; "
                             f"{len(poses.snapshot())} poses received; input ages {ages}; "
                             f"tick thread alive {node._thread.is_alive()}")


def test_image_loss_gives_hold_position_within_the_limit(rig):
    node, sensors, poses, diags = rig
    wait_flying(node, poses, diags)
    time.sleep(0.5)
    sensors.images_on = False
    time.sleep(PERIOD_S)  # let the sensor thread finish its current frame
    t_last = sensors.last_image_t
    hit = poses.wait_for(lambda t, m: t > t_last and is_hold(m), 2.0)
    assert hit is not None, "no hold-position after the image stream was cut"
    t_hold, hold = hit
    delay = t_hold - t_last
    print(f"hold-position {1000 * delay:.0f} ms after the last image (limit 100 ms + 20 ms watchdog period)")
    assert 0.1 - 0.01 <= delay <= 0.1 + 0.02 + 0.06
    assert hold.pose.orientation.w == pytest.approx(1.0) and hold.header.frame_id == "world"
    # Nothing but holds while the images stay away, at the command rate, with the reason in the diagnostics.
    time.sleep(1.0)
    cut = [(t, m) for t, m in poses.snapshot() if t >= t_hold]
    assert all(is_hold(m) for _, m in cut)
    assert len(cut) == pytest.approx((cut[-1][0] - t_hold) * RATE_HZ + 1, abs=1)
    d = diags.snapshot()[-1][1]
    assert d.status[0].message.startswith("rgb stale") and diag_values(d)["mode"] == "hold"
    # Images back: flying resumes.
    sensors.images_on = True
    t_back = time.monotonic()
    assert poses.wait_for(lambda t, m: t > t_back and not is_hold(m), 1.0 / RATE_HZ + 0.3)


def test_stale_odometry_gives_hold(rig):
    node, sensors, poses, diags = rig
    wait_flying(node, poses, diags)
    sensors.odom_on = False
    t_cut = time.monotonic()
    hit = diags.wait_for(lambda t, m: t > t_cut and m.status[0].message.startswith("odom stale"), 2.0)
    assert hit is not None and hit[0] - t_cut <= 0.2 + 0.02 + 0.08
    hold = poses.wait_for(lambda t, m: t >= hit[0] - 0.01 and is_hold(m), 1.0)
    assert hold is not None


def _bad_images(sensors):
    good = msgs.rgb_image(sensors.rgb, rospy.Time.now(), "cam")
    wrong_encoding = replace_msg(good, encoding="mono8")
    wrong_step = replace_msg(good, step=good.step - 3)
    truncated = replace_msg(good, data=good.data[:-10])
    small = msgs.depth_image(sensors.depth[:32, :32], rospy.Time.now(), "cam")  # camera_info says 64x64
    return [wrong_encoding, wrong_step, truncated], small


def replace_msg(msg, **kw):
    out = Image(header=msg.header, height=msg.height, width=msg.width, encoding=msg.encoding,
                is_bigendian=msg.is_bigendian, step=msg.step, data=msg.data)
    for k, v in kw.items():
        setattr(out, k, v)
    return out


def test_malformed_images_are_rejected_and_the_node_keeps_flying(rig):
    node, sensors, poses, diags = rig
    wait_flying(node, poses, diags)
    bad_rgbs, bad_depth = _bad_images(sensors)
    sensors.depth_encoding = "16UC1"  # millimetre depth is a valid stream too
    t0 = time.monotonic()
    for bad in bad_rgbs:  # interleaved with good frames: the good ones keep the node flying
        sensors.bad_rgb, sensors.bad_depth = bad, bad_depth
        time.sleep(0.4)
    sensors.bad_rgb = sensors.bad_depth = None
    during = [(t, m) for t, m in poses.snapshot() if t > t0]
    # Good frames keep arriving every 20 ms, so the node keeps flying (a hold would need 100 ms of
    # lost good frames; allow one for a loaded machine, where queue_size=1 may drop a few).
    assert len(during) >= 1.2 * RATE_HZ - 1 and sum(is_hold(m) for _, m in during) <= 1
    assert node.n_rejected["rgb"] >= 3 * 5 and node.n_rejected["depth"] >= 3 * 5
    # Only bad frames: the node holds (no valid image) but stays up, then flies again.
    sensors.bad_rgb, sensors.only_bad = bad_rgbs[0], True
    t1 = time.monotonic()
    assert poses.wait_for(lambda t, m: t > t1 and is_hold(m), 1.0)
    sensors.bad_rgb, sensors.only_bad = None, False
    t2 = time.monotonic()
    assert poses.wait_for(lambda t, m: t > t2 and not is_hold(m), 1.0)
    last = diag_values(diags.snapshot()[-1][1])
    assert int(last["rejected/rgb"]) >= 15 and int(last["rejected/depth"]) >= 15


def test_camera_info_that_does_not_fit_is_rejected(rig):
    node, sensors, poses, diags = rig
    wait_flying(node, poses, diags)
    bad = msgs.camera_info(CameraConfig(), rospy.Time.now(), "cam")
    bad.K = list(bad.K)
    bad.K[4] *= 1.5  # fy != fx
    t0 = time.monotonic()
    sensors.bad_info = bad
    hit = diags.wait_for(lambda t, m: t > t0 and "camera_info rejected" in m.status[0].message, 2.0)
    sensors.bad_info = None
    assert hit is not None and "square pixels" in hit[1].status[0].message
    t1 = time.monotonic()
    assert poses.wait_for(lambda t, m: t > t1 and not is_hold(m), 1.0)
