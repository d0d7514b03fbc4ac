"""ROS 1 sim node: the embedded world behind RotorS-like topics (``scannav ros sim --course static``).

A stand-in for Gazebo + RotorS (paper §4) that needs neither. It publishes,
on the names of :class:`scannav.ros.topics.Topics`:

* ``odometry`` (``nav_msgs/Odometry``, world -> body, twist in the body frame)
  and ``/tf`` (world -> ``body_frame``) every physics tick (50 Hz);
* ``rgb`` (rgb8), ``depth`` (32FC1 m or 16UC1 mm) and ``camera_info`` at
  ``camera_hz``, stamped with the render time, in ``camera_frame`` (the body ->
  camera mount is on ``/tf_static``);
* ``gt_collision`` (``std_msgs/Bool``): ground-truth contact, for evaluation only;
* with ``publish_waypoints`` (``--publish-waypoints``), ``path``
  (``nav_msgs/Path``, latched, world frame): the course's default waypoint list,
  its route resampled every ``waypoint_spacing_m`` and ending at the goal
  region's centre (:func:`scannav.env.goal.route_waypoints`, what a navigator
  is trained on), so a navigator policy node flies the course end to end. It
  is published again after each ``reset``.

It accepts ``command_pose`` (``PoseStamped``) and ``command_trajectory``
(``MultiDOFJointTrajectory``; the last point is flown to) and flies toward the
latest command with the world's tracker (:class:`scannav.ros.sim_world.TickedWorld`);
``reset`` (``std_msgs/Empty``) puts the drone back at the course start.
Physics runs in real time on its own thread; when a tick overruns, the
schedule slips rather than bursting.
"""

from __future__ import annotations

import argparse
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import rospy
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry, Path
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Bool, Empty
from tf2_msgs.msg import TFMessage
from trajectory_msgs.msg import MultiDOFJointTrajectory

from scannav.config import WorldConfig
from scannav.env.goal import GoalConfig, route_waypoints
from scannav.sensors.camera import rot_body_optical

from . import msgs
from .sim_world import TickedWorld
from .topics import Topics, add_topic_args, stop_and_unregister, topics_from_args


@dataclass(frozen=True)
class SimNodeConfig:
    """Rates, frames and encodings of the sim node."""

    topics: Topics = field(default_factory=Topics)
    """Topic names."""
    world: WorldConfig = field(default_factory=WorldConfig)
    """Camera, flight limits (tick = 1 / physics_hz) and movers."""
    camera_hz: float = 30.0
    """Image + camera_info rate, Hz."""
    depth_encoding: str = "32FC1"
    """``32FC1`` (metres) or ``16UC1`` (millimetres)."""
    world_frame: str = "world"
    """Fixed frame of odometry and TF."""
    body_frame: str = "base_link"
    """Drone body frame (odometry child frame, TF child)."""
    camera_frame: str = "camera_optical"
    """Optical frame of the images (x right, y down, z forward)."""
    seed: int | None = None
    """Seed for the movers' start state (None: the course's s0)."""
    publish_waypoints: bool = False
    """Publish the course's waypoints on ``path`` (latched; again after each reset) for a navigator."""
    waypoint_spacing_m: float = GoalConfig().waypoint_spacing_m
    """Spacing of those waypoints along the route, metres (training's default)."""

    def __post_init__(self) -> None:
        if not self.waypoint_spacing_m > 0:
            raise ValueError(f"SimNodeConfig.waypoint_spacing_m must be > 0, got {self.waypoint_spacing_m}")
        if not self.camera_hz > 0:
            raise ValueError(f"SimNodeConfig.camera_hz must be > 0, got {self.camera_hz}")
        if self.depth_encoding not in ("32FC1", "16UC1"):
            raise ValueError(f"SimNodeConfig.depth_encoding must be 32FC1 or 16UC1, got {self.depth_encoding!r}")


