"""Freshness watchdog and hold-position latch for the policy node (pure Python, no ROS).

A waypoint computed from an old image or an old pose can steer the drone into
something it can no longer see, so the node only flies when every input it
needs is fresh:

* an image stream (``rgb``/``depth``) is stale when its last *valid* frame was
  received more than ``max_image_age_s`` ago (100 ms by default);
* odometry is stale after ``max_odom_age_s``.

Ages use the node's receive time on a monotonic clock, not header stamps: on
a real drone the camera's and the node's clocks need not agree. A driver that
re-sends old frames is caught by also bounding the header lag on arrival
(``max_header_lag_s``, off by default).

While anything is stale the node publishes *hold position*: the odometry pose
latched when the hold began (:class:`HoldLatch`), not the latest pose, so a
drifting estimate cannot walk the hold point away.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

STREAMS = ("rgb", "depth", "odom", "camera_info")
"""Names of the inputs the watchdog tracks."""


@dataclass(frozen=True)
class SafetyConfig:
    """Freshness limits of the policy node's inputs."""

    max_image_age_s: float = 0.1
    """An image stream older than this (receive time) is stale, seconds."""
    max_odom_age_s: float = 0.2
    """Odometry older than this is stale, seconds (RotorS publishes at 100 Hz)."""
    max_header_lag_s: float = float("inf")
    """Frames whose header stamp is older than this on arrival are dropped as stale, seconds (inf: unchecked)."""

    def __post_init__(self) -> None:
        for name in ("max_image_age_s", "max_odom_age_s", "max_header_lag_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"SafetyConfig.{name} must be > 0, got {getattr(self, name)}")

    def max_age_s(self, stream: str) -> float:
        """Freshness limit of ``stream`` (camera_info never goes stale: it is a calibration)."""
        if stream in ("rgb", "depth"):
            return self.max_image_age_s
        if stream == "odom":
            return self.max_odom_age_s
        if stream == "camera_info":
            return float("inf")
        raise ValueError(f"unknown stream {stream!r}; expected one of {STREAMS}")


@dataclass(frozen=True)
class Verdict:
    """Whether the node may fly, and if not, why."""

    ok: bool
    """True when every required stream is fresh."""
    reason: str
    """Empty when ``ok``; else e.g. ``"depth stale (0.153 s > 0.100 s)"`` or ``"no odom yet"``."""


class Watchdog:
    """Thread-safe last-receive times of the node's inputs (ROS callbacks run on their own threads)."""

    def __init__(self, cfg: SafetyConfig):
        self.cfg = cfg
        self._lock = threading.Lock()
        self._last_s: dict[str, float] = {}

    def stamp(self, stream: str, now_s: float, header_age_s: float = 0.0) -> bool:
        """Record a valid frame of ``stream`` received at ``now_s`` (monotonic seconds).

        Returns False, recording nothing, when the frame was already older than
        ``max_header_lag_s`` on arrival.
        """
        self.cfg.max_age_s(stream)  # validates the name
        if header_age_s > self.cfg.max_header_lag_s:
            return False
        with self._lock:
            self._last_s[stream] = now_s
        return True

    def age_s(self, stream: str, now_s: float) -> float:
        """Seconds since the last valid ``stream`` frame (inf if none yet)."""
        with self._lock:
            t = self._last_s.get(stream)
        return float("inf") if t is None else now_s - t

    def verdict(self, now_s: float, required: tuple[str, ...]) -> Verdict:
        """Fresh-or-not over the ``required`` streams, naming the first stale one."""
        for stream in required:
            age = self.age_s(stream, now_s)
            limit = self.cfg.max_age_s(stream)
            if age == float("inf"):
                return Verdict(False, f"no {stream} yet")
            if age > limit:
                return Verdict(False, f"{stream} stale ({age:.3f} s > {limit:.3f} s)")
        return Verdict(True, "")


@dataclass(frozen=True)
class Pose:
    """A drone pose in the world (odometry) frame."""

    pos_world_m: np.ndarray
    """(3,) position, metres."""
    rot_world_body: np.ndarray
    """(3, 3) body-to-world rotation."""
    yaw_rad: float
    """Heading, radians CCW from +x."""


class HoldLatch:
    """Remembers the pose at which the current hold began; released when flying resumes."""

    def __init__(self) -> None:
        self._pose: Pose | None = None
        self.reason = ""
        """Why the current hold began (empty when not holding)."""

    @property
    def holding(self) -> bool:
        """True between :meth:`engage` and :meth:`release`."""
        return self._pose is not None

    def engage(self, pose: Pose | None, reason: str) -> Pose | None:
        """Start holding at ``pose`` (kept if already holding) and return the hold pose.

        Returns None if there is no pose to hold at (no odometry ever received),
        in which case the node publishes nothing.
        """
        if self._pose is None and pose is not None:
            self._pose = pose
            self.reason = reason
        return self._pose

    def release(self) -> None:
        """Resume normal operation."""
        self._pose = None
        self.reason = ""
