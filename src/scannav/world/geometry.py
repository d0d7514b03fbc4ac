"""Flat primitive tables: the one geometry format every kernel reads.

Every course, whatever composites it was written with, expands to a
:class:`Geometry`: a structure-of-arrays table of two analytic primitive kinds.

* ``KIND_BOX``: an oriented box, rotated about the world z axis only (yaw).
  ``half_m`` holds the three half extents along the box's own x, y, z axes.
* ``KIND_CYL``: a vertical (world z) cylinder. ``half_m[0]`` is the radius,
  ``half_m[1]`` is ignored (kept equal to the radius), ``half_m[2]`` is the half
  height. ``yaw_rad`` only rotates its texture (unused today).

Frames and units: world frame is ENU-like, x along the course, y to the left,
z up, metres; the floor of the first storey is z = 0. ``center_m`` is the
primitive centre in the world frame *with its mover at offset 0*.

Moving obstacles (paper §4.1, §6): primitives with ``mover >= 0`` belong to
mover ``mover``; at run time their centre is ``center_m + offset_m[mover]``
where ``offset_m`` is a (M, 3) array owned by the world state. This keeps the
table immutable and lets a batch of worlds share it, each with its own offsets.

``texture`` selects a procedural texture in the RGB render:
``TEX_NONE`` (flat ``color``) or ``TEX_GOAL_H`` (the goal sign: a red "H" on
white, drawn on the box face whose outward normal is the box's local -x axis,
i.e. the face a drone flying along +x sees).

``semantic`` tags what a surface is, for ground truth only (perception never
reads it): ``SEM_OBSTACLE``, ``SEM_FLOOR`` (walkable horizontal surface:
floors, stair treads, the upper storey), ``SEM_CEILING``, ``SEM_GOAL``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

KIND_BOX = 0
KIND_CYL = 1

TEX_NONE = 0
TEX_GOAL_H = 1

SEM_OBSTACLE = 0
SEM_FLOOR = 1
SEM_CEILING = 2
SEM_GOAL = 3


@dataclass(frozen=True)
class Geometry:
    """Immutable structure-of-arrays table of N primitives (see module doc)."""

    kind: np.ndarray
    """(N,) int32, ``KIND_BOX`` or ``KIND_CYL``."""
    center_m: np.ndarray
    """(N, 3) float64, centre in the world frame at mover offset 0, metres."""
    half_m: np.ndarray
    """(N, 3) float64, half extents (box) or (radius, radius, half height) (cylinder), metres."""
    yaw_rad: np.ndarray
    """(N,) float64, rotation about world z, radians, counter-clockwise seen from above."""
    color: np.ndarray
    """(N, 3) uint8, flat RGB colour."""
    mover: np.ndarray
    """(N,) int32, index of the mover this primitive rides on, or -1 if static."""
    texture: np.ndarray
    """(N,) int32, ``TEX_*`` procedural texture id."""
    semantic: np.ndarray
    """(N,) int32, ``SEM_*`` ground-truth tag."""
    names: tuple[str, ...] = field(default=())
    """(N,) human-readable name of the course element each primitive came from."""

    def __post_init__(self) -> None:
        n = len(self.kind)
        shapes = {
            "kind": (self.kind, (n,)),
            "center_m": (self.center_m, (n, 3)),
            "half_m": (self.half_m, (n, 3)),
            "yaw_rad": (self.yaw_rad, (n,)),
            "color": (self.color, (n, 3)),
            "mover": (self.mover, (n,)),
            "texture": (self.texture, (n,)),
            "semantic": (self.semantic, (n,)),
        }
        for key, (arr, shape) in shapes.items():
            if arr.shape != shape:
                raise ValueError(f"Geometry.{key} has shape {arr.shape}, expected {shape}")
        if self.names and len(self.names) != n:
            raise ValueError(f"Geometry.names has {len(self.names)} entries, expected {n}")
        if np.any(self.half_m <= 0):
            raise ValueError("Geometry.half_m must be strictly positive")
        for arr in shapes.values():
            arr[0].setflags(write=False)

    @property
    def n(self) -> int:
        """Number of primitives."""
        return len(self.kind)

    @property
    def n_movers(self) -> int:
        """Number of distinct movers referenced (max mover index + 1)."""
        return int(self.mover.max()) + 1 if self.n and self.mover.max() >= 0 else 0

    @staticmethod
    def from_rows(rows: list["PrimitiveRow"]) -> "Geometry":
        """Build a table from a list of :class:`PrimitiveRow`."""
        n = len(rows)
        g = Geometry(
            kind=np.array([r.kind for r in rows], dtype=np.int32).reshape(n),
            center_m=np.array([r.center_m for r in rows], dtype=np.float64).reshape(n, 3),
            half_m=np.array([r.half_m for r in rows], dtype=np.float64).reshape(n, 3),
            yaw_rad=np.array([r.yaw_rad for r in rows], dtype=np.float64).reshape(n),
            color=np.array([r.color for r in rows], dtype=np.uint8).reshape(n, 3),
            mover=np.array([r.mover for r in rows], dtype=np.int32).reshape(n),
            texture=np.array([r.texture for r in rows], dtype=np.int32).reshape(n),
            semantic=np.array([r.semantic for r in rows], dtype=np.int32).reshape(n),
            names=tuple(r.name for r in rows),
        )
        return g

    def aabb_m(self, offsets_m: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Per-primitive world AABBs (lo, hi), each (N, 3), with movers at ``offsets_m`` (M, 3)."""
        c = self.center_m.copy()
        if offsets_m is not None and self.n_movers:
            moving = self.mover >= 0
            c[moving] += offsets_m[self.mover[moving]]
        ext = self.half_m.copy()
        box = self.kind == KIND_BOX
        cy, sy = np.abs(np.cos(self.yaw_rad[box])), np.abs(np.sin(self.yaw_rad[box]))
        hx, hy = self.half_m[box, 0], self.half_m[box, 1]
        ext[box, 0] = cy * hx + sy * hy
        ext[box, 1] = sy * hx + cy * hy
        return c - ext, c + ext


@dataclass
class PrimitiveRow:
    """One primitive, as composites emit it before packing into a :class:`Geometry`."""

    kind: int
    center_m: tuple[float, float, float]
    half_m: tuple[float, float, float]
    yaw_rad: float = 0.0
    color: tuple[int, int, int] = (160, 160, 160)
    mover: int = -1
    texture: int = TEX_NONE
    semantic: int = SEM_OBSTACLE
    name: str = ""


def box(center_m, half_m, yaw_rad=0.0, **kw) -> PrimitiveRow:
    """Convenience constructor for a yawed box row."""
    return PrimitiveRow(KIND_BOX, tuple(map(float, center_m)), tuple(map(float, half_m)), float(yaw_rad), **kw)


def cylinder(center_m, radius_m, half_height_m, **kw) -> PrimitiveRow:
    """Convenience constructor for a vertical cylinder row."""
    r = float(radius_m)
    return PrimitiveRow(KIND_CYL, tuple(map(float, center_m)), (r, r, float(half_height_m)), 0.0, **kw)