class SimNode:
    """The ROS wrapper of a :class:`TickedWorld`. ``rospy.init_node`` must have been called."""

    def __init__(self, course, cfg: SimNodeConfig = SimNodeConfig()):
        self.cfg = cfg
        rng = None if cfg.seed is None else np.random.default_rng(cfg.seed)
        self.sim = TickedWorld(course, cfg.world, rng=rng)
        self._lock = threading.Lock()  # commands arrive on rospy threads, physics runs on ours
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        t = cfg.topics
        self.pub_odom = rospy.Publisher(t.resolve("odometry"), Odometry, queue_size=10)
        self.pub_rgb = rospy.Publisher(t.resolve("rgb"), Image, queue_size=2)
        self.pub_depth = rospy.Publisher(t.resolve("depth"), Image, queue_size=2)
        self.pub_info = rospy.Publisher(t.resolve("camera_info"), CameraInfo, queue_size=2)
        self.pub_gt = rospy.Publisher(t.resolve("gt_collision"), Bool, queue_size=10)
        self.pub_tf = rospy.Publisher("/tf", TFMessage, queue_size=50)
        self.pub_tf_static = rospy.Publisher("/tf_static", TFMessage, queue_size=1, latch=True)
        self._subs = [
            rospy.Subscriber(t.resolve("command_pose"), PoseStamped, self._on_pose, queue_size=1),
            rospy.Subscriber(t.resolve("command_trajectory"), MultiDOFJointTrajectory, self._on_traj, queue_size=1),
            rospy.Subscriber(t.resolve("reset"), Empty, self._on_reset, queue_size=1),
        ]
        cam = cfg.world.camera
        self.pub_tf_static.publish(msgs.tf_message([msgs.transform_stamped(
            cam.mount_pos_body_m, rot_body_optical(cam), rospy.Time.now(), cfg.body_frame, cfg.camera_frame)]))
        self.n_commands = 0
        """Commands accepted so far."""
        self.waypoints_world_m = route_waypoints(course.route_m, cfg.waypoint_spacing_m,
                                                 course.goal.region.center_m)[0]
        """(K, 3) the course's default waypoint list (published on ``path`` with ``publish_waypoints``)."""
        self.pub_path = (rospy.Publisher(t.resolve("path"), Path, queue_size=1, latch=True)
                         if cfg.publish_waypoints else None)
        self.publish_waypoints()

    def publish_waypoints(self) -> None:
        """Publish the course's waypoints on ``path`` (with ``publish_waypoints``; else nothing)."""
        if self.pub_path is None:
            return
        stamp, frame = rospy.Time.now(), self.cfg.world_frame
        poses = [msgs.pose_stamped(p, 0.0, stamp, frame) for p in self.waypoints_world_m]
        self.pub_path.publish(Path(header=msgs.header(stamp, frame), poses=poses))

    # ----- commands (rospy threads) -------------------------------------------------------
    def _command(self, get, msg, what: str) -> None:
        try:
            frame = msg.header.frame_id.lstrip("/")
            if frame and frame != self.cfg.world_frame:
                raise ValueError(f"frame_id {msg.header.frame_id!r} is not the world frame "
                                 f"{self.cfg.world_frame!r} (the sim does no TF lookups)")
            pos, yaw = get(msg)
            with self._lock:
                self.sim.command(pos, yaw)
                self.n_commands += 1
        except ValueError as e:
            rospy.logerr(f"{what} rejected: {e}")

    def _on_pose(self, msg: PoseStamped) -> None:
        self._command(msgs.waypoint_from_pose, msg, "command pose")

    def _on_traj(self, msg: MultiDOFJointTrajectory) -> None:
        self._command(msgs.waypoint_from_trajectory, msg, "command trajectory")

    def _on_reset(self, _msg: Empty) -> None:
        with self._lock:
            self.sim.reset()
        self.publish_waypoints()
        rospy.loginfo("sim reset to the course start")

    # ----- physics thread --------------------------------------------------------------------
    def start(self) -> "SimNode":
        """Start the real-time physics/publishing thread."""
        self._thread = threading.Thread(target=self._loop, name="scannav-sim", daemon=True)
        self._thread.start()
        return self

    def _loop(self) -> None:
        tick, cam_period = self.sim.tick_s, 1.0 / self.cfg.camera_hz
        next_t = next_cam = time.monotonic()
        while not self._stop.is_set() and not rospy.is_shutdown():
            now = time.monotonic()
            try:
                with self._lock:
                    self.sim.tick()
                    pos, rot = self.sim.world.pos_world_m, self.sim.world.rot_world_body
                    vel, crashed = self.sim.world.vel_world_mps, self.sim.crashed
                    frame = self.sim.render() if now >= next_cam else None
                self._publish_state(pos, rot, vel, crashed)
                if frame is not None:
                    self._publish_frame(frame)
                    next_cam = max(next_cam + cam_period, now)
            except Exception as e:  # never let one bad tick kill the simulator
                rospy.logerr(f"sim tick failed: {type(e).__name__}: {e}")
            next_t = max(next_t + tick, now)
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def _publish_state(self, pos, rot, vel, crashed: bool) -> None:
        stamp, c = rospy.Time.now(), self.cfg
        self.pub_odom.publish(msgs.odometry(pos, rot, vel, stamp, c.world_frame, c.body_frame))
        self.pub_tf.publish(msgs.tf_message([msgs.transform_stamped(pos, rot, stamp, c.world_frame, c.body_frame)]))
        if crashed:
            self.pub_gt.publish(Bool(True))

    def _publish_frame(self, frame) -> None:
        stamp, c = rospy.Time.now(), self.cfg
        self.pub_rgb.publish(msgs.rgb_image(frame.rgb[0], stamp, c.camera_frame))
        self.pub_depth.publish(msgs.depth_image(frame.depth_m[0], stamp, c.camera_frame, c.depth_encoding))
        self.pub_info.publish(msgs.camera_info(c.world.camera, stamp, c.camera_frame))

    def shutdown(self) -> None:
        """Stop the physics thread and unregister topics."""
        stop_and_unregister(self._stop, self._thread, self._subs,
                            (self.pub_odom, self.pub_rgb, self.pub_depth, self.pub_info, self.pub_gt, self.pub_tf,
                             self.pub_tf_static, self.pub_path))


