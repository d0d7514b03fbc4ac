""""Goals anywhere": a generated course cut to a random section of its route (goal-conditioned navigator).

The paper's SCAN learns to find the H sign at the far end of its course (§3). A goal-conditioned
policy must instead learn to reach a *point*, so these courses put the start and the goal anywhere
reachable: the route is cut to a random section ``[s_a, s_b]`` of at least ``goal_anywhere_min_m``, the
start (region and yaw along the route's tangent) is at ``s_a``, the goal region is a box around the
route point at ``s_b``, the areas are the modules that section passes through (still consecutive route
sections, so the area reward and RSP/CSS work unchanged), and the H sign is removed (the goal is
now known only from the goal observation). The geometry is the whole generated course, unchanged.

Randomness: a generator of its own, ``default_rng([seed, draw, ANYWHERE_TAG])``, so the chain itself
is the very course the same seed gives without this option.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..course import Course
from .modules import _rounded

ANYWHERE_TAG = 0x60A1
"""Mixed into the section generator's seed."""
START_HALF_M = 0.3
"""Half extent of the start region around the route point at ``s_a``, metres (as the generator's start)."""
GOAL_HALF_M = (0.6, 0.6, 0.6)
"""Half extents (x, y, z) of the goal box around the route point at ``s_b``, metres."""
MIN_START_GOAL_M = 2.5
"""Least straight-line distance from the start centre to the goal box's centre, metres (a U-turn's section
may double back: its goal must not be next to its start)."""
AREA_SAMPLE_M = 0.25
"""Route sampling step when finding the areas a section passes through, metres."""


def _in_box(p: np.ndarray, lo: list[float], hi: list[float]) -> bool:
    return bool(np.all(p >= np.asarray(lo) - 1e-9) and np.all(p <= np.asarray(hi) + 1e-9))


def cut_section(doc: dict[str, Any], course: Course, rng: np.random.Generator, min_len_m: float
                ) -> dict[str, Any] | None:
    """The course document ``doc`` (whose validated course is ``course``) cut to a random route section.

    Returns None when the draw is unusable (the start would be too close to the goal); the caller draws
    again. The result still has to pass the course validation (start clearance against the movers).
    """
    route = np.asarray(course.route_m, dtype=np.float64)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(route, axis=0), axis=1))])
    total = float(s[-1])
    length = total if total <= min_len_m else float(rng.uniform(min_len_m, total))
    s_a = float(rng.uniform(0.0, total - length))
    s_b = s_a + length

    def at(x: float) -> np.ndarray:
        return np.array([_rounded(np.interp(x, s, route[:, k])) for k in range(3)])

    p_a, p_b = at(s_a), at(s_b)
    if np.linalg.norm(p_b - p_a) < MIN_START_GOAL_M:
        return None
    inner = [route[k] for k in np.flatnonzero((s > s_a) & (s < s_b))]
    pts = [p_a] + [q for q in inner if np.linalg.norm(q - p_a) > 1e-3 and np.linalg.norm(q - p_b) > 1e-3] + [p_b]
    # Yaw along the route's horizontal tangent at s_a (look a little ahead: a pure climb has none).
    yaw_deg = 0.0
    for ahead in (0.5, 1.0, 2.0, 4.0):
        d = at(min(s_a + ahead, total)) - p_a
        if np.hypot(d[0], d[1]) > 1e-3:
            yaw_deg = math.degrees(math.atan2(d[1], d[0])) % 360.0
            break
    # The areas the section passes through: consecutive modules, in route order.
    samples = [np.array([np.interp(x, s, route[:, k]) for k in range(3)])
               for x in np.append(np.arange(s_a, s_b, AREA_SAMPLE_M), s_b)]
    areas = doc["areas"]
    hit = [next((k for k, a in enumerate(areas) if _in_box(p, a["lo"], a["hi"])), None) for p in samples]
    hit = [k for k in hit if k is not None]
    k_lo, k_hi = (min(hit), max(hit)) if hit else (0, len(areas) - 1)
    b_lo, b_hi = np.asarray(doc["bounds"]["lo"]), np.asarray(doc["bounds"]["hi"])

    def box(c: np.ndarray, half) -> dict[str, list[float]]:
        lo = np.maximum(c - np.asarray(half), b_lo)
        hi = np.minimum(c + np.asarray(half), b_hi)
        return {"lo": [_rounded(v) for v in lo], "hi": [_rounded(v) for v in hi]}

    out = dict(doc)
    out["description"] = (f"{doc['description']} Goals anywhere: the route's section {s_a:.2f}..{s_b:.2f} m "
                          f"of {total:.2f} m, no H sign.")
    out["elements"] = [e for e in doc["elements"] if e["type"] != "sign"]
    out["areas"] = [dict(a) for a in areas[k_lo:k_hi + 1]]
    out["start"] = {**box(p_a, (START_HALF_M,) * 3), "yaw_deg": _rounded(yaw_deg)}
    out["goal"] = box(p_b, GOAL_HALF_M)
    out["route"] = [[float(v) for v in q] for q in pts]
    return out
