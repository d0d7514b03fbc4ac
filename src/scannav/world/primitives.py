"""Course composites expanded into :class:`~scannav.world.geometry.PrimitiveRow` lists.

The paper's Gazebo worlds (§4.1, §4.2, Figures 5-10, 27-28) are built from
trees, walls with windows, a curved pipe, nets, a staircase, rooms and a red
"H" goal sign. Every kernel only understands yawed boxes and vertical
cylinders, so each composite here returns the rows that make it up.

Frames and units: world frame (x along the course, y left, z up), metres,
radians. A composite with a ``yaw_rad`` has its own axis ``u`` along
``(cos yaw, sin yaw)`` in the horizontal plane; "offsets along the wall" are
coordinates on that axis measured from the composite's centre.

Semantics: floors, stair treads and slab tops are ``SEM_FLOOR``, ceilings
``SEM_CEILING``, the sign ``SEM_GOAL``, everything else ``SEM_OBSTACLE``.
Functions here check their arguments and raise ``ValueError`` naming the
argument; :mod:`scannav.world.course_yaml` re-checks with YAML key paths.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .geometry import (SEM_CEILING, SEM_FLOOR, SEM_GOAL, SEM_OBSTACLE, TEX_GOAL_H, PrimitiveRow, box,
                       cylinder)

Color = tuple[int, int, int]

# Readable default colours (the RGB render and the lead's plots use them).
COLOR_FLOOR: Color = (128, 128, 128)
COLOR_CEILING: Color = (215, 215, 220)
COLOR_BOUNDARY: Color = (185, 185, 180)
COLOR_WALL: Color = (205, 190, 155)
COLOR_NET: Color = (45, 45, 50)
COLOR_PIPE: Color = (230, 120, 30)
COLOR_STAIRS: Color = (165, 140, 110)
COLOR_SLAB: Color = (150, 150, 150)
COLOR_TRUNK: Color = (110, 75, 40)
COLOR_CROWN: Color = (45, 140, 55)
COLOR_SIGN: Color = (250, 250, 250)
COLOR_BOX: Color = (160, 160, 170)
COLOR_CYLINDER: Color = (150, 150, 175)

_EPS_M = 1e-9
"""Pieces thinner than this are dropped (a window flush with a wall edge)."""
_OVERLAP_M = 0.01
"""Overlap between consecutive pipe segments so that their walls never leave a crack."""


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not value > 0 or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number > 0, got {value}")
    return value


def _local_to_world(center_xy_m: Sequence[float], yaw_rad: float, u_m: float, v_m: float) -> tuple[float, float]:
    """World (x, y) of the point at (u, v) in a composite's own horizontal frame."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return center_xy_m[0] + c * u_m - s * v_m, center_xy_m[1] + s * u_m + c * v_m


def rect_minus_holes(lo_uv: Sequence[float], hi_uv: Sequence[float],
                     holes: Sequence[tuple[Sequence[float], Sequence[float]]]
                     ) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """Cover the rectangle ``[lo, hi]`` minus the union of rectangular ``holes`` with disjoint rectangles.

    A sweep along u: between consecutive hole edges the holes covering the
    whole strip cut it into solid v-intervals; equal neighbouring strips merge.
    Holes are clipped to the rectangle. Returns a list of ``(lo_uv, hi_uv)``.
    """
    u0, v0 = map(float, lo_uv)
    u1, v1 = map(float, hi_uv)
    clipped = []
    for (a, b) in holes:
        a0, b0 = max(float(a[0]), u0), max(float(a[1]), v0)
        a1, b1 = min(float(b[0]), u1), min(float(b[1]), v1)
        if a1 - a0 > _EPS_M and b1 - b0 > _EPS_M:
            clipped.append((a0, b0, a1, b1))
    cuts = sorted({u0, u1, *[h[0] for h in clipped], *[h[2] for h in clipped]})
    strips: list[tuple[float, float, tuple[tuple[float, float], ...]]] = []
    for ua, ub in zip(cuts[:-1], cuts[1:]):
        if ub - ua <= _EPS_M:
            continue
        gaps = sorted((h[1], h[3]) for h in clipped if h[0] <= ua + _EPS_M and h[2] >= ub - _EPS_M)
        solid, z = [], v0
        for g0, g1 in gaps:
            if g0 - z > _EPS_M:
                solid.append((z, g0))
            z = max(z, g1)
        if v1 - z > _EPS_M:
            solid.append((z, v1))
        key = tuple(solid)
        if strips and strips[-1][2] == key and abs(strips[-1][1] - ua) <= _EPS_M:
            strips[-1] = (strips[-1][0], ub, key)
        else:
            strips.append((ua, ub, key))
    return [((ua, za), (ub, zb)) for ua, ub, key in strips for za, zb in key]


