"""Quaternions, rotation matrices and yaw, in ROS's (x, y, z, w) order.

Pure numpy (no ROS import), so the conversions are testable anywhere.
Frames: ``rot_world_body`` takes body (FLU) vectors to world vectors, as in
``docs/conventions.md``; a ROS pose's orientation is the same rotation
written as a unit quaternion ``q = (x, y, z, w)``.
"""

from __future__ import annotations

import math

import numpy as np


def rot_from_quat(q_xyzw) -> np.ndarray:
    """(3, 3) rotation matrix of quaternion ``(x, y, z, w)``; it is normalised first.

    Raises ValueError for a zero-length or non-finite quaternion (a ROS message
    left at its default ``(0, 0, 0, 0)`` is the usual culprit).
    """
    q = np.asarray(q_xyzw, dtype=np.float64).reshape(-1)
    if q.shape != (4,) or not np.isfinite(q).all():
        raise ValueError(f"quaternion must be 4 finite numbers (x, y, z, w), got {q_xyzw!r}")
    n = float(np.linalg.norm(q))
    if n < 1e-9:
        raise ValueError("quaternion has zero length (an unset orientation?)")
    x, y, z, w = q / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def quat_from_rot(rot) -> np.ndarray:
    """Unit quaternion ``(x, y, z, w)`` with ``w >= 0`` of a (3, 3) rotation matrix (Shepperd's method)."""
    r = np.asarray(rot, dtype=np.float64)
    if r.shape != (3, 3) or not np.isfinite(r).all():
        raise ValueError(f"rotation must be a finite (3, 3) matrix, got shape {r.shape}")
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    # Pick the largest of w, x, y, z to divide by, for numerical stability.
    if tr > max(r[0, 0], r[1, 1], r[2, 2]):
        s = 2.0 * math.sqrt(max(1.0 + tr, 0.0))
        q = np.array([(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s])
    elif r[0, 0] >= r[1, 1] and r[0, 0] >= r[2, 2]:
        s = 2.0 * math.sqrt(max(1.0 + r[0, 0] - r[1, 1] - r[2, 2], 0.0))
        q = np.array([0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s])
    elif r[1, 1] >= r[2, 2]:
        s = 2.0 * math.sqrt(max(1.0 + r[1, 1] - r[0, 0] - r[2, 2], 0.0))
        q = np.array([(r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s])
    else:
        s = 2.0 * math.sqrt(max(1.0 + r[2, 2] - r[0, 0] - r[1, 1], 0.0))
        q = np.array([(r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s, (r[1, 0] - r[0, 1]) / s])
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def quat_from_yaw(yaw_rad: float) -> np.ndarray:
    """Quaternion ``(x, y, z, w)`` of a pure rotation by ``yaw_rad`` about world z (CCW from +x)."""
    h = 0.5 * float(yaw_rad)
    return np.array([0.0, 0.0, math.sin(h), math.cos(h)])


def yaw_from_rot(rot) -> float:
    """Heading of the body x axis projected on the world x-y plane, radians CCW from +x.

    For ``rot = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` this is exactly ``yaw`` (|pitch| < 90 deg).
    """
    r = np.asarray(rot, dtype=np.float64)
    return math.atan2(r[1, 0], r[0, 0])


def yaw_from_quat(q_xyzw) -> float:
    """Heading (radians, CCW from +x) of the body x axis for quaternion ``(x, y, z, w)``."""
    return yaw_from_rot(rot_from_quat(q_xyzw))


def wrap_angle(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (float(angle_rad) + math.pi) % (2.0 * math.pi) - math.pi
