"""Conversions between ROS 1 messages and scannav's numpy types (needs rospy and the message packages).

Frames: poses are in the world/odometry frame (x along the course, y left,
z up); orientations are body (FLU) to world; images use the camera optical
frame (x right, y down, z forward). Waypoint orientations carry yaw only: the
low-level controller (RotorS' Lee position controller, or the sim node) takes
position and heading; roll and pitch follow from the dynamics.
"""

from __future__ import annotations

import math

import numpy as np
import rospy
from geometry_msgs.msg import Point, PoseStamped, Quaternion, Transform, TransformStamped, Twist, Vector3
from nav_msgs.msg import Odometry
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header
from tf2_msgs.msg import TFMessage
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from scannav.config import CameraConfig

from . import image_codec
from .image_codec import Intrinsics
from .safety import Pose
from .spatial import quat_from_rot, quat_from_yaw, rot_from_quat, yaw_from_rot


def header(stamp: rospy.Time, frame_id: str) -> Header:
    """A ``std_msgs/Header``."""
    return Header(stamp=stamp, frame_id=frame_id)


# ----- images ----------------------------------------------------------------------------------

def rgb_image(rgb: np.ndarray, stamp: rospy.Time, frame_id: str) -> Image:
    """``rgb8`` image of (H, W, 3) uint8."""
    return Image(header=header(stamp, frame_id), **image_codec.encode_rgb(rgb))


def depth_image(depth_m: np.ndarray, stamp: rospy.Time, frame_id: str, encoding: str = "32FC1") -> Image:
    """Depth image (H, W) metres as ``32FC1`` or ``16UC1`` (mm)."""
    return Image(header=header(stamp, frame_id), **image_codec.encode_depth(depth_m, encoding))


def camera_info(cfg: CameraConfig, stamp: rospy.Time, frame_id: str) -> CameraInfo:
    """Distortion-free pinhole ``CameraInfo`` of ``cfg`` (K and P in ROS's integer-pixel-centre convention)."""
    k = image_codec.ros_k_from_config(cfg)
    return CameraInfo(header=header(stamp, frame_id), height=cfg.height_px, width=cfg.width_px,
                      distortion_model="plumb_bob", D=[0.0] * 5, K=k,
                      R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                      P=[k[0], 0.0, k[2], 0.0, 0.0, k[4], k[5], 0.0, 0.0, 0.0, 1.0, 0.0])


def intrinsics(msg: CameraInfo) -> Intrinsics:
    """Our :class:`Intrinsics` from a ``CameraInfo`` (ValueError if uncalibrated or malformed)."""
    return image_codec.intrinsics_from_ros_k(msg.K, msg.width, msg.height)


def has_distortion(msg: CameraInfo) -> bool:
    """True if the ``CameraInfo`` lists non-zero distortion (the detector ignores it)."""
    return any(abs(float(d)) > 1e-6 for d in msg.D)


# ----- poses -----------------------------------------------------------------------------------

def _quat_msg(q: np.ndarray) -> Quaternion:
    return Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))


def _quat_arr(q: Quaternion) -> np.ndarray:
    return np.array([q.x, q.y, q.z, q.w], dtype=np.float64)


def pose_from_odometry(msg: Odometry) -> Pose:
    """Body pose from ``nav_msgs/Odometry`` (ValueError for a non-finite position or zero quaternion)."""
    p = msg.pose.pose.position
    pos = np.array([p.x, p.y, p.z], dtype=np.float64)
    if not np.isfinite(pos).all():
        raise ValueError(f"odometry position is not finite: {pos}")
    rot = rot_from_quat(_quat_arr(msg.pose.pose.orientation))
    return Pose(pos, rot, yaw_from_rot(rot))


def odometry(pos_world_m, rot_world_body, vel_world_mps, stamp: rospy.Time, frame_id: str,
             child_frame_id: str) -> Odometry:
    """``nav_msgs/Odometry``; the twist is in the child (body) frame as REP-105 specifies."""
    rot = np.asarray(rot_world_body, dtype=np.float64)
    v_body = rot.T @ np.asarray(vel_world_mps, dtype=np.float64)
    msg = Odometry(header=header(stamp, frame_id), child_frame_id=child_frame_id)
    msg.pose.pose.position = Point(*map(float, pos_world_m))
    msg.pose.pose.orientation = _quat_msg(quat_from_rot(rot))
    msg.twist.twist.linear = Vector3(*map(float, v_body))
    return msg