# --------------------------------------------------------------------------- plain solids

def box_element(center_m: Sequence[float], size_m: Sequence[float], yaw_rad: float = 0.0, *,
                color: Color = COLOR_BOX, semantic: int = SEM_OBSTACLE, name: str = "") -> list[PrimitiveRow]:
    """One box of full extents ``size_m`` (along its own x, y, z) centred at ``center_m``."""
    half = [0.5 * _positive(f"size_m[{i}]", s) for i, s in enumerate(size_m)]
    return [box(center_m, half, yaw_rad, color=color, semantic=semantic, name=name)]


def cylinder_element(center_m: Sequence[float], radius_m: float, height_m: float, *,
                     color: Color = COLOR_CYLINDER, semantic: int = SEM_OBSTACLE, name: str = "") -> list[PrimitiveRow]:
    """One vertical cylinder centred at ``center_m``."""
    return [cylinder(center_m, _positive("radius_m", radius_m), 0.5 * _positive("height_m", height_m),
                     color=color, semantic=semantic, name=name)]


# --------------------------------------------------------------------------- walls, nets

@dataclass(frozen=True)
class Window:
    """A rectangular opening in a :func:`window_wall` (a door when ``z_bottom_m`` is the wall base)."""

    offset_m: float
    """Opening centre along the wall's own axis, from the wall centre, metres."""
    width_m: float
    """Opening width along the wall, metres."""
    z_bottom_m: float
    """World height of the sill, metres."""
    z_top_m: float
    """World height of the lintel, metres."""


def window_wall(center_xy_m: Sequence[float], length_m: float, yaw_rad: float, thickness_m: float,
                height_m: float, base_z_m: float = 0.0, windows: Sequence[Window] = (), *,
                color: Color = COLOR_WALL, name: str = "") -> list[PrimitiveRow]:
    """A straight wall along its own axis with rectangular openings, as the solid boxes around them.

    The wall spans ``u in [-length/2, length/2]`` along ``(cos yaw, sin yaw)``
    from ``center_xy_m``, ``z in [base_z, base_z + height]``, and is
    ``thickness_m`` thick. Paper §4.1: Area 2 walls with windows.
    """
    half_len = 0.5 * _positive("length_m", length_m)
    half_t = 0.5 * _positive("thickness_m", thickness_m)
    top = base_z_m + _positive("height_m", height_m)
    holes = []
    for i, w in enumerate(windows):
        _positive(f"windows[{i}].width_m", w.width_m)
        if not w.z_top_m > w.z_bottom_m:
            raise ValueError(f"windows[{i}]: z_top_m {w.z_top_m} must be > z_bottom_m {w.z_bottom_m}")
        lo_u, hi_u = w.offset_m - 0.5 * w.width_m, w.offset_m + 0.5 * w.width_m
        inside_u = -half_len - 1e-9 <= lo_u and hi_u <= half_len + 1e-9
        if not (inside_u and base_z_m - 1e-9 <= w.z_bottom_m and w.z_top_m <= top + 1e-9):
            raise ValueError(f"windows[{i}]: opening u [{lo_u}, {hi_u}], z [{w.z_bottom_m}, {w.z_top_m}] "
                             f"is not inside the wall u [{-half_len}, {half_len}], z [{base_z_m}, {top}]")
        holes.append(((lo_u, w.z_bottom_m), (hi_u, w.z_top_m)))
    rows = []
    for (ua, za), (ub, zb) in rect_minus_holes((-half_len, base_z_m), (half_len, top), holes):
        x, y = _local_to_world(center_xy_m, yaw_rad, 0.5 * (ua + ub), 0.0)
        rows.append(box((x, y, 0.5 * (za + zb)), (0.5 * (ub - ua), half_t, 0.5 * (zb - za)), yaw_rad,
                        color=color, name=name))
    return rows


