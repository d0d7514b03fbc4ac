"""ROS message conversions, through the real wire format (serialize -> deserialize); no roscore needed."""

from __future__ import annotations

import io
import math
import os

import numpy as np
import pytest

from scannav.ros import INSTALL_HINT, ros_available

if not ros_available():
    if os.environ.get("SCANNAV_REQUIRE_ROS") == "1":
        raise ImportError(INSTALL_HINT)
    pytest.skip(INSTALL_HINT, allow_module_level=True)

import rospy  # noqa: E402

from scannav.config import CameraConfig  # noqa: E402
from scannav.ros import msgs  # noqa: E402
from scannav.ros.image_codec import camera_config_from_intrinsics, decode_depth_m, decode_rgb  # noqa: E402
from scannav.ros.spatial import quat_from_yaw, rot_from_quat  # noqa: E402

STAMP = rospy.Time(12, 345)


def wire(msg):
    """Serialize and deserialize, as a subscriber would receive it."""
    buf = io.BytesIO()
    msg.serialize(buf)
    out = type(msg)()
    out.deserialize(buf.getvalue())
    return out


def _rot(yaw, pitch, roll):
    cy, sy, cp, sp, cr, sr = (f(a) for a in (yaw, pitch, roll) for f in (math.cos, math.sin))
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def test_images_survive_the_wire():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    depth = rng.uniform(0.1, 9.0, (48, 64)).astype(np.float32)
    m = wire(msgs.rgb_image(rgb, STAMP, "cam"))
    assert (m.encoding, m.header.frame_id, m.header.stamp) == ("rgb8", "cam", STAMP)
    np.testing.assert_array_equal(decode_rgb(m), rgb)
    np.testing.assert_array_equal(decode_depth_m(wire(msgs.depth_image(depth, STAMP, "cam")), 10.0), depth)
    mm = decode_depth_m(wire(msgs.depth_image(depth, STAMP, "cam", "16UC1")), 10.0)
    np.testing.assert_allclose(mm, depth, atol=5e-4)


def test_camera_info_describes_the_config():
    cfg = CameraConfig(width_px=64, height_px=64, hfov_deg=90.0)
    info = wire(msgs.camera_info(cfg, STAMP, "cam"))
    # 90 deg over 64 px: fx = 32; ROS pixel centres at integers put cx at 31.5.
    assert info.K[0] == pytest.approx(32.0) and info.K[2] == pytest.approx(31.5) and info.P[0] == info.K[0]
    assert not msgs.has_distortion(info)
    back = camera_config_from_intrinsics(msgs.intrinsics(info), CameraConfig())
    assert back.hfov_deg == pytest.approx(90.0) and (back.width_px, back.height_px) == (64, 64)


def test_odometry_round_trip_and_body_frame_twist():
    pos, r = np.array([1.0, -2.0, 1.5]), _rot(0.7, 0.1, -0.2)
    v_world = np.array([1.0, 0.5, -0.1])
    m = wire(msgs.odometry(pos, r, v_world, STAMP, "world", "base_link"))
    assert (m.header.frame_id, m.child_frame_id) == ("world", "base_link")
    pose = msgs.pose_from_odometry(m)
    np.testing.assert_allclose(pose.pos_world_m, pos)
    np.testing.assert_allclose(pose.rot_world_body, r, atol=1e-12)
    assert pose.yaw_rad == pytest.approx(0.7)
    tw = m.twist.twist.linear
    np.testing.assert_allclose(r @ [tw.x, tw.y, tw.z], v_world, atol=1e-12)  # REP-105: twist in the child frame


def test_unset_odometry_orientation_is_rejected():
    m = msgs.odometry(np.zeros(3), np.eye(3), np.zeros(3), STAMP, "world", "base_link")
    m.pose.pose.orientation.w = 0.0
    with pytest.raises(ValueError, match="zero length"):
        msgs.pose_from_odometry(m)


def test_waypoint_messages_round_trip():
    wp, yaw = np.array([3.0, 0.5, 1.2]), -2.5
    p = wire(msgs.pose_stamped(wp, yaw, STAMP, "world"))
    got, got_yaw = msgs.waypoint_from_pose(p)
    np.testing.assert_allclose(got, wp)
    assert got_yaw == pytest.approx(yaw)
    np.testing.assert_allclose(rot_from_quat([p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z,
                                              p.pose.orientation.w]), rot_from_quat(quat_from_yaw(yaw)))
    t = wire(msgs.trajectory(wp, yaw, STAMP, "world", 0.5, "base_link"))
    assert t.joint_names == ["base_link"] and t.points[0].time_from_start.to_sec() == pytest.approx(0.5)
    got, got_yaw = msgs.waypoint_from_trajectory(t)
    np.testing.assert_allclose(got, wp)
    assert got_yaw == pytest.approx(yaw)
    t.points = []
    with pytest.raises(ValueError, match="no points"):
        msgs.waypoint_from_trajectory(t)


def test_tf_message():
    r = _rot(0.3, 0.0, 0.0)
    tf = wire(msgs.tf_message([msgs.transform_stamped([1, 2, 3], r, STAMP, "world", "base_link")]))
    (t,) = tf.transforms
    assert (t.header.frame_id, t.child_frame_id) == ("world", "base_link")
    q = t.transform.rotation
    np.testing.assert_allclose(rot_from_quat([q.x, q.y, q.z, q.w]), r, atol=1e-12)