def build_parser() -> argparse.ArgumentParser:
    """Command-line options of ``scannav ros sim``."""
    d = SimNodeConfig()
    p = argparse.ArgumentParser(prog="scannav ros sim", description="The embedded world as a RotorS-like ROS node.")
    p.add_argument("--course", default="static", help="course name (static, dynamic, unknown, tiny, corridor) or YAML")
    p.add_argument("--camera-rate", type=float, default=d.camera_hz, help=f"image rate, Hz (default {d.camera_hz})")
    p.add_argument("--depth-encoding", choices=("32FC1", "16UC1"), default=d.depth_encoding)
    p.add_argument("--world-frame", default=d.world_frame)
    p.add_argument("--body-frame", default=d.body_frame)
    p.add_argument("--camera-frame", default=d.camera_frame)
    p.add_argument("--seed", type=int, default=None, help="seed of the movers' start state (default: the course's)")
    p.add_argument("--publish-waypoints", action="store_true",
                   help="publish the course's waypoints (route every --waypoint-spacing m, then the goal) on the "
                        "path topic, latched and again after each reset, for a navigator policy node")
    p.add_argument("--waypoint-spacing", type=float, default=d.waypoint_spacing_m,
                   help=f"spacing of those waypoints along the route, m (default {d.waypoint_spacing_m:g})")
    p.add_argument("--node-name", default="scannav_sim", help="ROS node name (default: scannav_sim)")
    add_topic_args(p, ("rgb", "depth", "camera_info", "odometry", "command_pose", "command_trajectory",
                       "gt_collision", "reset", "path"))
    return p


def main(argv: list[str] | None = None) -> int:
    """``scannav ros sim``: load the course, start the node, spin until shutdown (SIGINT)."""
    from scannav.world.course_yaml import load_course

    args = build_parser().parse_args(argv)
    cfg = SimNodeConfig(topics=topics_from_args(args), camera_hz=args.camera_rate,
                        depth_encoding=args.depth_encoding, world_frame=args.world_frame,
                        body_frame=args.body_frame, camera_frame=args.camera_frame, seed=args.seed,
                        publish_waypoints=args.publish_waypoints, waypoint_spacing_m=args.waypoint_spacing)
    course = load_course(args.course)
    rospy.init_node(args.node_name, anonymous=False)
    node = SimNode(course, cfg).start()
    rospy.loginfo(f"scannav sim node up: course {course.name}, odometry on {cfg.topics.resolve('odometry')}")
    if cfg.publish_waypoints:
        rospy.loginfo(f"course waypoints ({len(node.waypoints_world_m)}) on {cfg.topics.resolve('path')}")
    rospy.spin()
    node.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
