"""The policy node's decision logic, free of ROS: inputs in, a waypoint or a hold out.

:class:`PolicyCore` is what :mod:`scannav.ros.node` wraps with subscribers and
publishers; keeping it ROS-free makes the safety behaviour testable with a
fake clock and lets an online learner (paper §3, §6: the onboard collision
signal "makes our method capable of further learning after deployment") hook
into :attr:`PolicyCore.listeners` without touching ROS.

Each :meth:`PolicyCore.tick` (called at the watchdog rate, 50 Hz by default):

1. If an input the policy needs is stale or missing (:mod:`scannav.ros.safety`)
   or the camera calibration was rejected, the result is a *hold* at the pose
   latched when the hold began: at once on entering the hold, then at the
   command rate.
2. Otherwise, once per command period (``rate_hz``), it runs the onboard
   obstacle detector (paper §3) on the latest depth frame with the latest
   attitude, asks the policy for an action, and maps it to the next waypoint
   with :func:`scannav.world.flight.action_to_waypoint` (forward step along the
   new heading, yaw change, altitude change).

A *navigator* (a policy that reads ``goal``, :func:`scannav.ros.policy.policy_wants_goal`)
also needs a target (:class:`scannav.ros.goal_input.GoalInput`, fed from the
goal/path topics). Every tick with fresh inputs advances its waypoint list at
the latest pose; while it has no target (none received yet, the list cleared,
or the last waypoint reached) the node holds instead of running the policy,
with the reason ``no goal yet`` / ``goal cleared`` / ``goal reached``. Flying
resumes when a new goal or path arrives. The policy then gets the body-frame
goal vector of the current target at the pose of the decision, as in training.

Images are fitted to the policy's input size on arrival (centre crop to its
aspect, then block reduction: mean for RGB, min for depth) and the depth
camera's intrinsics are fitted the same way, then turned into the
:class:`~scannav.config.CameraConfig` the detector needs; a calibration that
does not fit that pinhole model (non-square pixels, off-centre principal point)
is rejected with a message and the node holds.

A frame-stacking policy (trained with ``EnvConfig.frame_stack`` = k > 1) gets
the last k frames it decided on, newest first, as in training, where the
frames are one action apart: the core keeps a rolling buffer of the frames of
its flown decisions (one per command period). The first decision after the
start or after any hold refills every slot with the current frame, as an
episode reset does in the env: a hold breaks the sequence of actions, so the
frames before it would show motion that never happened in one step.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from scannav.config import CameraConfig, FlightConfig
from scannav.env.frame_stack import FrameStack
from scannav.env.goal import GOAL_KEY
from scannav.env.rewards import RewardConfig, collision_reward
from scannav.perception.obstacles import Detection, DetectorConfig, ObstacleDetector
from scannav.threads import single_numba_thread
from scannav.world.flight import action_to_waypoint

from .goal_input import GoalInput, GoalStatus, goal_config_of
from .image_codec import ImageFormatError, Intrinsics, camera_config_from_intrinsics, fit_image, fit_intrinsics
from .policy import (check_action, policy_frame_stack, policy_frame_stride, policy_goal_max_distance_m,
                     policy_image_hw, policy_obs_keys)
from .safety import HoldLatch, Pose, SafetyConfig, Watchdog

FLY, HOLD = "fly", "hold"


@dataclass(frozen=True)
class CoreConfig:
    """Behaviour of the policy node besides its topics."""

    rate_hz: float = 2.0
    """Waypoint rate, Hz (default 1 / FlightConfig.action_period_s, the training action rate)."""
    watchdog_hz: float = 50.0
    """Rate at which freshness is checked (a hold starts within one period of an input going stale), Hz."""
    camera: CameraConfig = field(default_factory=CameraConfig)
    """Template: the policy's input size (unless the policy says), depth range and camera mount."""
    flight: FlightConfig = field(default_factory=FlightConfig)
    """Action-to-waypoint mapping (must match training)."""
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    """Onboard obstacle detection."""
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    """Freshness limits."""
    reward: RewardConfig = field(default_factory=RewardConfig)
    """Scale of the onboard collision reward term that is reported."""
    z_max_m: float = math.inf
    """Ceiling of the flyable space, metres; waypoints stay below ``z_max_m - drone_radius_m`` (inf: none known)."""
    detect: bool = True
    """Run the onboard obstacle detector (needs depth and camera_info even for an RGB-only policy)."""
    hold_on_collision: bool = False
    """Hold instead of flying on when the onboard detector flags a collision (training ends the episode there)."""
    seed: int = 0
    """Seed of the detector's RANSAC Generator."""
    hfov_warn_deg: float = 5.0
    """Warn when the camera's fitted field of view differs from the template's by more than this, degrees."""
    goal_reach_radius_m: float | None = None
    """Navigators: a waypoint counts as reached within this distance, metres (None: the policy's
    ``GoalConfig.reach_radius_m``, as in training)."""
    goal_max_distance_m: float | None = None
    """Navigators: clip of the goal vector's distance, metres (None: the policy's ``GoalConfig``, whose
    default is the depth range the policy was trained with)."""

    def __post_init__(self) -> None:
        for name in ("rate_hz", "watchdog_hz"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"CoreConfig.{name} must be finite and > 0, got {getattr(self, name)}")
        if self.watchdog_hz < self.rate_hz:
            raise ValueError(f"CoreConfig.watchdog_hz ({self.watchdog_hz}) must be >= rate_hz ({self.rate_hz})")
        for name in ("goal_reach_radius_m", "goal_max_distance_m"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"CoreConfig.{name} must be finite and > 0 (or None), got {v}")


