"""Top view of a course on its own: areas, obstacles, the route coloured by height, start and goal.

``scannav courses show X.yaml`` writes it, so a generated or hand-written course
can be checked by eye before it is flown. Floors, ceilings and slabs (thin
``SEM_FLOOR``/``SEM_CEILING`` boxes) are left out so that they do not hide what
stands on them; stairs are drawn. World frame, metres.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..world.course import Course
from .trajectory_plots import _colored_path, draw_course_top, plt, save_figure


def plot_course(course: Course, out_png: str | Path, title: str | None = None) -> Path:
    """Write the course's top view to ``out_png`` (atomically) and return the path."""
    span = np.subtract(course.bounds.hi_m, course.bounds.lo_m)
    scale = 10.0 / max(span[0], span[1], 1.0)
    fig, ax = plt.subplots(figsize=(max(4.0, 1.5 + span[0] * scale), max(3.0, 1.0 + span[1] * scale)))
    draw_course_top(ax, course, hide_floors=True)
    r = course.route_m
    lc = _colored_path(ax, r[:, :2], r[:, 2], "plasma", lw=1.5)
    fig.colorbar(lc, ax=ax, label="route z [m]", fraction=0.03)
    s = course.start.region.center_m
    ax.plot(s[0], s[1], "go", ms=5)
    ax.arrow(s[0], s[1], 0.8 * np.cos(course.start.yaw_rad), 0.8 * np.sin(course.start.yaw_rad), color="g",
             width=0.05)
    ax.set_title(title or f"{course.name}: {len(course.areas)} areas, {course.geometry.n} primitives, "
                          f"{len(course.movers)} movers", fontsize=8)
    return save_figure(fig, out_png)
