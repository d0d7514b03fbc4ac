"""Generator settings, names and the shared dimensions of :mod:`scannav.world.procgen`."""

from __future__ import annotations

import math
from dataclasses import dataclass

GAP_MIN_M = 1.2
"""Narrowest window, net gap and pipe at difficulty 1, metres: 0.6 m from the route to each side, above
the onboard detector's 0.45 m collision threshold (paper §3) plus the drone's tracking error."""
WALL_T_M = 0.2
"""Thickness of the generated walls, metres."""
HALL_HALF_M = (3.5, 4.5)
"""Range of a one-hall course's half width, metres (the paper's courses: a 9 m hall, half width 4.5 m)."""
STOREY_M = 3.7
"""Floor-to-floor height between storeys: 3.5 m of room plus a 0.2 m slab, metres."""

OBSTACLE_MODULES = ("trees", "windows", "pipe", "nets", "pillars", "half_walls", "crates", "movers", "corridor")
"""Straight obstacle modules the generator draws from (``ProcgenConfig.modules``)."""
TOPOLOGY_MODULES = ("l_turn", "u_turn", "stairs")
"""Modules that change the heading or the storey."""
ALL_MODULES = OBSTACLE_MODULES + TOPOLOGY_MODULES
TOPOLOGY_CHAIN_PROB = 0.3
"""Chance that a turn or staircase is followed straight away by another (a landing with a U-turn)."""
"""Every module name ``ProcgenConfig.modules`` accepts."""


DOOR_TOP_M = (2.0, 2.4)
"""Range of a door's height (``ProcgenConfig.door_prob``), metres: lower than the generated rooms (3.4 m and
up), higher than the drone needs (0.6 m from the route to the floor and to the lintel)."""

CORRIDOR_DOOR_MAX_M = 1.8
"""Widest door across a corridor (``ProcgenConfig.door_prob``), metres; the narrowest is ``GAP_MIN_M``."""


TOPOLOGY_PROB_CAP = 0.9
"""Most chance of a topology module before an obstacle module, whatever ``topology_prob`` and difficulty."""


class ProcgenError(ValueError):
    """Bad generator arguments."""