@dataclass(frozen=True)
class Command:
    """What the node publishes after a tick."""

    mode: str
    """``"fly"`` (a new waypoint) or ``"hold"`` (stay at the latched pose)."""
    pos_world_m: np.ndarray
    """(3,) waypoint, metres, world (odometry) frame."""
    yaw_rad: float
    """Waypoint heading, radians CCW from +x."""
    reason: str = ""
    """Why holding (empty when flying)."""
    action: np.ndarray | None = None
    """(3,) action the waypoint came from (None when holding)."""
    detection: Detection | None = None
    """Onboard detection on the frame used (None when holding or detection is off)."""
    reward_terms: dict[str, float] = field(default_factory=dict)
    """Reward terms computable on board (``collision``)."""
    latency_s: float = 0.0
    """Detection + policy + waypoint time, seconds."""
    goal: GoalStatus | None = None
    """Navigators: the target's status at this tick (None for a policy without a goal input)."""


@dataclass(frozen=True)
class StepRecord:
    """One flown step, handed to :attr:`PolicyCore.listeners` (e.g. an online learner's buffer)."""

    time_s: float
    obs: dict[str, np.ndarray]
    pose: Pose
    command: Command


class PolicyCore:
    """Freshness-guarded policy -> waypoint loop (see module doc). Thread-safe setters; tick from one thread."""

    def __init__(self, policy, cfg: CoreConfig = CoreConfig(), log: Callable[[str, str], None] | None = None):
        self.policy, self.cfg = policy, cfg
        self.obs_keys = policy_obs_keys(policy)
        self.image_hw = policy_image_hw(policy, (cfg.camera.height_px, cfg.camera.width_px))
        self.needs_depth = "depth" in self.obs_keys or cfg.detect
        self.required = tuple(k for k in ("rgb", "depth") if k in self.obs_keys or (k == "depth" and self.needs_depth))
        self.required += ("odom",) + (("camera_info",) if self.needs_depth else ())
        self.goal: GoalInput | None = None
        """Navigators: the waypoint list and current target (None for a policy without a goal input)."""
        if GOAL_KEY in self.obs_keys:
            gcfg = goal_config_of(policy)
            trained_range = getattr(policy, "max_range_m", None) or cfg.camera.max_range_m
            self.goal = GoalInput(cfg.goal_reach_radius_m or gcfg.reach_radius_m,
                                  cfg.goal_max_distance_m or policy_goal_max_distance_m(policy)
                                  or gcfg.distance_limit_m(trained_range))
        self.watchdog = Watchdog(cfg.safety)
        self.latch = HoldLatch()
        self.listeners: list[Callable[[StepRecord], None]] = []
        """Called with a :class:`StepRecord` after every flown step, on the tick thread."""
        self._log = log or (lambda level, msg: None)
        self._lock = threading.Lock()
        self._rgb: np.ndarray | None = None
        self._depth: np.ndarray | None = None
        self._pose: Pose | None = None
        self._raw_intr: Intrinsics | None = None
        self._cam_cfg: CameraConfig | None = None
        self._cam_error = ""
        self._detector: ObstacleDetector | None = None
        self._period_s = 1.0 / cfg.rate_hz
        self._next_cmd_s = -math.inf
        self.frame_stack = policy_frame_stack(policy)
        """Frames per image key the policy reads (1: the paper's single frame)."""
        self.frame_stride = policy_frame_stride(policy)
        """Decisions between the stacked frames (1: consecutive; ``EnvConfig.frame_stride``)."""
        self._history = (FrameStack(1, self.frame_stack, *self.image_hw, stride=self.frame_stride)
                         if self.frame_stack > 1 else None)
        # The history is touched on the tick thread only (tick and _hold), so it needs no lock.
        if cfg.detect:  # compile / load the detector's numba kernel now, not on the first flown tick
            h, w = self.image_hw
            warm = replace(cfg.camera, width_px=w, height_px=h)
            ObstacleDetector(warm, cfg.detector, cfg.seed).detect(np.full((h, w), warm.max_range_m, np.float32),
                                                                  np.eye(3))

    # ----- inputs (any thread) -------------------------------------------------------------
    def set_camera_info(self, intr: Intrinsics, now_s: float) -> None:
        """New depth-camera intrinsics; rebuilds the detector when they change. Rejection is logged, not raised."""
        with self._lock:
            same = intr == self._raw_intr
            self._raw_intr = intr
        if not same:
            try:
                cam = camera_config_from_intrinsics(fit_intrinsics(intr, self.image_hw), self.cfg.camera)
            except (ValueError, ImageFormatError) as e:
                with self._lock:
                    self._cam_cfg, self._detector, self._cam_error = None, None, str(e)
                self._log("error", f"camera_info rejected: {e}")
                return
            if abs(cam.hfov_deg - self.cfg.camera.hfov_deg) > self.cfg.hfov_warn_deg:
                self._log("warn", f"camera hfov {cam.hfov_deg:.1f} deg differs from the policy's "
                                  f"{self.cfg.camera.hfov_deg:.1f} deg; the policy sees a different view than in training")
            det = ObstacleDetector(cam, self.cfg.detector, self.cfg.seed) if self.cfg.detect else None
            with self._lock:
                self._cam_cfg, self._detector, self._cam_error = cam, det, ""
        if not self._cam_error:
            self.watchdog.stamp("camera_info", now_s)

    def set_rgb(self, rgb: np.ndarray, now_s: float) -> None:
        """A decoded (H, W, 3) uint8 frame; raises ImageFormatError if it cannot be fitted to the policy size."""
        fitted = fit_image(rgb, self.image_hw, "mean")
        with self._lock:
            self._rgb = fitted
        self.watchdog.stamp("rgb", now_s)

    def set_depth(self, depth_m: np.ndarray, now_s: float) -> bool:
        """A decoded (H, W) depth frame in metres; raises ImageFormatError if it does not match camera_info.

        Returns False (frame dropped, not an error) while no camera_info has
        arrived: streams start in any order; the hold reason says what is missing.
        """
        with self._lock:
            intr = self._raw_intr
        if intr is None:
            return False
        if depth_m.shape != (intr.height_px, intr.width_px):
            raise ImageFormatError(f"depth image is {depth_m.shape[1]}x{depth_m.shape[0]} but camera_info says "
                                   f"{intr.width_px}x{intr.height_px}")
        fitted = np.clip(fit_image(depth_m, self.image_hw, "min"), 0.0, self.cfg.camera.max_range_m)
        with self._lock:
            self._depth = fitted.astype(np.float32)
        self.watchdog.stamp("depth", now_s)
        return True

    def set_odometry(self, pose: Pose, now_s: float) -> None:
        """Latest body pose in the world frame."""
        with self._lock:
            self._pose = pose
        self.watchdog.stamp("odom", now_s)

    @property
    def pose(self) -> Pose | None:
        """Latest odometry pose (None before the first)."""
        with self._lock:
            return self._pose

    # ----- decision (tick thread) ------------------------------------------------------------
    def tick(self, now_s: float) -> Command | None:
        """Decide what to publish now (None: nothing this tick)."""
        verdict = self.watchdog.verdict(now_s, self.required)
        with self._lock:
            cam_error, pose = self._cam_error, self._pose
            rgb, depth, detector = self._rgb, self._depth, self._detector
        reason = f"camera_info rejected: {cam_error}" if cam_error else verdict.reason
        if reason:
            return self._hold(now_s, pose, reason, self.goal.status() if self.goal is not None else None)
        goal = None
        if self.goal is not None:
            goal = self.goal.update(pose.pos_world_m)  # every tick, so a waypoint passed between commands counts
            if not goal.has_target:
                if goal.reached and not (self.latch.holding and self.latch.reason == goal.hold_reason):
                    self._log("info", f"goal reached: waypoint {goal.index + 1} of {goal.count} at "
                                      f"{goal.distance_m:.2f} m")
                return self._hold(now_s, pose, goal.hold_reason, goal)
        if now_s < self._next_cmd_s:
            return None
        t0 = time.perf_counter()
        obs = self._image_obs(rgb, depth)
        if goal is not None:
            obs[GOAL_KEY] = self.goal.observation(pose.pos_world_m, pose.rot_world_body, goal.target_world_m)
        det = None
        if detector is not None:
            # One frame per tick: a numba pool only adds latency (scannav.threads). The setting is per
            # thread, so it is made here, on whichever thread ticks.
            single_numba_thread()
            det = detector.detect(depth, pose.rot_world_body)
        if det is not None and det.collision and self.cfg.hold_on_collision:
            return self._hold(now_s, pose, f"onboard collision (obstacle at {det.min_distance_m:.2f} m)", goal)
        try:
            action = check_action(self.policy.act(obs))
        except Exception as e:  # a policy bug must not take the node down: hold and report
            self._log("error", f"policy failed: {type(e).__name__}: {e}")
            return self._hold(now_s, pose, f"policy error: {type(e).__name__}", goal)
        wp, wyaw = action_to_waypoint(action[None], pose.pos_world_m[None], np.array([pose.yaw_rad]),
                                      self.cfg.flight, self.cfg.z_max_m)
        terms = {"collision": collision_reward(det.collision, self.cfg.reward)} if det is not None else {}
        if self.latch.holding:
            self._log("info", f"resuming flight (held because: {self.latch.reason})")
        self.latch.release()
        self._schedule(now_s)
        cmd = Command(FLY, wp[0], float(wyaw[0]), "", action, det, terms, time.perf_counter() - t0, goal)
        record = StepRecord(now_s, obs, pose, cmd)
        for fn in self.listeners:
            try:
                fn(record)
            except Exception as e:  # a learner's bug must not stop the waypoints
                self._log("error", f"listener {getattr(fn, '__name__', fn)!r} failed: {type(e).__name__}: {e}")
        return cmd

    def _image_obs(self, rgb: np.ndarray | None, depth: np.ndarray | None) -> dict[str, np.ndarray]:
        """The policy's image keys from the latest frames: as they are for one frame; for a stack, the frames
        pushed into the rolling buffer (one push per decision; refilled after the start or a hold)."""
        if self._history is None:
            obs = {}
            if "rgb" in self.obs_keys:
                obs["rgb"] = rgb
            if "depth" in self.obs_keys:
                obs["depth"] = depth[:, :, None]
            return obs
        h, w = self.image_hw
        # A key the policy does not read may have no stream: a blank frame keeps the buffer's layout.
        rgb_f = rgb if rgb is not None and "rgb" in self.obs_keys else np.zeros((h, w, 3), np.uint8)
        depth_f = depth if depth is not None and "depth" in self.obs_keys else np.zeros((h, w), np.float32)
        self._history.shift()
        self._history.record(slice(None), depth_f[None], rgb_f[None])
        stack_rgb, stack_depth = self._history.observation(0)
        return {k: v for k, v in (("rgb", stack_rgb), ("depth", stack_depth)) if k in self.obs_keys}

    def _schedule(self, now_s: float) -> None:
        # Keep a steady rate; after a stall (or at the start) restart the schedule instead of bursting.
        if not math.isfinite(self._next_cmd_s) or self._next_cmd_s + self._period_s < now_s:
            self._next_cmd_s = now_s + self._period_s
        else:
            self._next_cmd_s += self._period_s

    def _hold(self, now_s: float, pose: Pose | None, reason: str, goal: GoalStatus | None = None) -> Command | None:
        entering = not self.latch.holding
        if self._history is not None:  # flying resumes with a fresh history (see the module doc)
            self._history.restart(0)
        hold = self.latch.engage(pose, reason)
        if hold is None:
            return None  # no odometry ever: nothing safe to command
        if not entering and now_s < self._next_cmd_s:
            return None
        if entering:
            self._log("warn", f"holding position: {reason}")
        self._next_cmd_s = now_s + self._period_s
        return Command(HOLD, hold.pos_world_m.copy(), hold.yaw_rad, reason, goal=goal)
