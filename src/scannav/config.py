"""Typed, frozen configuration dataclasses, one docstring per field.

Units are in the field names or docstrings. Frames: world is x along the
course, y left, z up (metres); the body frame is FLU (x forward, y left, z up,
REP-103); the camera optical frame is x right, y down, z forward.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True)
class CameraConfig:
    """Pinhole RGB-D camera rigidly mounted on the drone (paper §3: 64x64 images)."""

    width_px: int = 64
    """Image width in pixels."""
    height_px: int = 64
    """Image height in pixels."""
    hfov_deg: float = 90.0
    """Horizontal field of view in degrees; the vertical FOV follows from the aspect ratio with square pixels."""
    max_range_m: float = 10.0
    """Depth sensor range in metres. Pixels whose ray hits nothing within range read exactly this value."""
    mount_pos_body_m: tuple[float, float, float] = (0.1, 0.0, 0.0)
    """Optical centre in the body frame (FLU), metres. Kept inside the drone's collision sphere."""
    mount_pitch_down_deg: float = 0.0
    """Downward tilt of the optical axis from the body x axis, degrees (positive looks down)."""

    def __post_init__(self) -> None:
        if self.width_px < 1 or self.height_px < 1:
            raise ValueError(f"CameraConfig: resolution must be positive, got {self.width_px}x{self.height_px}")
        if not 1.0 <= self.hfov_deg <= 170.0:
            raise ValueError(f"CameraConfig.hfov_deg must be in [1, 170], got {self.hfov_deg}")
        if not self.max_range_m > 0:
            raise ValueError(f"CameraConfig.max_range_m must be > 0, got {self.max_range_m}")

    @property
    def fx_px(self) -> float:
        """Focal length in pixels (fx = fy, square pixels)."""
        return 0.5 * self.width_px / math.tan(math.radians(self.hfov_deg) / 2)

    @property
    def fy_px(self) -> float:
        """Focal length in pixels along v; equal to :attr:`fx_px`."""
        return self.fx_px

    @property
    def cx_px(self) -> float:
        """Principal point u coordinate; pixel (u, v) has its centre at (u + 0.5, v + 0.5)."""
        return 0.5 * self.width_px

    @property
    def cy_px(self) -> float:
        """Principal point v coordinate."""
        return 0.5 * self.height_px


@dataclass(frozen=True)
class FlightConfig:
    """High-level action → waypoint mapping and the low-level tracker's limits (paper §3, §6)."""

    max_forward_step_m: float = 0.6
    """Forward waypoint step along the heading at gas = +1, metres."""
    min_forward_step_m: float = 0.0
    """Forward step at gas = -1, metres (0: gas cannot fly backwards, the camera only looks forward)."""
    max_yaw_step_rad: float = 0.5
    """Heading change at rotation = ±1, radians (positive = turn left, counter-clockwise)."""
    max_climb_step_m: float = 0.3
    """Altitude change at elevation = ±1, metres (positive = up)."""
    action_period_s: float = 0.5
    """Time the low-level controller is given to fly to each waypoint, seconds."""
    physics_hz: float = 50.0
    """Fixed rate of the low-level tracking controller and collision sweep, Hz."""
    max_speed_mps: float = 2.0
    """Maximum translational speed, m/s."""
    max_accel_mps2: float = 4.0
    """Maximum translational acceleration, m/s^2."""
    max_yaw_rate_radps: float = 2.0
    """Maximum yaw rate, rad/s."""
    drone_radius_m: float = 0.33
    """Radius of the drone's collision sphere, metres (an AscTec Pelican is about 0.65 m across)."""
    min_altitude_m: float = 0.45
    """Waypoint z is clamped to at least this world height, metres (the top is clamped to the course bounds minus the drone radius)."""

    def __post_init__(self) -> None:
        for name in ("max_forward_step_m", "max_climb_step_m", "action_period_s", "physics_hz",
                     "max_speed_mps", "max_accel_mps2", "max_yaw_rate_radps", "drone_radius_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"FlightConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.min_forward_step_m > self.max_forward_step_m:
            raise ValueError("FlightConfig.min_forward_step_m must be <= max_forward_step_m")

    @property
    def substeps(self) -> int:
        """Physics steps per action."""
        return max(1, round(self.action_period_s * self.physics_hz))


@dataclass(frozen=True)
class WorldConfig:
    """Everything the embedded world needs besides the course."""

    camera: CameraConfig = field(default_factory=CameraConfig)
    """The onboard RGB-D camera."""
    flight: FlightConfig = field(default_factory=FlightConfig)
    """Waypoint mapping and tracking limits."""
    mover_every_n_actions: int = 1
    """Dynamic obstacles advance one ``step_m`` every this many UAV actions.

    The paper says both "for every three moves of the UAV, dynamic obstacles move one step" and that
    they move "at a constant speed", "slightly slower than the moving speed of the UAV" (§4.1, §6).
    Stepping every third action (3) at the same average speed makes a wall sweep 1.5 m in one action,
    2.5x the UAV's 0.6 m, where no dodge is possible; at 1 the courses' steps are a third as long and
    the obstacles keep that average speed at every instant (reports/notes.md). 3 remains available."""