def check_probability(value: object, what: str) -> None:
    """Raise :class:`ProcgenError` naming ``what`` unless ``value`` is a probability, a number in [0, 1]
    (``ProcgenConfig.hall_prob``, ``door_prob``, ``topology_prob``; checked by the generator and, before any run folder exists, by the env config)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and 0 <= value <= 1):
        raise ProcgenError(f"{what} must be a number in [0, 1], got {value!r}")


def obstacle_vocabulary(cfg: "ProcgenConfig") -> list[str]:
    """The obstacle names of ``cfg.modules`` the chain draws from, in order and with repeats (``movers`` dropped
    when ``cfg.movers`` is off); used by the layout and by :func:`check_modules`."""
    return [m for m in cfg.modules if m in OBSTACLE_MODULES and (cfg.movers or m != "movers")]


def check_modules(cfg: "ProcgenConfig", what: str) -> None:
    """Raise :class:`ProcgenError` naming ``what`` unless ``cfg.modules`` is a tuple of names from ``ALL_MODULES``
    that leaves the generator something to build: at least one module, not only ``movers`` when ``cfg.movers`` is
    off, and an obstacle module when ``cfg.hall_prob`` > 0 (a one-hall course has no turns or staircases).
    Checked by the generator and, before any run folder exists, by the env config."""
    modules = cfg.modules
    if not isinstance(modules, tuple) or not all(isinstance(m, str) for m in modules):
        raise ProcgenError(f"{what} must be a tuple of module names, got {modules!r}")
    unknown = sorted({m for m in modules if m not in ALL_MODULES})
    if unknown:
        raise ProcgenError(f"{what}: unknown modules {unknown} (known: {', '.join(ALL_MODULES)})")
    obstacles = obstacle_vocabulary(cfg)
    if not obstacles and not any(m in TOPOLOGY_MODULES for m in modules):
        raise ProcgenError(f"{what} must name at least one module"
                           + (" other than movers, since movers are off" if modules else "") + f", got {modules!r}")
    if not obstacles and isinstance(cfg.hall_prob, (int, float)) and cfg.hall_prob > 0:
        raise ProcgenError(f"{what} names no obstacle module, so the one-hall courses of hall_prob "
                           f"{cfg.hall_prob} would be empty, got {modules!r}")


def parse_modules(text: str) -> tuple[str, ...]:
    """Module names from a comma-separated list (``scannav courses generate --modules``, ``scannav train
    --modules``): ``"trees,movers,movers"`` -> ``("trees", "movers", "movers")``; spaces around names are dropped.
    A name given twice is drawn twice as often. Raises :class:`ProcgenError` for an empty name."""
    names = tuple(n.strip() for n in text.split(","))
    if any(not n for n in names):
        raise ProcgenError(f"--modules must be a comma-separated list of module names, got {text!r}")
    return names


@dataclass(frozen=True)
class ProcgenConfig:
    """Generator settings; ``difficulty`` scales module count, obstacle density and gap tightness."""

    difficulty: float = 0.5
    """In [0, 1]: 0 = few sparse modules with wide gaps, 1 = many dense modules with tight gaps."""
    modules: tuple[str, ...] = ALL_MODULES
    """Module vocabulary to draw from (names from ``ALL_MODULES``). Each obstacle module of a chain is drawn
    uniformly from the obstacle names in this tuple, and each turn or staircase from its topology names, so a
    name given twice is drawn twice as often: ``("trees", "movers", "movers")`` makes two thirds of the
    obstacle modules movers. Without topology names a chain runs straight on one storey."""
    min_obstacle_modules: int = 2
    """Obstacle modules at difficulty 0."""
    max_obstacle_modules: int = 7
    """Obstacle modules at difficulty 1."""
    clearance_m: float = 0.45
    """Least distance from the route to any geometry (the drone's 0.33 m sphere plus margin), metres."""
    max_storeys: int = 2
    """Storeys a course may span (stairs up/down move between them)."""
    topology_prob: float = 0.35
    """In [0, 1]: chance, before each obstacle module after the first, of an L-turn, a U-turn or a staircase,
    scaled by (0.5 + difficulty) and capped at ``TOPOLOGY_PROB_CAP``."""
    movers: bool = True
    """Whether moving walls and rising/falling nets may appear."""
    goal_anywhere: bool = False
    """"Goals anywhere" (goal-conditioned navigator, beyond the paper): cut the generated route to a random
    section of at least ``goal_anywhere_min_m``, start at its beginning, put the goal region around its end,
    keep the areas it passes through, and drop the H sign (:mod:`scannav.world.procgen.anywhere`)."""
    hall_prob: float = 0.0
    """Chance that a course is laid out as one hall, as the paper's static and dynamic courses (§4.1, Figures
    5-8): every module shares one half width (``HALL_HALF_M``), so the junctions between them are open and
    the areas follow each other down a single hall to the H; no turns, staircases or corridors. 0 (the
    default) draws nothing for it, so every seed gives the course it gave before the option existed."""
    door_prob: float = 0.0
    """Chance that the opening the route takes through a window wall is a door instead: it reaches the floor
    (``z_bottom`` 0) and is ``DOOR_TOP_M`` high, as a doorway between two rooms of a building, and the route
    passes it at the cruise height clipped to 0.6 m from its floor and its lintel; with the same chance a
    corridor gets a wall across it with such a door on its route. Beyond the paper's
    element set, whose windows all have a sill; the corridor's side doors lead into dead-end rooms, so
    without this option every doorway a generated course shows is one not to take. 0 (the default) draws
    nothing for it, so every seed gives the course it gave before the option existed."""
    goal_anywhere_min_m: float = 6.0
    """Shortest route section of a goals-anywhere course, metres (the whole route if that is shorter)."""
