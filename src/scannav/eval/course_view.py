"""Top view of a course on its own: areas, obstacles, the route coloured by height, start and goal.

``scannav courses show X.yaml`` writes it, so a generated or hand-written course
can be checked by eye before it is flown. Floors, ceilings and slabs (thin
``SEM_FLOOR``/``SEM_CEILING`` boxes) are left out so that they do not hide what
stands on them; stairs are drawn. World frame, metres.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.patches import Circle, Polygon, Rectangle

from ..world.course import Course
from ..world.geometry import KIND_BOX, SEM_CEILING, SEM_FLOOR
from .trajectory_plots import AREA_COLORS, _colored_path, plt, save_figure

_THIN_M = 0.15
"""Floor/ceiling boxes thinner than this (half height, metres) are not drawn."""


def plot_course(course: Course, out_png: str | Path, title: str | None = None) -> Path:
    """Write the course's top view to ``out_png`` (atomically) and return the path."""
    span = np.subtract(course.bounds.hi_m, course.bounds.lo_m)
    scale = 10.0 / max(span[0], span[1], 1.0)
    fig, ax = plt.subplots(figsize=(max(4.0, 1.5 + span[0] * scale), max(3.0, 1.0 + span[1] * scale)))
    for k, area in enumerate(course.areas):
        lo, hi = area.region.lo_m, area.region.hi_m
        ax.add_patch(Rectangle(lo[:2], hi[0] - lo[0], hi[1] - lo[1], color=AREA_COLORS[k % 5], alpha=0.5, lw=0))
        ax.text(lo[0] + 0.1, hi[1] - 0.4, f"{k}: {area.name}", fontsize=6, color="#555")
    g = course.geometry
    for i in np.argsort(g.center_m[:, 2] + g.half_m[:, 2]):
        if g.semantic[i] in (SEM_FLOOR, SEM_CEILING) and g.half_m[i, 2] < _THIN_M:
            continue
        c, col = g.center_m[i], g.color[i] / 255.0
        if g.kind[i] == KIND_BOX:
            hx, hy = g.half_m[i, :2]
            cy, sy = np.cos(g.yaw_rad[i]), np.sin(g.yaw_rad[i])
            corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
            ax.add_patch(Polygon(corners @ np.array([[cy, sy], [-sy, cy]]) + c[:2], closed=True, color=col,
                                 ec="k" if g.mover[i] >= 0 else None, lw=0.4))
        else:
            ax.add_patch(Circle(c[:2], g.half_m[i, 0], color=col, alpha=0.8))
    lo, hi = course.goal.region.lo_m, course.goal.region.hi_m
    ax.add_patch(Rectangle(lo[:2], hi[0] - lo[0], hi[1] - lo[1], fill=False, ec="#d00", lw=1.2))
    r = course.route_m
    lc = _colored_path(ax, r[:, :2], r[:, 2], "plasma", lw=1.5)
    fig.colorbar(lc, ax=ax, label="route z [m]", fraction=0.03)
    s = course.start.region.center_m
    ax.plot(s[0], s[1], "go", ms=5)
    ax.arrow(s[0], s[1], 0.8 * np.cos(course.start.yaw_rad), 0.8 * np.sin(course.start.yaw_rad), color="g",
             width=0.05)
    b_lo, b_hi = course.bounds.lo_m, course.bounds.hi_m
    ax.set_xlim(b_lo[0], b_hi[0])
    ax.set_ylim(b_lo[1], b_hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or f"{course.name}: {len(course.areas)} areas, {g.n} primitives, "
                          f"{len(course.movers)} movers", fontsize=8)
    return save_figure(fig, out_png)
