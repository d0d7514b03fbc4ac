"""A course with its surfaces repainted from a random palette (colour domain randomisation).

Depth says where the obstacles are; colour only says which surface is which. A policy trained on
courses whose walls are always grey-blue, crowns green and floors brown can learn colour as a cue for
"obstacle" or "free", and then fails on a course whose author painted it otherwise: the shipped
navigator flew 70 of 70 episodes of the hand-written examples and the static course, and 31 of 70
with every element given a random colour (reports/notes.md, "Colour randomisation"). The course
format lets any element set ``color`` (docs/course_format.md), so a held-out course may be painted
any way. Training on repainted courses (:class:`scannav.env.procgen_stream.ProcgenEnvConfig`'s
``recolor_prob``) is the sim-to-sim counterpart of the texture randomisation of Tobin et al. 2017 and
of the camera-noise randomisation of paper §6.2.

Only colours change: geometry, names, semantics, movers, regions and the route are shared with the
input course. The goal sign (``TEX_GOAL_H``) keeps its red H on white, since it is what marks the goal
(paper §4.1).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .course import Course
from .geometry import TEX_GOAL_H

RECOLOR_SUFFIX = "_recolor"
"""Appended to a repainted course's name, before the palette seed."""
RECOLOR_TAG = 0xC0102
"""The palette of seed ``k`` is drawn from ``default_rng([k, RECOLOR_TAG])``."""
MAX_PALETTE = 4
"""A repainted course has 1 to this many colours, drawn uniformly: one colour leaves only the shading
to tell surfaces apart, as on a course built of one material."""


def palette_colors(course: Course, seed: int) -> np.ndarray:
    """(N, 3) uint8: the repainted colour of each of ``course``'s primitives for palette ``seed``.

    A palette of 1..:data:`MAX_PALETTE` colours, each uniform in [0, 255]^3, is drawn, and every
    surface group gets one of them at random. A group is the primitives of one element that share a
    colour, so an element stays one colour (a window wall) or keeps its parts apart (a tree's trunk and
    crown). The goal sign keeps its colour. Deterministic in ``seed`` and the course's primitive order."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"recolor: seed must be an integer >= 0, got {seed!r}")
    g = course.geometry
    rng = np.random.default_rng([int(seed), RECOLOR_TAG])
    palette = rng.integers(0, 256, size=(int(rng.integers(1, MAX_PALETTE + 1)), 3))
    names = g.names if g.names else tuple(str(i) for i in range(g.n))
    out = np.array(g.color, dtype=np.uint8, copy=True)
    groups: dict[tuple, int] = {}
    for i in range(g.n):
        if g.texture[i] == TEX_GOAL_H:
            continue
        key = (names[i], *map(int, g.color[i]))
        if key not in groups:  # first seen, first drawn: the draw order follows the primitive order
            groups[key] = int(rng.integers(len(palette)))
        out[i] = palette[groups[key]]
    return out


def recolor_course(course: Course, seed: int, name: str | None = None) -> Course:
    """``course`` with every surface but the goal sign repainted from palette ``seed``
    (:func:`palette_colors`); ``name`` defaults to the course's name + ``_recolor<seed>``."""
    geometry = dataclasses.replace(course.geometry, color=palette_colors(course, seed))
    return dataclasses.replace(course, geometry=geometry,
                               name=name if name is not None else f"{course.name}{RECOLOR_SUFFIX}{int(seed)}")
