"""ROS 1 policy node: RGB-D + odometry in, RotorS waypoints out (paper §4: SCAN talks to RotorS over ROS).

Run it with ``scannav ros node --policy POLICY.onnx`` (or a ``.pt`` checkpoint, or a run folder).

Subscribes (names in :class:`scannav.ros.topics.Topics`, all configurable):
``rgb``/``depth`` (``sensor_msgs/Image``: rgb8/bgr8/rgba8/bgra8; 32FC1 metres
or 16UC1 millimetres), ``camera_info`` (``sensor_msgs/CameraInfo`` of the
depth camera) and ``odometry`` (``nav_msgs/Odometry``).

Publishes: ``command_pose`` (``geometry_msgs/PoseStamped``) and, unless
disabled, ``command_trajectory`` (``trajectory_msgs/MultiDOFJointTrajectory``,
one point); ``obstacle_distance`` (``std_msgs/Float32``, m), ``collision``
(``std_msgs/Bool``) and ``diagnostics`` (``diagnostic_msgs/DiagnosticArray``:
mode, hold reason, action, reward terms, latency).

A navigator policy (one that reads ``goal``) also subscribes to ``goal``
(``geometry_msgs/PoseStamped``, one target) and ``path`` (``nav_msgs/Path``,
waypoints in order), both in the world frame; the newest message of either
replaces the current list (:mod:`scannav.ros.goal_input`). It holds while it
has no target and reports ``goal/*`` (state, waypoint index, distance, "goal
reached") in its diagnostics. Other policies get neither subscription.

The decisions (freshness watchdog, hold-position, detection, policy,
waypoint) are in :class:`scannav.ros.core.PolicyCore`; this module only moves
messages. Malformed messages are logged (throttled) and dropped; the node
keeps running. On shutdown (SIGINT, SIGTERM, ``rosnode kill``) it stops
ticking and publishes one last hold (:meth:`PolicyNode.final_hold`) before
rospy closes the topics.
"""

from __future__ import annotations

import argparse
import math
import threading
import time
from dataclasses import dataclass, field, replace
from typing import Callable

import rospy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry, Path
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Bool, Float32
from trajectory_msgs.msg import MultiDOFJointTrajectory

from scannav.config import CameraConfig

from . import msgs
from .core import HOLD, Command, CoreConfig, PolicyCore
from .goal_input import HOLD_REASONS, waypoints_from_goal, waypoints_from_path
from .image_codec import decode_depth_m, decode_rgb
from .online.config import add_learn_args, learn_requested, learner_config_from_args
from .safety import SafetyConfig
from .topics import Topics, add_topic_args, stop_and_unregister, topics_from_args

IMAGE_BUFF_BYTES = 2 ** 24
"""Subscriber socket buffer: large enough for several full-size frames, so queue_size=1 really keeps the newest."""


@dataclass(frozen=True)
class PolicyNodeConfig:
    """Everything the ROS wrapper needs besides the policy."""

    core: CoreConfig = field(default_factory=CoreConfig)
    """Rates, safety limits, camera template, flight mapping, detector."""
    topics: Topics = field(default_factory=Topics)
    """Topic names."""
    world_frame: str = "world"
    """``frame_id`` of the published waypoints (the odometry's frame)."""
    publish_trajectory: bool = True
    """Also publish each waypoint as a one-point MultiDOFJointTrajectory."""
    trajectory_joint: str = "base_link"
    """``joint_names[0]`` of the trajectory message."""


class _Throttle:
    """At most one log per key per ``period_s``, so a flood of bad frames cannot flood the log."""

    def __init__(self, period_s: float = 2.0):
        self.period_s, self._last = period_s, {}

    def __call__(self, key: str) -> bool:
        now = time.monotonic()
        if now - self._last.get(key, -math.inf) >= self.period_s:
            self._last[key] = now
            return True
        return False


