"""Trajectory figures (paper §4.3, Figures 11-16): the top-view map and the XY, XZ, YZ planes.

Every function writes a PNG atomically (temp file, then rename) and returns its path.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.patches import Circle, Polygon, Rectangle  # noqa: E402

from ..world.course import Course  # noqa: E402
from ..world.geometry import KIND_BOX, SEM_CEILING, SEM_FLOOR  # noqa: E402

AREA_COLORS = ["#ffe9b3", "#cfe8ff", "#d9f7cf", "#f5d3f5", "#eeeeee"]


def save_figure(fig, out_png: str | Path, dpi: int = 120) -> Path:
    """Save ``fig`` to ``out_png`` atomically and close it."""
    out = Path(out_png)
    if not out.parent.is_dir():
        plt.close(fig)
        raise ValueError(f"output folder does not exist: {out.parent}")
    fd, tmp = tempfile.mkstemp(suffix=".png", dir=out.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight")
        os.replace(tmp, out)
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


def draw_course_top(ax, course: Course, mover_offsets_m: np.ndarray | None = None, hide_floors: bool = False) -> None:
    """Areas, goal and obstacle footprints of ``course`` on a matplotlib axis (x right, y up).

    ``hide_floors`` leaves out every thin floor, slab and ceiling box (half height < 0.15 m), not only the
    big ones, so that the rooms of a multi-storey course do not hide what stands in them."""
    for k, area in enumerate(course.areas):
        lo, hi = area.region.lo_m, area.region.hi_m
        ax.add_patch(Rectangle(lo[:2], hi[0] - lo[0], hi[1] - lo[1], color=AREA_COLORS[k % 5], alpha=0.6, lw=0))
        ax.text(lo[0] + 0.2, hi[1] - 0.5, area.name, fontsize=7, color="#555")
    lo, hi = course.goal.region.lo_m, course.goal.region.hi_m
    ax.add_patch(Rectangle(lo[:2], hi[0] - lo[0], hi[1] - lo[1], color="#ff9a9a", alpha=0.7, lw=0))
    ax.text(lo[0], hi[1] + 0.1, "goal", fontsize=7, color="#a00")
    g = course.geometry
    order = np.argsort(g.center_m[:, 2] + g.half_m[:, 2])
    for i in order:
        if g.semantic[i] in (SEM_FLOOR, SEM_CEILING) and (
                (g.half_m[i, 2] < 0.5 and g.half_m[i, :2].min() > 3) or (hide_floors and g.half_m[i, 2] < 0.15)):
            continue  # big floor / ceiling slabs would hide everything
        c = g.center_m[i].copy()
        if g.mover[i] >= 0 and mover_offsets_m is not None:
            c += mover_offsets_m[g.mover[i]]
        col = g.color[i] / 255.0
        if g.kind[i] == KIND_BOX:
            hx, hy = g.half_m[i, :2]
            cy, sy = np.cos(g.yaw_rad[i]), np.sin(g.yaw_rad[i])
            corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
            rot = corners @ np.array([[cy, sy], [-sy, cy]]) + c[:2]
            ax.add_patch(Polygon(rot, closed=True, color=col, ec="k" if g.mover[i] >= 0 else None, lw=0.3))
        else:
            ax.add_patch(Circle(c[:2], g.half_m[i, 0], color=col))
    b_lo, b_hi = course.bounds.lo_m, course.bounds.hi_m
    ax.set_xlim(b_lo[0], b_hi[0])
    ax.set_ylim(b_lo[1], b_hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def _colored_path(ax, xy: np.ndarray, c: np.ndarray, cmap: str, lw: float = 2.0):
    seg = np.stack([xy[:-1], xy[1:]], axis=1)
    lc = LineCollection(seg, cmap=cmap, linewidths=lw)
    lc.set_array(c[:-1])
    ax.add_collection(lc)
    return lc


def plot_top_view(course: Course, paths: list[tuple[str, np.ndarray]], out_png: str | Path,
                  color_by: str = "time", title: str | None = None) -> Path:
    """Top-view map with one or more flown paths (each (T, 3) world metres), coloured by time or altitude."""
    if color_by not in ("time", "altitude"):
        raise ValueError(f"color_by must be 'time' or 'altitude', got {color_by!r}")
    span = np.subtract(course.bounds.hi_m, course.bounds.lo_m)
    fig, axes = plt.subplots(len(paths), 1, figsize=(min(14, 2 + span[0] * 0.3), (1 + span[1] * 0.3) * len(paths)),
                             squeeze=False)
    for ax, (label, path) in zip(axes[:, 0], paths):
        draw_course_top(ax, course)
        path = np.asarray(path, dtype=np.float64)
        if len(path) >= 2:
            c = np.arange(len(path), dtype=float) if color_by == "time" else path[:, 2]
            lc = _colored_path(ax, path[:, :2], c, "viridis" if color_by == "time" else "plasma")
            fig.colorbar(lc, ax=ax, label="step" if color_by == "time" else "z [m]", fraction=0.02)
        ax.plot(*path[0, :2], "go", ms=5)
        ax.plot(*path[-1, :2], "rx", ms=6)
        ax.set_title(label, fontsize=9)
    if title:
        fig.suptitle(title)
    return save_figure(fig, out_png)


def plot_planes(course: Course, paths: list[tuple[str, np.ndarray]], out_png: str | Path) -> Path:
    """XY, XZ and YZ projections of the paths (the paper's plane plots)."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    lo, hi = course.bounds.lo_m, course.bounds.hi_m
    planes = [("XY", 0, 1), ("XZ", 0, 2), ("YZ", 1, 2)]
    for ax, (name, a, b) in zip(axes, planes):
        for label, path in paths:
            path = np.asarray(path)
            ax.plot(path[:, a], path[:, b], lw=1.5, label=label)
        ax.set_xlim(lo[a], hi[a])
        ax.set_ylim(lo[b], hi[b])
        ax.set_xlabel("xyz"[a] + " [m]")
        ax.set_ylabel("xyz"[b] + " [m]")
        ax.set_title(f"{name} plane")
        if name == "XY":
            ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    return save_figure(fig, out_png)
