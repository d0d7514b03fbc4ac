"""Procedurally generated courses: a chain of modules along a route built by construction.

The paper trains on one hand-built course and tests, without further training,
in an unknown building (§4.2, §6.1). A policy only transfers to what it has
seen, so this generator draws as many courses as you like from the paper's whole
element vocabulary (§4.1: trees with crowns at different heights, window walls,
straight and curved pipes, nets with a gap above, below or at the side, moving
walls and rising and falling nets) plus pillars, half walls, crates and building
interiors (corridors with doors to dead-end side rooms, L- and U-turns,
staircases up and down between storeys with slabs and stairwells, ceilings).

How a course is built
---------------------
A turtle walks the plan: each *module* is a rectangular cell in its own local
frame (``u`` along the module's heading, ``v`` to its left, ``z`` up from the
module's floor level), placed at the turtle's pose (headings are multiples of
90 deg, so footprints and areas stay axis-aligned). A module writes its route
through the cell first and then places its obstacles around that route with
rejection sampling on the exact signed distance, so the route keeps at least
``ProcgenConfig.clearance_m`` (0.45 m) from everything by construction. The
framework adds the floor, the side walls, the junction walls between modules
of different widths or heights, the start wall and the goal wall with the red H
sign (paper §3). Footprints never overlap, so each module's footprint is one
*area* (consecutive route sections: the area reward and RSP/CSS work unchanged).
Course start: the first module's entry; goal: in front of the sign.

The output is a course document in the YAML course format (docs/course_format.md),
validated by the same checks as :func:`~scannav.world.course_yaml.load_course`
with the drone radius raised to the clearance, so ``generate_course`` and the
YAML file written by ``scannav courses generate`` load to the same geometry.

The unknown course is a test, not a template: no module copies its layout.
Randomness comes only from ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from . import primitives as P
from .course import Course
from .distance import primitive_sdf
from .geometry import Geometry

GAP_MIN_M = 1.2
"""Narrowest window, net gap and pipe at difficulty 1, metres: 0.6 m from the route to each side, above
the onboard detector's 0.45 m collision threshold (paper §3) plus the drone's tracking error."""
WALL_T_M = 0.2
"""Thickness of the generated walls, metres."""
STOREY_M = 3.7
"""Floor-to-floor height between storeys: 3.5 m of room plus a 0.2 m slab, metres."""

OBSTACLE_MODULES = ("trees", "windows", "pipe", "nets", "pillars", "half_walls", "crates", "movers", "corridor")
"""Straight obstacle modules the generator draws from (``ProcgenConfig.modules``)."""
TOPOLOGY_MODULES = ("l_turn", "u_turn", "stairs")
"""Modules that change the heading or the storey."""
ALL_MODULES = OBSTACLE_MODULES + TOPOLOGY_MODULES
"""Every module name ``ProcgenConfig.modules`` accepts."""


class ProcgenError(ValueError):
    """Bad generator arguments."""


@dataclass(frozen=True)
class ProcgenConfig:
    """Generator settings; ``difficulty`` scales module count, obstacle density and gap tightness."""

    difficulty: float = 0.5
    """In [0, 1]: 0 = few sparse modules with wide gaps, 1 = many dense modules with tight gaps."""
    modules: tuple[str, ...] = ALL_MODULES
    """Module vocabulary to draw from (names from ``ALL_MODULES``)."""
    min_obstacle_modules: int = 2
    """Obstacle modules at difficulty 0."""
    max_obstacle_modules: int = 7
    """Obstacle modules at difficulty 1."""
    clearance_m: float = 0.45
    """Least distance from the route to any geometry (the drone's 0.33 m sphere plus margin), metres."""
    max_storeys: int = 2
    """Storeys a course may span (stairs up/down move between them)."""
    topology_prob: float = 0.35
    """Chance, before each obstacle module after the first, of a turn or a staircase (scaled up by difficulty)."""
    movers: bool = True
    """Whether moving walls and rising/falling nets may appear."""


@dataclass
class Module:
    """One cell of the chain, in its local frame (see module doc); z is above the module's floor level."""

    kind: str
    length_m: float
    half_width_m: float
    """Footprint half width (interior), metres."""
    elements: list[dict[str, Any]] = field(default_factory=list)
    movers: list[dict[str, Any]] = field(default_factory=list)
    route: list[Any] = field(default_factory=list)
    """Local route points ``(u, v, z)``, or ``{"follow": pipe}`` items."""
    entry_half_m: float | None = None
    """Half width of the entry opening (default: the footprint)."""
    exit_half_m: float | None = None
    entry_clear_m: float | None = None
    """Free height above the entry level at the entry opening (a ceiling lowers it); None = the room height."""
    exit_clear_m: float | None = None
    """Free height above the exit level at the exit opening; None = the room height."""
    side_walls: bool = True
    turn: int = 0
    """+1: the exit is on the left side (heading +90 deg), -1: on the right, 0: straight on."""
    dz_m: float = 0.0
    """Level change from entry to exit, metres."""
    z_low_m: float = 0.0
    """Lowest floor of the module relative to its entry level (a staircase down goes below 0)."""


# --------------------------------------------------------------------------- small helpers

def _lerp(a: float, b: float, t: float) -> float:
    return a + (b - a) * t


def _rounded(x: float) -> float:
    return round(float(x), 3)


def _color(rng: np.random.Generator, base: tuple[int, int, int], jitter: int = 40) -> list[int]:
    return [int(np.clip(c + rng.integers(-jitter, jitter + 1), 0, 255)) for c in base]


_PALETTE = ((200, 60, 50), (60, 110, 190), (220, 180, 60), (90, 160, 90), (150, 90, 160), (200, 130, 70),
            (80, 170, 170), (170, 170, 170))


def _route_samples(route: list[Any], spacing_m: float = 0.1) -> np.ndarray:
    pts = np.array([p for p in route if not isinstance(p, dict)], dtype=np.float64)
    if len(pts) < 2:
        return pts.reshape(-1, 3)
    out = [pts[:1]]
    for a, b in zip(pts[:-1], pts[1:]):
        n = max(1, int(math.ceil(np.linalg.norm(b - a) / spacing_m)))
        t = np.linspace(0.0, 1.0, n + 1)[1:, None]
        out.append(a + t * (b - a))
    return np.concatenate(out)


def _rows_local(el: dict[str, Any]) -> list:
    """Primitive rows of one element dict in the module's local frame (for clearance checks)."""
    from .course_yaml import ELEMENT_SPECS, _build, _mapping  # one parser for YAML and generator
    from .course import Region
    from pathlib import Path
    d = _mapping({k: v for k, v in el.items() if k not in ("type", "name")}, Path("<procgen>"), "element",
                 ELEMENT_SPECS[el["type"]])
    return _build(el["type"], d, el.get("name", "x"), Region((-1e3, -1e3, -1e3), (1e3, 1e3, 1e3)))


def _min_dist(el: dict[str, Any], pts: np.ndarray) -> float:
    if len(pts) == 0:
        return math.inf
    g = Geometry.from_rows(_rows_local(el))
    return float(primitive_sdf(g, pts).min())


class _Builder:
    """Shared context of one course: rng, difficulty, cruise height, clearance, colours."""

    def __init__(self, rng: np.random.Generator, cfg: ProcgenConfig, top_room_m: float):
        self.rng, self.cfg, self.d = rng, cfg, float(cfg.difficulty)
        self.clear = cfg.clearance_m
        self.cruise = float(rng.uniform(1.2, 1.7))
        self.room = top_room_m
        """Height from a floor to the course top, metres."""
        self.wall_color = _color(rng, P.COLOR_WALL)
        self.floor_color = _color(rng, P.COLOR_FLOOR, 30)
        self.n = 0

    def name(self, kind: str) -> str:
        self.n += 1
        return f"{kind}_{self.n}"

    def u(self, lo: float, hi: float) -> float:
        return float(self.rng.uniform(lo, hi))

    def place(self, module: Module, make: Callable[[], dict[str, Any] | None], tries: int = 12,
              margin_m: float = 0.2) -> bool:
        """Add the element ``make()`` draws if it keeps the route clear; up to ``tries`` draws."""
        pts = _route_samples(module.route)
        for _ in range(tries):
            el = make()
            if el is None:
                continue
            if _min_dist(el, pts) >= self.clear + margin_m:
                module.elements.append(el)
                return True
        return False

    def hall(self, kind: str, lo_len: float, hi_len: float) -> Module:
        hw = self.u(2.0, _lerp(4.5, 3.0, self.d))
        return Module(kind, self.u(lo_len, hi_len), hw)

    def begin(self, m: Module) -> None:
        """The route enters straight for 1 m, clear of the junction wall beside the opening."""
        m.route += [(0.0, 0.0, self.cruise), (1.0, 0.0, self.cruise)]

    def end(self, m: Module) -> None:
        m.route += [(m.length_m - 1.0, 0.0, self.cruise), (m.length_m, 0.0, self.cruise)]

    def zigzag(self, m: Module, spacing_m: float, z_jitter: float = 0.0) -> None:
        """A weaving route down the module: a point every ``spacing_m`` at a random lateral offset."""
        n = max(2, int(m.length_m // spacing_m))
        self.begin(m)
        lim = max(0.0, m.half_width_m - 1.0)
        for k in range(1, n):
            u = 1.0 + k * (m.length_m - 2.0) / n
            m.route.append((u, self.u(-lim, lim), self.cruise + self.u(-z_jitter, z_jitter)))
        self.end(m)


# --------------------------------------------------------------------------- obstacle modules

def _trees(b: _Builder) -> Module:
    m = b.hall("trees", 7.0, 12.0)
    b.zigzag(m, 2.5, z_jitter=0.4)
    n = int(m.length_m * 2 * m.half_width_m * _lerp(0.05, 0.13, b.d)) + 2
    crown_color = _color(b.rng, P.COLOR_CROWN)
    def tree() -> dict[str, Any]:
        cr = b.u(0.45, 1.0)
        bottom = b.u(0.6, 2.2)
        return {"type": "tree", "name": b.name("tree"), "base": [_rounded(b.u(0.5, m.length_m - 0.5)),
                _rounded(b.u(-m.half_width_m + 0.3, m.half_width_m - 0.3))], "trunk_radius": _rounded(b.u(0.1, 0.2)),
                "crown_radius": _rounded(cr), "crown_bottom": _rounded(bottom),
                "crown_top": _rounded(bottom + b.u(0.8, 2.2)), "layers": int(b.rng.integers(1, 4)),
                "crown_color": crown_color}
    for _ in range(n):
        b.place(m, tree)
    return m


def _window_wall(b: _Builder, m: Module, u_m: float, n_windows: int) -> tuple[float, float]:
    """A wall across the module at ``u_m`` with ``n_windows`` openings; returns the (v, z) the route takes."""
    hw = m.half_width_m
    wins, used = [], []
    for k in range(n_windows):
        for _ in range(20):
            w = b.u(_lerp(1.6, GAP_MIN_M, b.d), _lerp(2.0, 1.5, b.d))
            h = b.u(_lerp(1.6, GAP_MIN_M, b.d), _lerp(2.0, 1.5, b.d))
            off = b.u(-hw + 0.5 * w + 0.1, hw - 0.5 * w - 0.1)
            zb = b.u(0.35, max(0.4, min(b.room - h - 0.6, 2.4)))
            if all(abs(off - o) > 0.5 * (w + ow) + 0.4 for o, ow in used):
                used.append((off, w))
                wins.append({"offset": _rounded(off), "width": _rounded(w), "z_bottom": _rounded(zb),
                             "z_top": _rounded(zb + h)})
                break
    m.elements.append({"type": "window_wall", "name": b.name("window_wall"), "center": [_rounded(u_m), 0.0],
                       "length": _rounded(2 * hw + 2 * WALL_T_M), "yaw_deg": 90.0, "height": _rounded(b.room),
                       "windows": wins, "color": _color(b.rng, P.COLOR_WALL)})
    w = wins[int(b.rng.integers(len(wins)))]
    return w["offset"], 0.5 * (w["z_bottom"] + w["z_top"])


def _windows(b: _Builder) -> Module:
    m = b.hall("windows", 7.0, 11.0)
    n_walls = 1 if m.length_m < 8.5 else 2
    b.begin(m)
    for k in range(n_walls):
        u = m.length_m * (k + 1) / (n_walls + 1)
        v, z = _window_wall(b, m, u, int(b.rng.integers(1, 3)))
        m.route += [(u - 1.1, v, z), (u + 1.1, v, z)]
    b.end(m)
    return m


def _pipe(b: _Builder) -> Module:
    m = b.hall("pipe", 9.0, 13.0)
    hw = m.half_width_m
    inner = _rounded(b.u(_lerp(1.7, GAP_MIN_M + 0.05, b.d), _lerp(1.9, 1.5, b.d)))
    wall = 0.1
    zc = _rounded(max(b.cruise, 0.5 * inner + wall + 0.1))
    a = 3.0
    curved = b.rng.random() < 0.6
    if curved:
        r = _rounded(b.u(2.5, 4.0))
        ang = _rounded(b.u(20.0, 40.0) * (1 if b.rng.random() < 0.5 else -1))
        straight = _rounded(b.u(0.5, 1.5))
        sections = [{"arc_deg": ang, "radius": r}, {"straight": straight}, {"arc_deg": -ang, "radius": r}]
        shift = 2 * r * (1 - math.cos(math.radians(abs(ang)))) + straight * math.sin(math.radians(abs(ang)))
        run = 2 * r * math.sin(math.radians(abs(ang))) + straight * math.cos(math.radians(abs(ang)))
        v0 = -math.copysign(1.0, ang) * min(0.5 * shift, hw - 0.5 * inner - wall - 0.2)
    else:
        run = _rounded(b.u(3.0, 6.0))
        sections = [{"straight": run}]
        v0 = b.u(-hw + inner, hw - inner) if hw > inner + 0.2 else 0.0
    v0 = _rounded(v0)
    m.length_m = max(m.length_m, a + run + 3.5)
    name = b.name("pipe")
    outer = inner + 2 * wall
    m.elements.append({"type": "window_wall", "name": b.name("pipe_wall"), "center": [a, 0.0],
                       "length": _rounded(2 * hw + 2 * WALL_T_M), "yaw_deg": 90.0, "height": _rounded(b.room),
                       "windows": [{"offset": v0, "width": _rounded(outer), "z_bottom": _rounded(zc - 0.5 * outer),
                                    "z_top": _rounded(zc + 0.5 * outer)}],
                       "color": _color(b.rng, P.COLOR_WALL)})
    m.elements.append({"type": "pipe", "name": name, "start": [a - 0.1, v0], "heading_deg": 0.0, "z": zc,
                       "sections": sections, "inner_width": inner, "inner_height": inner, "wall": wall,
                       "color": _color(b.rng, P.COLOR_PIPE)})
    line = P.pipe_centerline((a - 0.1, v0), 0.0, [
        P.PipeSection(length_m=s["straight"]) if "straight" in s else
        P.PipeSection(angle_rad=math.radians(s["arc_deg"]), radius_m=s["radius"]) for s in sections])
    b.begin(m)
    m.route.append((a - 1.4, v0, zc))
    m.route.append({"follow": name, "_local": [(float(x), float(y), zc) for x, y in line]})
    ex, ey = line[-1]
    m.route.append((ex + 1.2, ey, zc))
    b.end(m)
    return m


def _nets(b: _Builder) -> Module:
    m = b.hall("nets", 8.0, 13.0)
    hw = m.half_width_m
    n = 1 + int(b.rng.integers(0, 2 + int(b.d > 0.5)))
    m.length_m = max(m.length_m, (n + 1) * 2.8)
    b.begin(m)
    color = _color(b.rng, P.COLOR_NET, 20)
    for k in range(n):
        u = _rounded(m.length_m * (k + 1) / (n + 1))
        kind = ("above", "below", "side")[int(b.rng.integers(3))]
        gap = b.u(_lerp(1.6, GAP_MIN_M, b.d), _lerp(2.0, 1.5, b.d))
        net = {"type": "net", "name": b.name("net"), "yaw_deg": 90.0, "color": color}
        if kind == "above" and b.room > gap + 1.2:
            top = _rounded(b.u(0.9, max(1.0, min(2.2, b.room - gap))))
            net.update(center=[u, 0.0], length=_rounded(2 * hw), base_z=0.0, height=top)
            v, z = 0.0, top + 0.5 * gap
        elif kind == "below":
            base = _rounded(max(gap, 1.3))
            net.update(center=[u, 0.0], length=_rounded(2 * hw), base_z=base, height=_rounded(b.room - base))
            v, z = b.u(-hw + 1.0, hw - 1.0), 0.5 * base
        else:
            side = 1.0 if b.rng.random() < 0.5 else -1.0
            length = 2 * hw - gap
            net.update(center=[u, _rounded(-side * 0.5 * gap)], length=_rounded(length), base_z=0.0,
                       height=_rounded(b.room))
            v, z = side * (hw - 0.5 * gap), b.cruise
        z = max(z, b.clear + 0.1)
        m.elements.append(net)
        m.route += [(u - 1.0, v, z), (u + 1.0, v, z)]
    b.end(m)
    return m


def _pillars(b: _Builder) -> Module:
    m = b.hall("pillars", 7.0, 12.0)
    b.zigzag(m, 2.0)
    n = int(m.length_m * 2 * m.half_width_m * _lerp(0.05, 0.14, b.d)) + 2
    color = _color(b.rng, P.COLOR_CYLINDER)
    def pillar() -> dict[str, Any]:
        r = b.u(0.15, 0.5)
        return {"type": "cylinder", "name": b.name("pillar"), "center": [
            _rounded(b.u(0.5, m.length_m - 0.5)), _rounded(b.u(-m.half_width_m + r, m.half_width_m - r)),
            _rounded(0.5 * b.room)], "radius": _rounded(r), "height": _rounded(b.room), "color": color}
    for _ in range(n):
        b.place(m, pillar)
    return m


def _half_walls(b: _Builder) -> Module:
    m = b.hall("half_walls", 8.0, 12.0)
    hw = m.half_width_m
    n = 2 + int(b.rng.integers(0, 2 + int(b.d > 0.5)))
    m.length_m = max(m.length_m, (n + 1) * 2.4)
    side = 1.0 if b.rng.random() < 0.5 else -1.0
    b.begin(m)
    color = _color(b.rng, P.COLOR_WALL)
    for k in range(n):
        u = _rounded(m.length_m * (k + 1) / (n + 1))
        if b.rng.random() < 0.25:  # a low wall across: fly over it
            h = _rounded(b.u(0.6, min(1.4, b.room - 1.6)))
            m.elements.append({"type": "wall", "name": b.name("low_wall"), "center": [u, 0.0],
                               "length": _rounded(2 * hw), "yaw_deg": 90.0, "height": h, "color": color})
            z = max(b.cruise, h + 0.75)
            m.route += [(u - 0.9, 0.0, z), (u + 0.9, 0.0, z)]
            continue
        gap = b.u(_lerp(2.0, 1.3, b.d), _lerp(2.6, 1.8, b.d))
        length = 2 * hw - gap
        m.elements.append({"type": "wall", "name": b.name("half_wall"), "center": [u, _rounded(-side * 0.5 * gap)],
                           "length": _rounded(length), "yaw_deg": 90.0, "height": _rounded(b.room), "color": color})
        v = side * (hw - 0.5 * gap)
        m.route += [(u - 0.6, v, b.cruise), (u + 0.6, v, b.cruise)]
        side = -side
    b.end(m)
    return m


def _crates(b: _Builder) -> Module:
    m = b.hall("crates", 7.0, 11.0)
    b.zigzag(m, 2.5, z_jitter=0.3)
    n = int(m.length_m * 2 * m.half_width_m * _lerp(0.04, 0.10, b.d)) + 2
    def crate() -> dict[str, Any]:
        s = b.u(0.5, 1.2)
        h = s * int(b.rng.integers(1, 4))
        return {"type": "box", "name": b.name("crate"), "center": [
            _rounded(b.u(0.6, m.length_m - 0.6)), _rounded(b.u(-m.half_width_m + s, m.half_width_m - s)),
            _rounded(0.5 * h)], "size": [_rounded(s), _rounded(b.u(0.5, 1.2)), _rounded(h)],
            "yaw_deg": _rounded(b.u(0, 90)), "color": list(_PALETTE[int(b.rng.integers(len(_PALETTE)))])}
    for _ in range(n):
        b.place(m, crate)
    return m


def _movers(b: _Builder) -> Module:
    """Moving walls sliding across the hall and nets rising and falling (paper §4.1, the dynamic course).

    As in the paper's dynamic course, a moving wall covers half the hall and slides over the other
    half, and a net rises high enough to leave a gap below it: the drone waits for its moment.
    """
    m = Module("movers", b.u(8.0, 12.0), b.u(3.0, 4.5))
    hw = m.half_width_m
    n = 1 + int(b.d > 0.6)
    b.begin(m)
    for k in range(n):
        u = _rounded(m.length_m * (k + 1) / (n + 1))
        name = b.name("moving")
        net_h = 1.0
        net_top = b.room - 0.15 - net_h
        if b.rng.random() < 0.5 or net_top < 2.4:  # a wall over half the hall, sliding across it
            length, travel = hw, 0.5 * hw
            side = 1.0 if b.rng.random() < 0.5 else -1.0
            m.elements.append({"type": "wall", "name": name, "center": [u, 0.0], "length": _rounded(length),
                               "yaw_deg": 90.0, "height": _rounded(b.room - 0.05), "color": _color(b.rng, (120, 140, 175))})
            m.movers.append({"name": name, "elements": [name], "axis": (0.0, 1.0, 0.0),
                             "limits": [_rounded(-travel), _rounded(travel)], "step": 0.5,
                             "s0": _rounded(-side * travel)})
            v = side * 0.5 * hw
            m.route += [(u - 1.0, v, b.cruise), (u + 1.0, v, b.cruise)]
        else:  # a net across the whole hall, rising and falling; at s0 it is up, the route passes under it
            m.elements.append({"type": "net", "name": name, "center": [u, 0.0], "length": _rounded(2 * hw),
                               "yaw_deg": 90.0, "base_z": 0.0, "height": net_h, "color": _color(b.rng, (70, 30, 30), 20)})
            m.movers.append({"name": name, "elements": [name], "axis": (0.0, 0.0, 1.0),
                             "limits": [0.0, _rounded(net_top)], "step": 0.2, "s0": _rounded(net_top)})
            z = 1.4
            m.route += [(u - 1.0, 0.0, z), (u + 1.0, 0.0, z)]
    b.end(m)
    return m


def _corridor(b: _Builder) -> Module:
    """A corridor with a ceiling and doors into dead-end side rooms."""
    cw = b.u(1.1, 1.5)
    depth = b.u(2.5, 4.0)
    length = b.u(9.0, 15.0)
    hw = cw + WALL_T_M + depth
    ceil = _rounded(min(b.u(2.6, 3.2), b.room))
    m = Module("corridor", length, hw, entry_half_m=cw, exit_half_m=cw, entry_clear_m=ceil, exit_clear_m=ceil)
    z = min(b.cruise, ceil - b.clear - 0.45)
    m.route += [(0.0, 0.0, z), (length, 0.0, z)]
    n_rooms = max(1, int(length // b.u(3.0, 4.5)))
    room_len = length / n_rooms
    for side in (1.0, -1.0):
        wins = []
        for k in range(n_rooms):
            if b.rng.random() < 0.8:
                off = (k + 0.5) * room_len - 0.5 * length + b.u(-0.3, 0.3) * room_len
                wins.append({"offset": _rounded(off), "width": _rounded(b.u(1.0, 1.3)), "z_bottom": 0.0,
                             "z_top": _rounded(min(2.2, ceil - 0.1))})
        m.elements.append({"type": "window_wall", "name": b.name("corridor_wall"),
                           "center": [_rounded(0.5 * length), _rounded(side * (cw + 0.5 * WALL_T_M))],
                           "length": _rounded(length), "height": _rounded(b.room), "windows": wins,
                           "color": b.wall_color})
        for k in range(1, n_rooms):
            m.elements.append({"type": "wall", "name": b.name("room_wall"),
                               "center": [_rounded(k * room_len), _rounded(side * (cw + WALL_T_M + 0.5 * depth))],
                               "length": _rounded(depth), "yaw_deg": 90.0, "height": _rounded(b.room),
                               "color": b.wall_color})
        for k in range(n_rooms):  # furniture in the rooms
            if b.rng.random() < 0.6:
                s = b.u(0.6, 1.4)
                m.elements.append({"type": "box", "name": b.name("furniture"), "center": [
                    _rounded((k + 0.5) * room_len), _rounded(side * (hw - 0.5 * s - 0.1)), _rounded(0.4)],
                    "size": [_rounded(s), _rounded(s * 0.6), 0.8], "color": [140, 100, 60]})
    m.elements.append({"type": "ceiling", "name": b.name("ceiling"), "lo": [0.0, _rounded(-hw)],
                       "hi": [_rounded(length), _rounded(hw)], "z": ceil})
    return m


# --------------------------------------------------------------------------- topology modules

def _corner(b: _Builder, hw: float, turn: int) -> Module:
    """A square cell; the exit is its left (turn=+1) or right (-1) side."""
    m = Module("turn", 2 * hw, hw, side_walls=False, turn=turn, exit_half_m=hw)
    m.route += [(0.0, 0.0, b.cruise), (hw, 0.0, b.cruise), (hw, turn * hw, b.cruise)]
    # The outer wall (opposite the exit) and the far end wall; the exit side is open.
    m.elements.append({"type": "wall", "name": b.name("turn_wall"), "center": [_rounded(hw), _rounded(-turn * (hw + 0.1))],
                       "length": _rounded(2 * hw + 2 * WALL_T_M), "height": _rounded(b.room), "color": b.wall_color})
    m.elements.append({"type": "wall", "name": b.name("turn_wall"), "center": [_rounded(2 * hw + 0.1), 0.0],
                       "length": _rounded(2 * hw + 2 * WALL_T_M), "yaw_deg": 90.0, "height": _rounded(b.room),
                       "color": b.wall_color})
    return m


def _stairs(b: _Builder, up: bool) -> Module:
    """A stair hall between two storeys: lower floor, solid steps, and a slab with a stairwell over them."""
    hw = b.u(1.3, 2.0)
    steps = int(b.rng.integers(12, 19))
    run = STOREY_M / b.u(0.45, 0.75)  # slope: the drone climbs at most 0.3 m per 0.6 m step
    tread = run / steps
    a, landing = b.u(2.0, 3.0), b.u(2.5, 3.5)
    length = a + run + landing
    dz = STOREY_M if up else -STOREY_M
    # The lower storey's opening is under the slab (3.5 m of room); the upper one is open to the top.
    m = Module("stairs_up" if up else "stairs_down", length, hw, dz_m=dz, z_low_m=0.0 if up else -STOREY_M,
               entry_clear_m=STOREY_M - 0.2 if up else None, exit_clear_m=None if up else STOREY_M - 0.2)
    lo = 0.0 if up else -STOREY_M  # the lower storey's floor, relative to the entry level
    # Ascent along +u (up) from u = a, or along -u (down) from u = length - a.
    start_u, yaw = (a, 0.0) if up else (length - a, 180.0)
    m.elements.append({"type": "stairs", "name": b.name("stairs"), "start": [_rounded(start_u), 0.0],
                       "yaw_deg": yaw, "z_from": _rounded(lo), "z_to": _rounded(lo + STOREY_M), "steps": steps,
                       "tread": _rounded(tread), "width": _rounded(2 * hw), "color": _color(b.rng, P.COLOR_STAIRS)})
    well_lo, well_hi = (a, a + run) if up else (length - a - run, length - a)
    m.elements.append({"type": "slab", "name": b.name("slab"), "lo": [0.0, _rounded(-hw)],
                       "hi": [_rounded(length), _rounded(hw)], "z_bottom": _rounded(lo + STOREY_M - 0.2),
                       "z_top": _rounded(lo + STOREY_M),
                       "openings": [{"lo": [_rounded(well_lo), _rounded(-hw)], "hi": [_rounded(well_hi), _rounded(hw)]}]})
    c = b.cruise
    if up:
        m.route += [(0.0, 0.0, c), (a - 0.3, 0.0, c), (a + run + 0.5, 0.0, STOREY_M + c), (length, 0.0, STOREY_M + c)]
    else:
        m.route += [(0.0, 0.0, c), (length - a - run - 0.5, 0.0, c), (length - a + 0.3, 0.0, c - STOREY_M),
                    (length, 0.0, c - STOREY_M)]
    return m


OBSTACLE_BUILDERS: dict[str, Callable[[_Builder], Module]] = {
    "trees": _trees, "windows": _windows, "pipe": _pipe, "nets": _nets, "pillars": _pillars,
    "half_walls": _half_walls, "crates": _crates, "movers": _movers, "corridor": _corridor,
}


# --------------------------------------------------------------------------- placing modules

_HEADINGS = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))


class _Pose:
    """Turtle pose: origin (x, y), heading index (0..3 for 0/90/180/270 deg) and floor level z."""

    def __init__(self, x: float, y: float, h: int, z: float):
        self.x, self.y, self.h, self.z = x, y, h % 4, z

    def to_world(self, u: float, v: float) -> tuple[float, float]:
        c, s = _HEADINGS[self.h]
        return self.x + c * u - s * v, self.y + s * u + c * v

    def rect(self, u0: float, v0: float, u1: float, v1: float) -> tuple[list[float], list[float]]:
        a, b_ = self.to_world(u0, v0), self.to_world(u1, v1)
        return [min(a[0], b_[0]), min(a[1], b_[1])], [max(a[0], b_[0]), max(a[1], b_[1])]


def _transform_element(el: dict[str, Any], pose: _Pose) -> dict[str, Any]:
    """Local element dict → world element dict (rotation by a multiple of 90 deg, shift, level)."""
    out = dict(el)
    yaw = 90.0 * pose.h
    z = pose.z
    kind = el["type"]
    if kind in ("box", "cylinder"):
        x, y = pose.to_world(el["center"][0], el["center"][1])
        out["center"] = [_rounded(x), _rounded(y), _rounded(el["center"][2] + z)]
        if kind == "box":
            out["yaw_deg"] = _rounded((el.get("yaw_deg", 0.0) + yaw) % 360.0)
    elif kind in ("wall", "window_wall", "net"):
        x, y = pose.to_world(*el["center"])
        out["center"] = [_rounded(x), _rounded(y)]
        out["yaw_deg"] = _rounded((el.get("yaw_deg", 0.0) + yaw) % 360.0)
        out["base_z"] = _rounded(el.get("base_z", 0.0) + z)
        if kind == "window_wall":
            out["windows"] = [{**w, "z_bottom": _rounded(w["z_bottom"] + z), "z_top": _rounded(w["z_top"] + z)}
                              for w in el["windows"]]
    elif kind == "pipe":
        x, y = pose.to_world(*el["start"])
        out["start"] = [_rounded(x), _rounded(y)]
        out["heading_deg"] = _rounded((el.get("heading_deg", 0.0) + yaw) % 360.0)
        out["z"] = _rounded(el["z"] + z)
    elif kind == "stairs":
        x, y = pose.to_world(*el["start"])
        out["start"] = [_rounded(x), _rounded(y)]
        out["yaw_deg"] = _rounded((el.get("yaw_deg", 0.0) + yaw) % 360.0)
        out["z_from"], out["z_to"] = _rounded(el["z_from"] + z), _rounded(el["z_to"] + z)
    elif kind == "tree":
        x, y = pose.to_world(*el["base"])
        out["base"] = [_rounded(x), _rounded(y)]
        out["base_z"] = _rounded(el.get("base_z", 0.0) + z)
    elif kind in ("floor", "ceiling"):
        out["lo"], out["hi"] = (list(map(_rounded, r)) for r in pose.rect(*el["lo"], *el["hi"]))
        out["z"] = _rounded(el["z"] + z)
    elif kind == "slab":
        out["lo"], out["hi"] = (list(map(_rounded, r)) for r in pose.rect(*el["lo"], *el["hi"]))
        out["z_bottom"], out["z_top"] = _rounded(el["z_bottom"] + z), _rounded(el["z_top"] + z)
        out["openings"] = [dict(zip(("lo", "hi"), (list(map(_rounded, r)) for r in pose.rect(*o["lo"], *o["hi"]))))
                           for o in el["openings"]]
    elif kind == "sign":
        x, y = pose.to_world(el["center"][0], el["center"][1])
        out["center"] = [_rounded(x), _rounded(y), _rounded(el["center"][2] + z)]
        out["yaw_deg"] = _rounded((el.get("yaw_deg", 0.0) + yaw) % 360.0)
    else:  # pragma: no cover - every generated type is handled above
        raise AssertionError(kind)
    return out


def _goal_module(b: _Builder) -> Module:
    """The last cell: the red H sign on its closed end wall (paper §3), the goal region in front of it."""
    m = Module("goal", b.u(3.5, 5.0), b.u(1.6, 3.0))
    m.route += [(0.0, 0.0, b.cruise), (m.length_m - 1.3, 0.0, b.cruise)]
    m.elements.append({"type": "sign", "name": "goal_sign",
                       "center": [_rounded(m.length_m - WALL_T_M - 0.05), 0.0, _rounded(b.cruise)],
                       "width": 1.2, "height": 1.0, "thickness": 0.1})
    return m


def _top(b: _Builder, m: Module) -> float:
    """Top of the module's walls above its entry level, metres."""
    return max(0.0, m.dz_m) + b.room


def _face_wall(b: _Builder, m: Module, exit_face: bool, half_m: float, clear_m: float | None) -> dict[str, Any] | None:
    """The wall over one face of ``m`` (local frame) with a centred opening ``2 half_m`` wide, ``clear_m`` high.

    ``half_m = 0`` closes the face (start and goal walls). None when the opening covers the whole face.
    """
    level = m.dz_m if exit_face else 0.0
    top, base = _top(b, m), m.z_low_m
    open_top = min(top, level + (b.room if clear_m is None else clear_m))
    if half_m >= m.half_width_m - 1e-6 and level <= base + 1e-6 and open_top >= top - 1e-6:
        return None
    wins = []
    if half_m > 0:
        wins = [{"offset": 0.0, "width": _rounded(2 * min(half_m, m.half_width_m)), "z_bottom": _rounded(level),
                 "z_top": _rounded(open_top)}]
    if exit_face and m.turn:
        center, yaw = [_rounded(m.half_width_m), _rounded(m.turn * (m.half_width_m - 0.5 * WALL_T_M))], 0.0
    else:
        u = m.length_m - 0.5 * WALL_T_M if exit_face else 0.5 * WALL_T_M
        center, yaw = [_rounded(u), 0.0], 90.0
    return {"type": "window_wall", "name": b.name("face_wall"), "center": center,
            "length": _rounded(2 * m.half_width_m + 2 * WALL_T_M), "yaw_deg": yaw, "height": _rounded(top - base),
            "base_z": _rounded(base), "windows": wins, "color": b.wall_color}


def _frame_elements(b: _Builder, m: Module) -> list[dict[str, Any]]:
    """Floor and side walls of one module (local frame)."""
    top, base, hw, length = _top(b, m), m.z_low_m, m.half_width_m, m.length_m
    out = [{"type": "floor", "name": b.name("floor"), "lo": [-0.2, _rounded(-hw - 0.2)],
            "hi": [_rounded(length + 0.2), _rounded(hw + 0.2)], "z": _rounded(base), "color": b.floor_color}]
    if m.side_walls:
        for side in (1.0, -1.0):
            out.append({"type": "wall", "name": b.name("side_wall"),
                        "center": [_rounded(0.5 * length), _rounded(side * (hw + 0.5 * WALL_T_M))],
                        "length": _rounded(length + 2 * WALL_T_M), "height": _rounded(top - base),
                        "base_z": _rounded(base), "color": b.wall_color})
    return out


def _exit_pose(m: Module, pose: _Pose) -> _Pose:
    if m.turn:
        x, y = pose.to_world(m.half_width_m, m.turn * m.half_width_m)
        return _Pose(x, y, pose.h + m.turn, pose.z + m.dz_m)
    x, y = pose.to_world(m.length_m, 0.0)
    return _Pose(x, y, pose.h, pose.z + m.dz_m)


def _footprint(m: Module, pose: _Pose) -> tuple[list[float], list[float]]:
    """World xy rectangle of the module with its walls."""
    t = WALL_T_M + 0.05
    return pose.rect(-t, -m.half_width_m - t, m.length_m + t, m.half_width_m + t)


def _overlaps(a: tuple[list[float], list[float]], b: tuple[list[float], list[float]]) -> bool:
    return all(a[0][k] < b[1][k] - 1e-6 and b[0][k] < a[1][k] - 1e-6 for k in (0, 1))


def _try_place(mods: list[Module], pose: _Pose, placed: list[tuple[list[float], list[float]]]
               ) -> list[tuple[Module, _Pose]] | None:
    """Poses for ``mods`` chained from ``pose``, or None if one would overlap an earlier module."""
    out: list[tuple[Module, _Pose]] = []
    rects = list(placed)
    for m in mods:
        fp = _footprint(m, pose)
        # The module touches its predecessor across the junction; it may overlap no other.
        if any(_overlaps(fp, r) for r in rects[:-1]):
            return None
        out.append((m, pose))
        rects.append(fp)
        pose = _exit_pose(m, pose)
    return out


def _transform_point(p: Any, pose: _Pose) -> Any:
    if isinstance(p, dict):
        return {"follow": p["follow"]}
    x, y = pose.to_world(p[0], p[1])
    return [_rounded(x), _rounded(y), _rounded(p[2] + pose.z)]


def _transform_mover(mv: dict[str, Any], pose: _Pose) -> dict[str, Any]:
    c, s = _HEADINGS[pose.h]
    ax, ay, az = mv["axis"]
    return {**mv, "axis": [_rounded(c * ax - s * ay), _rounded(s * ax + c * ay), _rounded(az)]}


def _plan(b: _Builder) -> list[tuple[str, str]]:
    """The module sequence: obstacle modules with turns and staircases between them."""
    cfg, rng = b.cfg, b.rng
    vocab = [m for m in cfg.modules if m in OBSTACLE_BUILDERS and (cfg.movers or m != "movers")]
    topo = [m for m in cfg.modules if m in TOPOLOGY_MODULES]
    n = int(round(_lerp(cfg.min_obstacle_modules, cfg.max_obstacle_modules, b.d))) + int(rng.integers(0, 2))
    p_topo = min(0.9, cfg.topology_prob * (0.5 + b.d))
    plan: list[tuple[str, str]] = []
    for k in range(max(1, n)):
        if topo and (k > 0 or not vocab) and rng.random() < p_topo:
            plan.append(("topo", topo[int(rng.integers(len(topo)))]))
        if vocab:
            plan.append(("obstacle", vocab[int(rng.integers(len(vocab)))]))
    return plan


def _modules_for(b: _Builder, what: str, kind: str, prev: Module | None, level: int) -> list[Module]:
    if what == "obstacle":
        return [OBSTACLE_BUILDERS[kind](b)]
    if kind in ("l_turn", "u_turn"):
        same = prev is not None and prev.exit_half_m in (None, prev.half_width_m) and not prev.turn
        hw = prev.half_width_m if same and prev.half_width_m <= 3.0 else b.u(1.6, 2.8)
        turn = 1 if b.rng.random() < 0.5 else -1
        mods = [_corner(b, hw, turn)]
        if kind == "u_turn":
            link = Module("link", b.u(0.8, 2.0), hw)
            link.route += [(0.0, 0.0, b.cruise), (link.length_m, 0.0, b.cruise)]
            mods += [link, _corner(b, hw, turn)]
        return mods
    can_up, can_down = level + 1 < b.cfg.max_storeys, level > 0
    if not (can_up or can_down):
        return []
    return [_stairs(b, can_up and (not can_down or b.rng.random() < 0.5))]


def _build_chain(b: _Builder) -> dict[str, Any]:
    pose = _Pose(0.0, 0.0, int(b.rng.integers(4)), 0.0)
    chain: list[tuple[Module, _Pose]] = []
    rects: list[tuple[list[float], list[float]]] = []
    level = 0
    for what, kind in _plan(b) + [("goal", "goal")]:
        prev = chain[-1][0] if chain else None
        mods = [_goal_module(b)] if what == "goal" else _modules_for(b, what, kind, prev, level)
        placed = _try_place(mods, pose, rects) if mods else None
        if placed is None and what == "goal":
            mods = [Module("goal", 2.6, 1.4)]  # boxed in by earlier modules: a short goal cell
            mods[0].route += [(0.0, 0.0, b.cruise), (1.3, 0.0, b.cruise)]
            mods[0].elements.append({"type": "sign", "name": "goal_sign", "center": [2.35, 0.0, _rounded(b.cruise)],
                                     "width": 1.0, "height": 0.8, "thickness": 0.1})
            placed = _try_place(mods, pose, rects)
            if placed is None:
                raise _Retry("no room for the goal")
        if placed is None:
            continue  # this module does not fit here: skip it
        for m, mpose in placed:
            chain.append((m, mpose))
            rects.append(_footprint(m, mpose))
            level += int(np.sign(m.dz_m))
            pose = _exit_pose(m, mpose)
    return _assemble(b, chain)


def _assemble(b: _Builder, chain: list[tuple[Module, _Pose]]) -> dict[str, Any]:
    """Junction walls, floors, route, areas, start, goal and bounds of the placed chain."""
    elements: list[dict[str, Any]] = []
    movers: list[dict[str, Any]] = []
    route: list[Any] = []
    areas: list[dict[str, Any]] = []
    n = len(chain)
    for k, (m, pose) in enumerate(chain):
        local = _frame_elements(b, m) + m.elements
        prev_m = chain[k - 1][0] if k > 0 else None
        next_m = chain[k + 1][0] if k + 1 < n else None
        if prev_m is None:
            local.append(_face_wall(b, m, False, 0.0, None))
        else:
            half = min(prev_m.exit_half_m or prev_m.half_width_m, m.entry_half_m or m.half_width_m)
            clear = min(c for c in (prev_m.exit_clear_m, m.entry_clear_m, b.room) if c is not None)
            local.append(_face_wall(b, m, False, half, clear))
        if next_m is None:
            local.append(_face_wall(b, m, True, 0.0, None))
        else:
            half = min(m.exit_half_m or m.half_width_m, next_m.entry_half_m or next_m.half_width_m)
            clear = min(c for c in (m.exit_clear_m, next_m.entry_clear_m, b.room) if c is not None)
            local.append(_face_wall(b, m, True, half, clear))
        elements += [_transform_element(e, pose) for e in local if e is not None]
        movers += [_transform_mover(mv, pose) for mv in m.movers]
        pts = list(m.route)
        if k == 0:  # the course starts 1 m into the first module, at the start region's centre
            pts[0] = (1.0, 0.0, pts[0][2])
            if len(pts) > 1 and not isinstance(pts[1], dict) and pts[1][0] <= 1.0 + 1e-9:
                pts.pop(1)
        for p in pts:
            q = _transform_point(p, pose)
            if route and not isinstance(q, dict) and not isinstance(route[-1], dict) and \
                    np.allclose(q, route[-1], atol=1e-3):
                continue
            route.append(q)
        lo, hi = pose.rect(0.0, -m.half_width_m, m.length_m, m.half_width_m)
        areas.append({"name": f"area{k + 1}_{m.kind}", "lo": [*map(_rounded, lo), _rounded(pose.z + m.z_low_m)],
                      "hi": [*map(_rounded, hi), _rounded(pose.z + _top(b, m))]})
    first, fpose = chain[0]
    last, lpose = chain[-1]
    c = first.route[0][2]
    s_lo, s_hi = fpose.rect(0.7, -0.3, 1.3, 0.3)
    g_lo, g_hi = lpose.rect(last.length_m - 1.8, -0.7, last.length_m - 0.8, 0.7)
    xy_lo = np.min([a["lo"][:2] for a in areas], axis=0) - 0.5
    xy_hi = np.max([a["hi"][:2] for a in areas], axis=0) + 0.5
    z_lo = min(a["lo"][2] for a in areas)
    z_hi = max(a["hi"][2] for a in areas)
    return {
        "bounds": {"lo": [_rounded(xy_lo[0]), _rounded(xy_lo[1]), _rounded(z_lo)],
                   "hi": [_rounded(xy_hi[0]), _rounded(xy_hi[1]), _rounded(z_hi)]},
        "elements": elements,
        "movers": [{**mv, "axis": list(mv["axis"])} for mv in movers],
        "areas": areas,
        "start": {"lo": [*map(_rounded, s_lo), _rounded(c - 0.3)], "hi": [*map(_rounded, s_hi), _rounded(c + 0.3)],
                  "yaw_deg": float(90 * fpose.h)},
        "goal": {"lo": [*map(_rounded, g_lo), _rounded(lpose.z + b.cruise - 0.6)],
                 "hi": [*map(_rounded, g_hi), _rounded(lpose.z + b.cruise + 0.6)]},
        "route": route,
    }


class _Retry(Exception):
    """This draw could not be completed; the generator redraws with the next sub-seed."""


MAX_DRAWS = 20
"""Draws per seed before giving up (each draw that fails validation is redrawn with the next sub-seed)."""


def _checked(seed: Any, difficulty: Any, config: ProcgenConfig | None) -> ProcgenConfig:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ProcgenError(f"seed must be a non-negative integer, got {seed!r}")
    if isinstance(difficulty, bool) or not isinstance(difficulty, (int, float, np.floating)) \
            or not math.isfinite(difficulty) or not 0.0 <= difficulty <= 1.0:
        raise ProcgenError(f"difficulty must be a number in [0, 1], got {difficulty!r}")
    cfg = config or ProcgenConfig()
    unknown = [m for m in cfg.modules if m not in ALL_MODULES]
    if unknown:
        raise ProcgenError(f"unknown modules {unknown} (known: {', '.join(ALL_MODULES)})")
    if not any(m in OBSTACLE_BUILDERS for m in cfg.modules) and not cfg.modules:
        raise ProcgenError("modules must name at least one module")
    if not 1 <= cfg.max_storeys <= 4:
        raise ProcgenError(f"max_storeys must be in 1..4, got {cfg.max_storeys}")
    if not 0 <= cfg.min_obstacle_modules <= cfg.max_obstacle_modules <= 20:
        raise ProcgenError("need 0 <= min_obstacle_modules <= max_obstacle_modules <= 20, got "
                           f"{cfg.min_obstacle_modules}, {cfg.max_obstacle_modules}")
    if not 0.33 <= cfg.clearance_m <= 1.0:
        raise ProcgenError(f"clearance_m must be in [0.33, 1.0] (the drone radius is 0.33 m), got {cfg.clearance_m}")
    from dataclasses import replace
    return replace(cfg, difficulty=float(difficulty))


def generate_course_dict(seed: int, difficulty: float = 0.5, config: ProcgenConfig | None = None,
                         name: str | None = None) -> dict[str, Any]:
    """The validated course document (YAML course format) for ``seed``; see :func:`generate_course`."""
    doc, _ = _generate(seed, difficulty, config, name)
    return doc


def generate_course(seed: int, difficulty: float = 0.5, config: ProcgenConfig | None = None,
                    name: str | None = None) -> Course:
    """A new course, deterministic per ``(seed, difficulty, config)``, validated like a YAML course file.

    The route keeps ``config.clearance_m`` (0.45 m) from all geometry (movers at ``s0``). Raises
    :class:`ProcgenError` on bad arguments.
    """
    _, course = _generate(seed, difficulty, config, name)
    return course


def _generate(seed: int, difficulty: float, config: ProcgenConfig | None, name: str | None
              ) -> tuple[dict[str, Any], Course]:
    from .course_yaml import CourseError, course_from_dict
    cfg = _checked(seed, difficulty, config)
    label = name or f"procgen_s{int(seed)}_d{cfg.difficulty:g}"
    last: Exception | None = None
    for draw in range(MAX_DRAWS):
        rng = np.random.default_rng([int(seed), draw, 0x5CA7])
        b = _Builder(rng, cfg, float(rng.uniform(3.4, _lerp(4.5, 3.8, cfg.difficulty))))
        try:
            body = _build_chain(b)
        except _Retry as e:
            last = e
            continue
        doc = {"name": label, "description": f"Generated by scannav.world.procgen: seed {int(seed)}, "
                                             f"difficulty {cfg.difficulty:g}, draw {draw}.", **body}
        if not doc["movers"]:
            del doc["movers"]
        try:
            return doc, course_from_dict(doc, source=f"<procgen seed={int(seed)}>", drone_radius_m=cfg.clearance_m)
        except CourseError as e:  # a draw whose route came too close to something: redraw
            last = e
    raise ProcgenError(f"seed {seed}: no valid course in {MAX_DRAWS} draws (last problem: {last})")