class PolicyNode:
    """Wires a :class:`PolicyCore` to ROS topics. ``rospy.init_node`` must have been called.

    :meth:`start` launches the tick thread; :meth:`shutdown` stops it and
    unregisters everything (several nodes with different topics may share one
    ROS process, as the tests do).
    """

    def __init__(self, policy, cfg: PolicyNodeConfig = PolicyNodeConfig()):
        self.cfg = cfg
        self.core = PolicyCore(policy, cfg.core, log=self._log)
        self._throttle = _Throttle()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._final_lock = threading.Lock()
        self._final_done = False
        self.n_rejected = {"rgb": 0, "depth": 0, "camera_info": 0, "odom": 0}
        """Messages dropped as malformed, per stream (diagnostic counters)."""
        self.command_listeners: list[Callable[[float, Command], None]] = []
        """Called with (monotonic time, command) after every published command, holds included
        (``--learn``: the online learner must see holds, which PolicyCore.listeners do not get)."""
        t = cfg.topics
        self.pub_pose = rospy.Publisher(t.resolve("command_pose"), PoseStamped, queue_size=10)
        self.pub_traj = (rospy.Publisher(t.resolve("command_trajectory"), MultiDOFJointTrajectory, queue_size=10)
                         if cfg.publish_trajectory else None)
        self.pub_dist = rospy.Publisher(t.resolve("obstacle_distance"), Float32, queue_size=10)
        self.pub_coll = rospy.Publisher(t.resolve("collision"), Bool, queue_size=10)
        self.pub_diag = rospy.Publisher(t.resolve("diagnostics"), DiagnosticArray, queue_size=10)
        self._subs = [rospy.Subscriber(t.resolve("odometry"), Odometry, self._on_odom, queue_size=1)]
        self._subs.append(rospy.Subscriber(t.resolve("camera_info"), CameraInfo, self._on_info, queue_size=1))
        if "rgb" in self.core.required:
            self._subs.append(rospy.Subscriber(t.resolve("rgb"), Image, self._on_rgb, queue_size=1,
                                               buff_size=IMAGE_BUFF_BYTES))
        if "depth" in self.core.required:
            self._subs.append(rospy.Subscriber(t.resolve("depth"), Image, self._on_depth, queue_size=1,
                                               buff_size=IMAGE_BUFF_BYTES))
        if self.core.goal is not None:  # a navigator: its target comes from the goal and path topics
            self.n_rejected.update(goal=0, path=0)
            self._subs.append(rospy.Subscriber(t.resolve("goal"), PoseStamped, self._on_goal, queue_size=10))
            self._subs.append(rospy.Subscriber(t.resolve("path"), Path, self._on_path, queue_size=10))

    # ----- logging -------------------------------------------------------------------------------
    def _log(self, level: str, msg: str) -> None:
        {"error": rospy.logerr, "warn": rospy.logwarn}.get(level, rospy.loginfo)(msg)

    def _reject(self, stream: str, err: Exception) -> None:
        self.n_rejected[stream] += 1
        if self._throttle(stream):
            rospy.logerr(f"{stream}: message rejected ({self.n_rejected[stream]} so far): {err}")

    # ----- callbacks (rospy threads) ----------------------------------------------------------
    def _on_rgb(self, msg: Image) -> None:
        try:
            self.core.set_rgb(decode_rgb(msg), time.monotonic())
        except ValueError as e:
            self._reject("rgb", e)

    def _on_depth(self, msg: Image) -> None:
        try:
            self.core.set_depth(decode_depth_m(msg, self.cfg.core.camera.max_range_m), time.monotonic())
        except ValueError as e:
            self._reject("depth", e)

    def _on_info(self, msg: CameraInfo) -> None:
        try:
            intr = msgs.intrinsics(msg)
        except ValueError as e:
            self._reject("camera_info", e)
            return
        if msgs.has_distortion(msg) and self._throttle("distortion"):
            rospy.logwarn("camera_info lists distortion; the detector assumes a rectified image")
        self.core.set_camera_info(intr, time.monotonic())

    def _on_odom(self, msg: Odometry) -> None:
        try:
            self.core.set_odometry(msgs.pose_from_odometry(msg), time.monotonic())
        except ValueError as e:
            self._reject("odom", e)

    def _on_goal(self, msg: PoseStamped) -> None:
        self._set_goal(waypoints_from_goal, msg, "goal")

    def _on_path(self, msg: Path) -> None:
        self._set_goal(waypoints_from_path, msg, "path")

    def _set_goal(self, convert, msg, stream: str) -> None:
        try:
            waypoints = convert(msg, self.cfg.world_frame)
        except ValueError as e:  # the current list stays: a bad message must not redirect the drone
            self.n_rejected[stream] += 1
            rospy.logerr(f"{stream} rejected ({self.n_rejected[stream]} so far; the current target stays): {e}")
            return
        st = self.core.goal.set_waypoints(waypoints, stream)
        if st.count:
            rospy.loginfo(f"new {stream}: {st.count} waypoint(s) in {self.cfg.world_frame!r}, first "
                          f"{waypoints[0].round(3).tolist()}, last {waypoints[-1].round(3).tolist()}")
        else:
            rospy.loginfo(f"empty {stream}: target cleared, holding")

    # ----- tick thread -----------------------------------------------------------------------
    def start(self) -> "PolicyNode":
        """Start ticking at ``core.watchdog_hz`` on a daemon thread."""
        self._thread = threading.Thread(target=self._loop, name="scannav-policy-tick", daemon=True)
        self._thread.start()
        return self

    def _loop(self) -> None:
        period = 1.0 / self.cfg.core.watchdog_hz
        next_t = time.monotonic()
        while not self._stop.is_set() and not rospy.is_shutdown():
            now = time.monotonic()
            try:
                cmd = self.core.tick(now)
                if cmd is not None:
                    self.publish(cmd)
                    for fn in self.command_listeners:
                        fn(now, cmd)
            except Exception as e:  # keep flying-or-holding whatever one tick did
                rospy.logerr(f"tick failed: {type(e).__name__}: {e}")
            next_t = max(next_t + period, now)
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def publish(self, cmd: Command) -> None:
        """Publish a command and its diagnostics."""
        stamp = rospy.Time.now()
        frame = self.cfg.world_frame
        self.pub_pose.publish(msgs.pose_stamped(cmd.pos_world_m, cmd.yaw_rad, stamp, frame))
        if self.pub_traj is not None:
            self.pub_traj.publish(msgs.trajectory(cmd.pos_world_m, cmd.yaw_rad, stamp, frame,
                                                  self.cfg.core.flight.action_period_s, self.cfg.trajectory_joint))
        det = cmd.detection
        if det is not None:
            self.pub_dist.publish(Float32(float(det.min_distance_m)))
            self.pub_coll.publish(Bool(bool(det.collision)))
        self.pub_diag.publish(self._diagnostics(cmd, stamp))

    def _diagnostics(self, cmd: Command, stamp) -> DiagnosticArray:
        kv = [KeyValue("mode", cmd.mode), KeyValue("reason", cmd.reason),
              KeyValue("waypoint_world_m", " ".join(f"{x:.3f}" for x in cmd.pos_world_m)),
              KeyValue("waypoint_yaw_rad", f"{cmd.yaw_rad:.4f}"),
              KeyValue("latency_ms", f"{1000 * cmd.latency_s:.2f}")]
        if cmd.action is not None:
            kv += [KeyValue(f"action/{n}", f"{a:.4f}") for n, a in zip(("gas", "rotation", "elevation"), cmd.action)]
        if cmd.detection is not None:
            d = cmd.detection
            kv += [KeyValue("obstacle_distance_m", f"{d.min_distance_m:.3f}"),
                   KeyValue("collision", str(bool(d.collision))), KeyValue("floor_found", str(bool(d.floor_found)))]
        kv += [KeyValue(f"reward/{k}", f"{v:.4f}") for k, v in cmd.reward_terms.items()]
        kv += [KeyValue(f"rejected/{k}", str(v)) for k, v in self.n_rejected.items()]
        if cmd.goal is not None:
            kv += [KeyValue(k, v) for k, v in cmd.goal.key_values()]
        # Holding for want of a target (none yet, cleared, goal reached) is the navigator working as meant: OK.
        idle = cmd.goal is not None and cmd.reason in HOLD_REASONS.values()
        level = DiagnosticStatus.WARN if cmd.mode == HOLD and not idle else DiagnosticStatus.OK
        status = DiagnosticStatus(level=level, name="scannav/policy", message=cmd.reason or cmd.mode,
                                  hardware_id=self.cfg.topics.mav, values=kv)
        return DiagnosticArray(header=msgs.header(stamp, ""), status=[status])

    def final_hold(self, reason: str = "shutdown", drain_s: float = 1.0) -> Command | None:
        """Stop ticking, publish one last hold, and wait until it has left this process (used on shutdown).

        The tick thread is stopped first, so no waypoint computed meanwhile can
        follow the hold. The hold point is the latched one when the node is
        already holding (a drifting estimate must not move it), else the latest
        odometry pose. rospy hands messages to a per-connection writer thread;
        this waits (at most ``drain_s`` seconds) until those queues are empty,
        because rospy closes the sockets right after its shutdown hooks and a
        message still queued then is lost. Only the first call publishes;
        returns the hold, or None without odometry (nothing safe to command).
        """
        with self._final_lock:
            if self._final_done:
                return None
            self._final_done = True
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        hold = self.core.latch.engage(self.core.pose, reason)  # the tick thread is stopped: the latch is ours
        if hold is None:
            return None
        cmd = Command(HOLD, hold.pos_world_m.copy(), hold.yaw_rad, reason,
                      goal=self.core.goal.status() if self.core.goal is not None else None)
        try:
            self.publish(cmd)
        except rospy.ROSException as e:  # topics already closed: say so once instead of a traceback
            rospy.logerr(f"final hold not sent: {e}")
            return None
        for fn in self.command_listeners:
            try:
                fn(time.monotonic(), cmd)
            except Exception as e:  # a listener's bug must not keep the process from exiting
                rospy.logerr(f"command listener failed on the final hold: {type(e).__name__}: {e}")
        self._drain(drain_s)
        return cmd

    def _drain(self, timeout_s: float) -> None:
        # rospy has no flush(): look at the queue of each QueuedConnection (publishers with a queue_size).
        deadline = time.monotonic() + timeout_s
        pubs = [p for p in (self.pub_pose, self.pub_traj, self.pub_dist, self.pub_coll, self.pub_diag) if p]
        while time.monotonic() < deadline:
            conns = [c for p in pubs for c in getattr(p.impl, "connections", ())]
            if not any(getattr(c, "_queue", None) for c in conns):
                break
            time.sleep(0.002)
        time.sleep(0.02)  # the writer thread took the last batch off the queue; let it finish writing

    def shutdown(self) -> None:
        """Stop ticking and unregister subscribers and publishers."""
        stop_and_unregister(self._stop, self._thread, self._subs,
                            (self.pub_pose, self.pub_traj, self.pub_dist, self.pub_coll, self.pub_diag))


