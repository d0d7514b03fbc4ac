"""The validated :class:`Course` model.

A course is what the paper's Gazebo worlds are (§4.1, §4.2): static geometry,
moving obstacles, ordered named areas used by the area reward (Figures 9-10),
a start region and a goal region marked by a red "H" sign.

All positions are in the world frame (x along the course, y left, z up),
metres. Regions are axis-aligned boxes given by their low and high corners.

YAML loading and validation live in :mod:`scannav.world.course_yaml`; this
module is the plain data model that every other module consumes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import Geometry


@dataclass(frozen=True)
class Region:
    """Axis-aligned box region in the world frame, metres."""

    lo_m: tuple[float, float, float]
    """Low corner (x, y, z)."""
    hi_m: tuple[float, float, float]
    """High corner (x, y, z)."""

    def contains(self, pos_world_m: np.ndarray) -> bool:
        """True if the point lies inside or on the boundary."""
        p = np.asarray(pos_world_m, dtype=np.float64)
        return bool(np.all(p >= self.lo_m) and np.all(p <= self.hi_m))

    @property
    def center_m(self) -> np.ndarray:
        """Region centre (3,)."""
        return 0.5 * (np.asarray(self.lo_m) + np.asarray(self.hi_m))


@dataclass(frozen=True)
class Area:
    """A named virtual area of the course (paper §4.1, Figures 9-10)."""

    name: str
    """Human-readable name, e.g. "area1"."""
    region: Region
    """Where the area is."""


@dataclass(frozen=True)
class Mover:
    """A dynamic obstacle moving back and forth along a straight line (paper §4.1, §6).

    The mover's offset is ``axis * s`` with ``s`` in ``[s_min_m, s_max_m]``;
    every ``WorldConfig.mover_every_n_actions`` UAV actions it advances ``step_m``
    along its current direction and reverses at the limits.
    """

    name: str
    """Name of the moving element."""
    axis: tuple[float, float, float]
    """Unit direction of motion in the world frame."""
    s_min_m: float
    """Lower limit of the travel parameter, metres."""
    s_max_m: float
    """Upper limit of the travel parameter, metres."""
    step_m: float
    """Distance advanced per mover step, metres."""
    s0_m: float = 0.0
    """Initial travel parameter (used when not randomised), metres."""


@dataclass(frozen=True)
class Start:
    """Start region of the course (the paper's initial-state distribution D)."""

    region: Region
    """Positions the drone may start from; D uses its centre."""
    yaw_rad: float = 0.0
    """Initial heading, radians, counter-clockwise from +x."""


@dataclass(frozen=True)
class Goal:
    """Goal region; the sign itself is part of the geometry with ``TEX_GOAL_H``."""

    region: Region
    """Reaching any point inside ends the episode with the goal reward."""


@dataclass(frozen=True)
class Course:
    """A complete, validated course."""

    name: str
    """Course name, e.g. "static"."""
    bounds: Region
    """Outer bounds of the flyable space."""
    geometry: Geometry
    """All primitives, composites already expanded."""
    areas: tuple[Area, ...]
    """Ordered areas; entering area k+1 from area k earns the area reward."""
    start: Start
    """Start region and heading."""
    goal: Goal
    """Goal region."""
    movers: tuple[Mover, ...]
    """Dynamic obstacles; ``geometry.mover`` indexes into this tuple."""
    route_m: np.ndarray
    """(K, 3) polyline through free space from start to goal; progress along it drives the motivation reward and RSP samples near it."""
    source: str = "<memory>"
    """File the course was loaded from."""
