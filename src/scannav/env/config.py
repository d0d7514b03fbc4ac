"""The environment's configuration: the world plus the task (rewards, starts, detection, noise)."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..config import WorldConfig
from ..perception.obstacles import DetectorConfig
from .goal import GoalConfig
from .noise import NoiseConfig
from .rewards import RewardConfig
from .frame_stack import MAX_FRAME_STACK, MAX_FRAME_STRIDE, check_frame_stride  # noqa: F401 (bounds, re-exported)
from .starts import StartConfig

OBS_MODES = ("depth", "rgb", "rgbd")


@dataclass(frozen=True)
class EnvConfig:
    """Everything a :class:`~scannav.env.scan_env.ScanNavEnv` needs besides the course."""

    obs_mode: str = "rgbd"
    """Observation keys: "depth" (depth only), "rgb" (rgb only) or "rgbd" (both), paper §3."""
    max_steps: int | None = None
    """Step limit (sets ``truncated``); None = 2.5x the route length at full gas, plus 50."""
    world: WorldConfig = field(default_factory=WorldConfig)
    """Camera, flight limits and mover schedule."""
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    """Onboard obstacle detection (RANSAC floor removal, collision threshold)."""
    reward: RewardConfig = field(default_factory=RewardConfig)
    """Scales of the four reward terms."""
    start: StartConfig = field(default_factory=StartConfig)
    """Start distribution: D, RSP or CSS."""
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    """Optional camera noise (paper §6.2); off by default."""
    terminate_on_collision: bool = True
    """End the episode on an onboard-detected collision, as in the paper (§3: collision is terminal)."""
    goal_reached_requires_no_crash: bool = True
    """A step that reaches the goal but also makes ground-truth contact counts as a crash, not a success."""
    goal_obs: bool = False
    """Add the observation key ``goal`` (body-frame unit vector to the next waypoint plus its distance, see
    :mod:`scannav.env.goal`). Off by default: the paper's SCAN sees RGB-D only (§3)."""
    goal: GoalConfig = field(default_factory=GoalConfig)
    """Waypoints, reach radius, distance clip and noise of the goal observation (used only with ``goal_obs``)."""
    frame_stack: int = 1
    """Frames per image key, 1..4, newest first: ``rgb`` gets 3k channels (0:3 the current frame, 3:6 the one
    before, ...), ``depth`` k channels (0 the current). Beyond the paper (its SCAN sees one frame, §3): with
    k > 1 the direction of moving walls and nets becomes observable. 1 = the paper's observation, exactly."""
    frame_stride: int = 1
    """Actions between stacked frames, 1..8 (> 1 needs ``frame_stack`` >= 2): the stack holds the frames 0, s,
    ..., (k-1)s actions ago, so a k-frame policy remembers (k-1)s actions (at 2 Hz, (k-1)s/2 s) back.
    Beyond the paper. 1 = consecutive frames, exactly as before."""

    def __post_init__(self) -> None:
        if self.obs_mode not in OBS_MODES:
            raise ValueError(f"EnvConfig.obs_mode must be one of {OBS_MODES}, got {self.obs_mode!r}")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"EnvConfig.max_steps must be >= 1 or None, got {self.max_steps}")
        k = self.frame_stack
        # bool is an int subclass: True would silently mean 1 frame.
        if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= MAX_FRAME_STACK:
            raise ValueError(f"EnvConfig.frame_stack must be an int in [1, {MAX_FRAME_STACK}], got {k!r}")
        check_frame_stride(self.frame_stride, k)