def build_parser() -> argparse.ArgumentParser:
    """Command-line options of ``scannav ros node``."""
    d, c, s = PolicyNodeConfig(), CoreConfig(), SafetyConfig()
    p = argparse.ArgumentParser(prog="scannav ros node", description="Serve a SCAN policy on RotorS-style ROS topics.")
    p.add_argument("--policy", required=True, help="policy: .onnx export, .pt scannav checkpoint or run folder")
    p.add_argument("--rate", type=float, default=c.rate_hz, help=f"waypoint rate, Hz (default {c.rate_hz})")
    p.add_argument("--watchdog-rate", type=float, default=c.watchdog_hz, help=f"freshness check rate, Hz (default {c.watchdog_hz})")
    p.add_argument("--max-image-age", type=float, default=s.max_image_age_s, help="stale image limit, s (default 0.1)")
    p.add_argument("--max-odom-age", type=float, default=s.max_odom_age_s, help="stale odometry limit, s (default 0.2)")
    p.add_argument("--world-frame", default=d.world_frame, help="frame_id of the waypoints (default: world)")
    p.add_argument("--no-trajectory", action="store_true", help="publish PoseStamped only, no MultiDOFJointTrajectory")
    p.add_argument("--width", type=int, default=c.camera.width_px, help="policy input width, px (default 64)")
    p.add_argument("--height", type=int, default=c.camera.height_px, help="policy input height, px (default 64)")
    p.add_argument("--hfov", type=float, default=c.camera.hfov_deg, help="field of view the policy was trained with, deg")
    p.add_argument("--max-range", type=float, default=c.camera.max_range_m, help="depth range the policy was trained with, m")
    p.add_argument("--z-max", type=float, default=None, help="ceiling of the flyable space, m (default: --course's, else none)")
    p.add_argument("--course", default=None,
                   help="take the ceiling from this course (name or YAML); with --learn also the route/area/goal rewards")
    p.add_argument("--no-detect", action="store_true", help="do not run the onboard obstacle detector")
    p.add_argument("--hold-on-collision", action="store_true", help="hold when the onboard detector flags a collision")
    p.add_argument("--goal-reach-radius", type=float, default=None,
                   help="navigators: a waypoint is reached within this distance, m (default: the policy's, as trained)")
    p.add_argument("--goal-max-distance", type=float, default=None,
                   help="navigators: clip of the goal distance fed to the policy, m (default: the policy's)")
    p.add_argument("--node-name", default="scannav_policy", help="ROS node name (default: scannav_policy)")
    add_topic_args(p, ("rgb", "depth", "camera_info", "odometry", "command_pose", "command_trajectory",
                       "obstacle_distance", "collision", "diagnostics", "goal", "path"))
    add_learn_args(p)  # --learn and its options (scannav.ros.online.config)
    return p