def net(center_xy_m: Sequence[float], length_m: float, yaw_rad: float, base_z_m: float, height_m: float,
        pitch_m: float = 0.25, strand_m: float = 0.04, *, color: Color = COLOR_NET,
        name: str = "") -> list[PrimitiveRow]:
    """A vertical net: a grid of thin square strands, the only geometry (the holes stay open for rays).

    Strands run along the net's own axis and vertically, at a spacing of at
    most ``pitch_m`` (the spacing is shrunk so the border strands lie on the
    net's edges), so each hole is at most ``pitch_m - strand_m`` wide: far
    smaller than a 0.65 m drone (paper §4.1, Area 3 nets).
    """
    length_m, height_m = _positive("length_m", length_m), _positive("height_m", height_m)
    pitch_m, strand_m = _positive("pitch_m", pitch_m), _positive("strand_m", strand_m)
    if strand_m >= pitch_m:
        raise ValueError(f"strand_m {strand_m} must be < pitch_m {pitch_m}")
    h = 0.5 * strand_m
    n_u = max(1, math.ceil(length_m / pitch_m - 1e-9))
    n_z = max(1, math.ceil(height_m / pitch_m - 1e-9))
    rows = []
    # Vertical strands, inset by half a strand so the net stays inside its nominal extent.
    for k in range(n_u + 1):
        u = -0.5 * length_m + h + k * (length_m - strand_m) / n_u
        x, y = _local_to_world(center_xy_m, yaw_rad, u, 0.0)
        rows.append(box((x, y, base_z_m + 0.5 * height_m), (h, h, 0.5 * height_m), yaw_rad, color=color, name=name))
    for j in range(n_z + 1):
        z = base_z_m + h + j * (height_m - strand_m) / n_z
        rows.append(box((center_xy_m[0], center_xy_m[1], z), (0.5 * length_m, h, h), yaw_rad, color=color, name=name))
    return rows


# --------------------------------------------------------------------------- pipe

@dataclass(frozen=True)
class PipeSection:
    """One piece of a pipe centreline: a straight (``angle_rad == 0``) or a circular arc."""

    length_m: float = 0.0
    """Straight length, metres (used when ``angle_rad`` is 0)."""
    angle_rad: float = 0.0
    """Arc turn, radians, positive = left (counter-clockwise seen from above)."""
    radius_m: float = 0.0
    """Arc radius of the centreline, metres (used when ``angle_rad`` is not 0)."""


def pipe_centerline(start_xy_m: Sequence[float], heading_rad: float, sections: Sequence[PipeSection],
                    max_arc_step_rad: float = math.radians(8.75)) -> np.ndarray:
    """Vertices (K, 2) of the pipe's polygonal centreline in the world x-y plane, metres.

    Arcs are split into chords of at most ``max_arc_step_rad``; every vertex
    lies on the exact arc. The pipe's walls are offset from these chords.
    """
    if not sections:
        raise ValueError("sections must not be empty")
    p = np.array(start_xy_m, dtype=np.float64)
    h = float(heading_rad)
    pts = [p.copy()]
    for i, sec in enumerate(sections):
        if sec.angle_rad == 0.0:
            p = p + _positive(f"sections[{i}].length_m", sec.length_m) * np.array([math.cos(h), math.sin(h)])
            pts.append(p.copy())
            continue
        r = _positive(f"sections[{i}].radius_m", sec.radius_m)
        side = math.copysign(1.0, sec.angle_rad)
        center = p + side * r * np.array([-math.sin(h), math.cos(h)])
        n = max(1, math.ceil(abs(sec.angle_rad) / max_arc_step_rad - 1e-9))
        for k in range(1, n + 1):
            hk = h + sec.angle_rad * k / n
            pts.append(center - side * r * np.array([-math.sin(hk), math.cos(hk)]))
        h += sec.angle_rad
        p = pts[-1].copy()
    return np.array(pts)