def pose_stamped(pos_world_m, yaw_rad: float, stamp: rospy.Time, frame_id: str) -> PoseStamped:
    """Waypoint as ``geometry_msgs/PoseStamped`` (orientation = yaw about world z)."""
    msg = PoseStamped(header=header(stamp, frame_id))
    msg.pose.position = Point(*map(float, pos_world_m))
    msg.pose.orientation = _quat_msg(quat_from_yaw(yaw_rad))
    return msg


def waypoint_from_pose(msg: PoseStamped) -> tuple[np.ndarray, float]:
    """(position (3,), yaw) of a commanded ``PoseStamped`` (ValueError if not finite / zero quaternion)."""
    p = msg.pose.position
    pos = np.array([p.x, p.y, p.z], dtype=np.float64)
    if not np.isfinite(pos).all():
        raise ValueError(f"commanded position is not finite: {pos}")
    return pos, yaw_from_rot(rot_from_quat(_quat_arr(msg.pose.orientation)))


def trajectory(pos_world_m, yaw_rad: float, stamp: rospy.Time, frame_id: str, time_from_start_s: float,
               joint_name: str = "base_link") -> MultiDOFJointTrajectory:
    """One-point ``MultiDOFJointTrajectory`` (RotorS' command format): reach the waypoint at ``time_from_start_s``."""
    t = Transform(translation=Vector3(*map(float, pos_world_m)), rotation=_quat_msg(quat_from_yaw(yaw_rad)))
    point = MultiDOFJointTrajectoryPoint(transforms=[t], velocities=[Twist()], accelerations=[Twist()],
                                         time_from_start=rospy.Duration.from_sec(time_from_start_s))
    return MultiDOFJointTrajectory(header=header(stamp, frame_id), joint_names=[joint_name], points=[point])


def waypoint_from_trajectory(msg: MultiDOFJointTrajectory) -> tuple[np.ndarray, float]:
    """(position, yaw) of a trajectory's *last* point: the sim flies straight to where the trajectory ends.

    Raises ValueError for an empty trajectory or a point without a transform.
    """
    if not msg.points:
        raise ValueError("trajectory has no points")
    last = msg.points[-1]
    if not last.transforms:
        raise ValueError("trajectory point has no transform")
    tr = last.transforms[0]
    pos = np.array([tr.translation.x, tr.translation.y, tr.translation.z], dtype=np.float64)
    if not np.isfinite(pos).all():
        raise ValueError(f"trajectory position is not finite: {pos}")
    return pos, yaw_from_rot(rot_from_quat(_quat_arr(tr.rotation)))


def transform_stamped(pos_m, rot, stamp: rospy.Time, parent: str, child: str) -> TransformStamped:
    """``geometry_msgs/TransformStamped`` placing ``child`` at (pos, rot) in ``parent``."""
    msg = TransformStamped(header=header(stamp, parent), child_frame_id=child)
    msg.transform.translation = Vector3(*map(float, pos_m))
    msg.transform.rotation = _quat_msg(quat_from_rot(rot))
    return msg


def tf_message(transforms: list[TransformStamped]) -> TFMessage:
    """``tf2_msgs/TFMessage`` for ``/tf`` or ``/tf_static``."""
    return TFMessage(transforms=transforms)


def yaw_of_quaternion_msg(q: Quaternion) -> float:
    """Heading (rad) of a ``geometry_msgs/Quaternion``."""
    return yaw_from_rot(rot_from_quat(_quat_arr(q)))


def stamp_age_s(stamp: rospy.Time) -> float:
    """Seconds between a header stamp and now on the ROS clock (0 for an unset stamp)."""
    if stamp.is_zero():
        return 0.0
    return max(0.0, (rospy.Time.now() - stamp).to_sec()) if math.isfinite(stamp.to_sec()) else 0.0
