"""The building blocks of the generator's modules: the :class:`Module` cell, the :class:`_Builder` that
places elements around a module's route by rejection sampling, and small numeric helpers.

Split from :mod:`scannav.world.procgen.modules` (issue 16): this file is how a module is built,
``modules`` is what each module holds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .. import primitives as P
from ..course import Region
from ..distance import primitive_sdf
from ..geometry import Geometry
from .config import ProcgenConfig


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
    from ..course_yaml import ELEMENT_SPECS, _build, _mapping  # one parser for YAML and generator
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
        self.hall_half_m: float | None = None
        """A one-hall course's shared half width, metres (``ProcgenConfig.hall_prob``); None: each module draws
        its own."""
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

    def width(self, lo_m: float, hi_m: float) -> float:
        """A module's half width: uniform in [lo_m, hi_m], or the one-hall course's shared half width."""
        return self.hall_half_m if self.hall_half_m is not None else self.u(lo_m, hi_m)

    def hall(self, kind: str, lo_len: float, hi_len: float) -> Module:
        hw = self.width(2.0, _lerp(4.5, 3.0, self.d))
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