def pipe(start_xy_m: Sequence[float], heading_rad: float, z_m: float, sections: Sequence[PipeSection],
         inner_width_m: float = 1.1, inner_height_m: float = 1.1, wall_m: float = 0.1, *,
         color: Color = COLOR_PIPE, name: str = "") -> list[PrimitiveRow]:
    """A square-section tube the drone flies through, following a horizontal centreline at height ``z_m``.

    Each centreline chord becomes four yawed boxes (floor, ceiling, left and
    right walls). At a joint that turns by ``d``, the pieces on the outside of
    the turn are lengthened by ``(inner_width/2 + wall) * tan(|d|/2)`` so the
    wedge between chords is closed; pieces on the inside already overlap.
    Paper §5.1/Figure 26: the drone passes the narrow, curved pipe at about 1.5 m.
    """
    w2 = 0.5 * _positive("inner_width_m", inner_width_m)
    hh = 0.5 * _positive("inner_height_m", inner_height_m)
    t = _positive("wall_m", wall_m)
    for i, sec in enumerate(sections):
        if sec.angle_rad != 0.0 and not sec.radius_m > w2 + t:
            raise ValueError(f"sections[{i}].radius_m {sec.radius_m} must be > inner_width_m/2 + wall_m = {w2 + t} "
                             "(the inner wall would fold over itself)")
    pts = pipe_centerline(start_xy_m, heading_rad, sections)
    d = np.diff(pts, axis=0)
    seg_len = np.hypot(d[:, 0], d[:, 1])
    head = np.arctan2(d[:, 1], d[:, 0])
    turn = np.zeros(len(head) + 1)  # turn[k]: heading change at vertex k (0 at the open ends)
    turn[1:-1] = (np.diff(head) + np.pi) % (2 * np.pi) - np.pi
    if np.any(np.abs(turn) > math.radians(60)):
        raise ValueError("sections: consecutive chords turn by more than 60 degrees")
    ext = (w2 + t) * np.tan(0.5 * np.abs(turn)) + _OVERLAP_M
    ext[0] = ext[-1] = 0.0
    rows = []
    for k in range(len(head)):
        # (extension at start, extension at end) for symmetric pieces and for each side wall.
        sym = (ext[k], ext[k + 1])
        left = tuple(ext[j] if turn[j] < 0 else min(ext[j], _OVERLAP_M) for j in (k, k + 1))
        right = tuple(ext[j] if turn[j] > 0 else min(ext[j], _OVERLAP_M) for j in (k, k + 1))
        for (es, ee), v, hv, zc, hz in (
                (sym, 0.0, w2 + t, z_m - hh - 0.5 * t, 0.5 * t),      # floor
                (sym, 0.0, w2 + t, z_m + hh + 0.5 * t, 0.5 * t),      # ceiling
                (left, w2 + 0.5 * t, 0.5 * t, z_m, hh + t),           # left wall
                (right, -(w2 + 0.5 * t), 0.5 * t, z_m, hh + t)):      # right wall
            u_mid = 0.5 * (seg_len[k] + ee - es)
            x, y = _local_to_world(pts[k], head[k], u_mid, v)
            rows.append(box((x, y, zc), (0.5 * (seg_len[k] + es + ee), hv, hz), head[k], color=color, name=name))
    return rows


# --------------------------------------------------------------------------- stairs, trees

