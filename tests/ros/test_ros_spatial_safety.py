"""Quaternion/rotation conversions and the freshness watchdog (no ROS needed)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scannav.ros.safety import HoldLatch, Pose, SafetyConfig, Watchdog
from scannav.ros.spatial import quat_from_rot, quat_from_yaw, rot_from_quat, wrap_angle, yaw_from_quat, yaw_from_rot


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def test_quaternion_of_a_yaw_is_the_textbook_one():
    # q = (0, 0, sin(y/2), cos(y/2)) rotates by y about z.
    for yaw in (-3.0, -0.5, 0.0, 1.0, 3.1):
        np.testing.assert_allclose(rot_from_quat(quat_from_yaw(yaw)), _rz(yaw), atol=1e-12)
        assert yaw_from_quat(quat_from_yaw(yaw)) == pytest.approx(yaw, abs=1e-12)


def test_rotation_quaternion_round_trip_on_random_attitudes():
    rng = np.random.default_rng(0)
    for _ in range(200):
        yaw, pitch, roll = rng.uniform(-math.pi, math.pi), rng.uniform(-1.4, 1.4), rng.uniform(-math.pi, math.pi)
        r = _rz(yaw) @ _ry(pitch) @ _rx(roll)
        q = quat_from_rot(r)
        assert q[3] >= 0 and np.linalg.norm(q) == pytest.approx(1.0)
        np.testing.assert_allclose(rot_from_quat(q), r, atol=1e-12)
        assert wrap_angle(yaw_from_rot(r) - yaw) == pytest.approx(0.0, abs=1e-9)


def test_near_180_degree_rotations_are_stable():
    for axis in np.eye(3):
        r = np.eye(3) * -1 + 2 * np.outer(axis, axis)  # rotation by pi about ``axis``
        np.testing.assert_allclose(rot_from_quat(quat_from_rot(r)), r, atol=1e-12)


def test_bad_quaternions_raise():
    with pytest.raises(ValueError, match="zero length"):
        rot_from_quat([0, 0, 0, 0])
    with pytest.raises(ValueError, match="finite"):
        rot_from_quat([0, 0, np.nan, 1])


def test_watchdog_names_the_stale_stream():
    wd = Watchdog(SafetyConfig(max_image_age_s=0.1, max_odom_age_s=0.2))
    req = ("rgb", "depth", "odom")
    assert wd.verdict(0.0, req).reason == "no rgb yet"
    for s in req:
        wd.stamp(s, 1.0)
    assert wd.verdict(1.0999, req).ok
    v = wd.verdict(1.1001, req)
    assert not v.ok and v.reason == "rgb stale (0.100 s > 0.100 s)"
    wd.stamp("rgb", 1.15)
    wd.stamp("depth", 1.15)
    assert wd.verdict(1.1999, req).ok
    assert wd.verdict(1.2001, req).reason.startswith("odom stale")
    with pytest.raises(ValueError, match="unknown stream"):
        wd.stamp("lidar", 0.0)


def test_watchdog_drops_frames_with_old_stamps_when_asked():
    wd = Watchdog(SafetyConfig(max_header_lag_s=0.5))
    assert not wd.stamp("rgb", 1.0, header_age_s=0.6)
    assert wd.age_s("rgb", 1.0) == math.inf
    assert wd.stamp("rgb", 1.0, header_age_s=0.4)


def test_hold_latch_keeps_the_first_pose():
    p1 = Pose(np.array([1.0, 2.0, 3.0]), np.eye(3), 0.0)
    p2 = Pose(np.array([5.0, 5.0, 5.0]), np.eye(3), 1.0)
    latch = HoldLatch()
    assert latch.engage(None, "no odom") is None and not latch.holding
    assert latch.engage(p1, "rgb stale") is p1
    assert latch.engage(p2, "odom stale") is p1 and latch.reason == "rgb stale"
    latch.release()
    assert not latch.holding and latch.engage(p2, "x") is p2


def test_safety_config_validates():
    with pytest.raises(ValueError, match="max_image_age_s"):
        SafetyConfig(max_image_age_s=0.0)