def config_from_args(args: argparse.Namespace) -> PolicyNodeConfig:
    """The :class:`PolicyNodeConfig` given by the command line (ValueError on bad values)."""
    z_max = args.z_max
    if z_max is None and args.course:
        from scannav.world.course_yaml import load_course

        z_max = float(load_course(args.course).bounds.hi_m[2])
    camera = replace(CameraConfig(), width_px=args.width, height_px=args.height, hfov_deg=args.hfov,
                     max_range_m=args.max_range)
    core = CoreConfig(rate_hz=args.rate, watchdog_hz=args.watchdog_rate, camera=camera,
                      safety=SafetyConfig(max_image_age_s=args.max_image_age, max_odom_age_s=args.max_odom_age),
                      z_max_m=math.inf if z_max is None else z_max, detect=not args.no_detect,
                      hold_on_collision=args.hold_on_collision, goal_reach_radius_m=args.goal_reach_radius,
                      goal_max_distance_m=args.goal_max_distance)
    return PolicyNodeConfig(core=core, topics=topics_from_args(args), world_frame=args.world_frame,
                            publish_trajectory=not args.no_trajectory)


def main(argv: list[str] | None = None) -> int:
    """``scannav ros node``: load the policy, start the node, spin until shutdown (SIGINT)."""
    from .policy import load_policy

    args = build_parser().parse_args(argv)
    cfg = config_from_args(args)
    hw = (cfg.core.camera.height_px, cfg.core.camera.width_px)
    # --- --learn (scannav.ros.online.learner, needs torch): serve a sampling wrapper, train it in a background thread
    learn_cfg = learner = None
    if learn_requested(args):
        learn_cfg = learner_config_from_args(args)
    if learn_cfg is not None:
        from .online.learner import learner_from_path

        learner = learner_from_path(args.policy, args.learn_run_dir, learn_cfg, course=args.course, image_hw=hw,
                                    log=lambda level, msg: {"error": rospy.logerr, "warn": rospy.logwarn}.get(
                                        level, rospy.loginfo)(msg))
        policy = learner.policy
    else:
        policy = load_policy(args.policy, hw)
    # --- end --learn
    rospy.init_node(args.node_name, anonymous=False)
    node = PolicyNode(policy, cfg)
    if learner is not None:
        learner.attach(node.core)
        node.command_listeners.append(learner.on_command)
        learner.start()
        rospy.loginfo(f"scannav online learning: {learn_cfg.horizon_steps} steps per update -> {learner.run_dir}")
    node.start()
    # The last hold must go out while the topics are still open. rospy.on_shutdown hooks run first in
    # rospy.signal_shutdown (SIGINT, SIGTERM, rosnode kill, exit), before any of rospy's own teardown. A
    # preshutdown hook is too late: rospy's registration manager adds one in init_node that unregisters and
    # closes every topic, and preshutdown hooks run in order, so a publish from ours raises "closed topic".
    rospy.on_shutdown(lambda: node.final_hold("shutdown"))
    rospy.loginfo(f"scannav policy node up: {args.policy} -> {cfg.topics.resolve('command_pose')} "
                  f"at {cfg.core.rate_hz} Hz")
    if node.core.goal is not None:
        g = node.core.goal
        rospy.loginfo(f"navigator: goals on {cfg.topics.resolve('goal')} (PoseStamped) and {cfg.topics.resolve('path')} "
                      f"(Path), frame {cfg.world_frame!r}; reach radius {g.reach_radius_m:g} m; holding until one arrives")
    rospy.spin()
    node.shutdown()
    if learner is not None:
        saved = learner.close()
        rospy.loginfo(f"scannav online learning stopped after {len(learner.updates)} updates"
                      + (f"; checkpoint {saved}" if saved else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