def stairs(start_xy_m: Sequence[float], yaw_rad: float, z_from_m: float, z_to_m: float, n_steps: int,
           tread_m: float, width_m: float, *, color: Color = COLOR_STAIRS, name: str = "") -> list[PrimitiveRow]:
    """A staircase of solid steps rising along ``(cos yaw, sin yaw)`` from ``z_from_m`` to ``z_to_m``.

    ``start_xy_m`` is the middle of the first step's front edge. Step k spans
    ``u in [k tread, (k+1) tread]`` and is solid from ``z_from`` up to its
    tread at ``z_from + (k+1) rise``; treads are ``SEM_FLOOR`` (paper §4.2: the
    only way between the two floors is a staircase).
    """
    if not z_to_m > z_from_m:
        raise ValueError(f"z_to_m {z_to_m} must be > z_from_m {z_from_m}")
    if int(n_steps) != n_steps or n_steps < 1:
        raise ValueError(f"n_steps must be an integer >= 1, got {n_steps}")
    tread_m, width_m = _positive("tread_m", tread_m), _positive("width_m", width_m)
    rise = (z_to_m - z_from_m) / n_steps
    rows = []
    for k in range(int(n_steps)):
        x, y = _local_to_world(start_xy_m, yaw_rad, (k + 0.5) * tread_m, 0.0)
        h = 0.5 * (k + 1) * rise
        rows.append(box((x, y, z_from_m + h), (0.5 * tread_m, 0.5 * width_m, h), yaw_rad,
                        color=color, semantic=SEM_FLOOR, name=name))
    return rows


def tree(base_m: Sequence[float], trunk_radius_m: float, crown_bottom_m: float, crown_top_m: float,
         crown_radius_m: float, layers: int = 2, *, trunk_color: Color = COLOR_TRUNK,
         crown_color: Color = COLOR_CROWN, name: str = "") -> list[PrimitiveRow]:
    """A tree: a brown trunk cylinder and a green crown of ``layers`` stacked, narrowing cylinders.

    ``crown_bottom_m`` and ``crown_top_m`` are heights above ``base_m`` (x, y, z
    of the trunk foot). Paper §4.1, Area 1: the drone weaves between trees and
    changes height under and beside their crowns.
    """
    trunk_radius_m = _positive("trunk_radius_m", trunk_radius_m)
    crown_radius_m = _positive("crown_radius_m", crown_radius_m)
    _positive("crown_bottom_m", crown_bottom_m)
    if not crown_top_m > crown_bottom_m:
        raise ValueError(f"crown_top_m {crown_top_m} must be > crown_bottom_m {crown_bottom_m}")
    if trunk_radius_m >= crown_radius_m:
        raise ValueError(f"trunk_radius_m {trunk_radius_m} must be < crown_radius_m {crown_radius_m}")
    if int(layers) != layers or layers < 1:
        raise ValueError(f"layers must be an integer >= 1, got {layers}")
    x, y, z0 = map(float, base_m)
    # The trunk reaches a little into the crown so that no gap shows between them.
    trunk_top = crown_bottom_m + 0.5 * (crown_top_m - crown_bottom_m) / layers
    rows = [cylinder((x, y, z0 + 0.5 * trunk_top), trunk_radius_m, 0.5 * trunk_top, color=trunk_color, name=name)]
    dz = (crown_top_m - crown_bottom_m) / layers
    for i in range(int(layers)):
        r = crown_radius_m * (1.0 - 0.35 * i / max(1, layers - 1))
        rows.append(cylinder((x, y, z0 + crown_bottom_m + (i + 0.5) * dz), r, 0.5 * dz, color=crown_color, name=name))
    return rows


# --------------------------------------------------------------------------- rooms

def floor_slab(lo_xy_m: Sequence[float], hi_xy_m: Sequence[float], z_top_m: float, thickness_m: float = 0.1, *,
               color: Color = COLOR_FLOOR, name: str = "") -> list[PrimitiveRow]:
    """A floor whose walkable top is at ``z_top_m`` (``SEM_FLOOR``)."""
    return slab(lo_xy_m, hi_xy_m, z_top_m - _positive("thickness_m", thickness_m), z_top_m, (),
                color=color, name=name)


def ceiling(lo_xy_m: Sequence[float], hi_xy_m: Sequence[float], z_bottom_m: float, thickness_m: float = 0.1, *,
            color: Color = COLOR_CEILING, name: str = "") -> list[PrimitiveRow]:
    """A ceiling whose underside is at ``z_bottom_m`` (``SEM_CEILING``)."""
    rows = slab(lo_xy_m, hi_xy_m, z_bottom_m, z_bottom_m + _positive("thickness_m", thickness_m), (),
                color=color, name=name)
    for r in rows:
        r.semantic = SEM_CEILING
    return rows


