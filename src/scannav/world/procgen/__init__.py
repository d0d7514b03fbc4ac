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
With ``ProcgenConfig.hall_prob`` a course is laid out as one hall instead, as the
paper's static and dynamic courses: every module shares one width, so no junction
walls stand between them, and no turns, staircases or corridors are drawn.
Course start: the first module's entry; goal: in front of the sign. With
``ProcgenConfig.goal_anywhere`` the course is then cut to a random section of its
route instead, start and goal anywhere reachable and no sign (:mod:`.anywhere`).

The output is a course document in the YAML course format (docs/course_format.md),
validated by the same checks as :func:`~scannav.world.course_yaml.load_course`
with the drone radius raised to the clearance, so ``generate_course`` and the
YAML file written by ``scannav courses generate`` load to the same geometry.

The unknown course is a test, not a template: no module copies its layout.
Randomness comes only from ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..course import Course
from .config import (ALL_MODULES, GAP_MIN_M, HALL_HALF_M, OBSTACLE_MODULES, STOREY_M, TOPOLOGY_MODULES,
                     WALL_T_M, ProcgenConfig, ProcgenError, check_modules, check_probability,
                     parse_modules)
from .anywhere import ANYWHERE_TAG, cut_section
from .layout import _Retry, _build_chain
from .modules import _Builder, _lerp

__all__ = ["ALL_MODULES", "GAP_MIN_M", "HALL_HALF_M", "OBSTACLE_MODULES", "STOREY_M", "TOPOLOGY_MODULES",
           "WALL_T_M", "ProcgenConfig", "ProcgenError", "check_modules", "check_probability", "generate_course",
           "generate_course_dict", "parse_modules", "write_course_yaml"]

ROUTE_SPACING_M = 0.1
"""Route sampling step of the generator's clearance check, metres."""
MAX_DRAWS = 20
"""Draws per seed before giving up (each draw that fails validation is redrawn with the next sub-seed)."""
CUT_TRIES = 8
"""Route sections tried per draw of a goals-anywhere course before the next draw."""


def _checked(seed: Any, difficulty: Any, config: ProcgenConfig | None) -> ProcgenConfig:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ProcgenError(f"seed must be a non-negative integer, got {seed!r}")
    if isinstance(difficulty, bool) or not isinstance(difficulty, (int, float, np.floating)) \
            or not math.isfinite(difficulty) or not 0.0 <= difficulty <= 1.0:
        raise ProcgenError(f"difficulty must be a number in [0, 1], got {difficulty!r}")
    cfg = config or ProcgenConfig()
    if not 1 <= cfg.max_storeys <= 4:
        raise ProcgenError(f"max_storeys must be in 1..4, got {cfg.max_storeys}")
    if not 0 <= cfg.min_obstacle_modules <= cfg.max_obstacle_modules <= 20:
        raise ProcgenError("need 0 <= min_obstacle_modules <= max_obstacle_modules <= 20, got "
                           f"{cfg.min_obstacle_modules}, {cfg.max_obstacle_modules}")
    if not 0.33 <= cfg.clearance_m <= 1.0:
        raise ProcgenError(f"clearance_m must be in [0.33, 1.0] (the drone radius is 0.33 m), got {cfg.clearance_m}")
    check_probability(cfg.hall_prob, "hall_prob")
    check_probability(cfg.door_prob, "door_prob")
    check_probability(cfg.topology_prob, "topology_prob")
    check_modules(cfg, "modules")
    if not (math.isfinite(cfg.goal_anywhere_min_m) and cfg.goal_anywhere_min_m > 0):
        raise ProcgenError(f"goal_anywhere_min_m must be > 0, got {cfg.goal_anywhere_min_m}")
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
    from ..course_yaml import CourseError, course_from_dict
    cfg = _checked(seed, difficulty, config)
    anywhere = "_anywhere" if cfg.goal_anywhere else ""
    last: Exception | None = None
    for draw in range(MAX_DRAWS):
        rng = np.random.default_rng([int(seed), draw, 0x5CA7])
        b = _Builder(rng, cfg, float(rng.uniform(3.4, _lerp(4.5, 3.8, cfg.difficulty))))
        if cfg.hall_prob > 0 and rng.random() < cfg.hall_prob:  # drawn only when asked for: old seeds unchanged
            b.hall_half_m = float(rng.uniform(*HALL_HALF_M))
        try:
            body = _build_chain(b)
        except _Retry as e:
            last = e
            continue
        hall = b.hall_half_m is not None
        label = name or f"procgen_s{int(seed)}_d{cfg.difficulty:g}" + ("_hall" if hall else "") + anywhere
        layout = ", one hall" if hall else ""
        doc = {"name": label, "description": f"Generated by scannav.world.procgen: seed {int(seed)}, "
                                             f"difficulty {cfg.difficulty:g}, draw {draw}{layout}.", **body}
        if not doc["movers"]:
            del doc["movers"]
        check = dict(source=f"<procgen seed={int(seed)}>", drone_radius_m=cfg.clearance_m + 0.5 * ROUTE_SPACING_M,
                     route_spacing_m=ROUTE_SPACING_M)
        try:
            # The route is checked every ROUTE_SPACING_M against clearance + half a step: the signed distance is
            # 1-Lipschitz, so the true clearance is >= clearance_m (5x fewer samples than the loader's 2 cm).
            course = course_from_dict(doc, **check)
        except CourseError as e:  # a draw whose route came too close to something: redraw
            last = e
            continue
        if not cfg.goal_anywhere:
            return doc, course
        cut_rng = np.random.default_rng([int(seed), draw, ANYWHERE_TAG])
        for _ in range(CUT_TRIES):  # a section whose start is too close to a mover's travel: cut another
            cut = cut_section(doc, course, cut_rng, cfg.goal_anywhere_min_m)
            if cut is None:
                continue
            try:
                return cut, course_from_dict(cut, **check)
            except CourseError as e:
                last = e
    raise ProcgenError(f"seed {seed}: no valid course in {MAX_DRAWS} draws (last problem: {last})")


class _PlainDumper(yaml.SafeDumper):
    """Safe YAML without anchors and aliases: shared colour lists are written out in full, for readers."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def write_course_yaml(doc: dict[str, Any], path: str | Path) -> Path:
    """Write a course document (e.g. :func:`generate_course_dict`'s) as a YAML course file, atomically.

    The file loads with :func:`~scannav.world.course_yaml.load_course` to the same geometry. The folder must
    exist; an existing file is replaced only once the new one is completely written.
    """
    out = Path(path)
    if not out.parent.is_dir():
        raise ValueError(f"output folder does not exist: {out.parent}")
    text = ("# Generated by scannav (scannav.world.procgen); the course format is docs/course_format.md.\n"
            + yaml.dump(doc, Dumper=_PlainDumper, sort_keys=False, default_flow_style=None, width=110))
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out