def slab(lo_xy_m: Sequence[float], hi_xy_m: Sequence[float], z_bottom_m: float, z_top_m: float,
         openings: Sequence[tuple[Sequence[float], Sequence[float]]] = (), *,
         color: Color = COLOR_SLAB, name: str = "") -> list[PrimitiveRow]:
    """A horizontal axis-aligned slab (an upper storey floor) with rectangular openings (a stairwell).

    ``openings`` are ``(lo_xy, hi_xy)`` rectangles that must lie inside the slab.
    The slab's boxes are ``SEM_FLOOR`` (their tops are the upper storey's floor).
    """
    if not z_top_m > z_bottom_m:
        raise ValueError(f"z_top_m {z_top_m} must be > z_bottom_m {z_bottom_m}")
    for ax in (0, 1):
        if not hi_xy_m[ax] > lo_xy_m[ax]:
            raise ValueError(f"hi_xy_m[{ax}] {hi_xy_m[ax]} must be > lo_xy_m[{ax}] {lo_xy_m[ax]}")
    for i, (a, b) in enumerate(openings):
        if not all(lo_xy_m[ax] - 1e-9 <= a[ax] < b[ax] <= hi_xy_m[ax] + 1e-9 for ax in (0, 1)):
            raise ValueError(f"openings[{i}] {list(a)}..{list(b)} is empty or not inside the slab")
    zc, hz = 0.5 * (z_bottom_m + z_top_m), 0.5 * (z_top_m - z_bottom_m)
    return [box((0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1]), zc), (0.5 * (b[0] - a[0]), 0.5 * (b[1] - a[1]), hz),
                color=color, semantic=SEM_FLOOR, name=name)
            for a, b in rect_minus_holes(lo_xy_m, hi_xy_m, openings)]


def boundary_walls(lo_m: Sequence[float], hi_m: Sequence[float], thickness_m: float = 0.2, *,
                   color: Color = COLOR_BOUNDARY, name: str = "") -> list[PrimitiveRow]:
    """Four walls just outside the bounds ``[lo_m, hi_m]``: their inner faces are the bounds' sides."""
    t = _positive("thickness_m", thickness_m)
    (x0, y0, z0), (x1, y1, z1) = lo_m, hi_m
    zc, hz = 0.5 * (z0 + z1), 0.5 * (z1 - z0)
    hx, hy = 0.5 * (x1 - x0), 0.5 * (y1 - y0)
    _positive("hi_m - lo_m", min(hx, hy, hz))
    xc, yc = x0 + hx, y0 + hy
    return [box((x0 - 0.5 * t, yc, zc), (0.5 * t, hy + t, hz), color=color, name=name),
            box((x1 + 0.5 * t, yc, zc), (0.5 * t, hy + t, hz), color=color, name=name),
            box((xc, y0 - 0.5 * t, zc), (hx, 0.5 * t, hz), color=color, name=name),
            box((xc, y1 + 0.5 * t, zc), (hx, 0.5 * t, hz), color=color, name=name)]


def sign(center_m: Sequence[float], width_m: float, height_m: float, thickness_m: float = 0.1,
         yaw_rad: float = 0.0, *, color: Color = COLOR_SIGN, name: str = "") -> list[PrimitiveRow]:
    """The goal sign (paper §3: a red "H" at the end of the course): one ``TEX_GOAL_H``, ``SEM_GOAL`` box.

    The H is on the box's local -x face, so a drone flying along heading
    ``yaw_rad`` sees it head-on: ``yaw_rad = 0`` faces a drone flying along +x.
    """
    half = (0.5 * _positive("thickness_m", thickness_m), 0.5 * _positive("width_m", width_m),
            0.5 * _positive("height_m", height_m))
    return [box(center_m, half, yaw_rad, color=color, texture=TEX_GOAL_H, semantic=SEM_GOAL, name=name)]
