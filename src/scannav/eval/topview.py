"""Fast numpy top-down raster of a course, the drone and its path (``env.render()``).

The static background (floor, obstacles by height, areas, goal) is rasterised
once; each frame only the movers, the path and the drone are drawn on a copy.
Image rows run along -y (left of the course at the top), columns along +x.
"""

from __future__ import annotations

import numpy as np

from ..world.course import Course
from ..world.geometry import KIND_BOX, SEM_CEILING, SEM_FLOOR

_AREA_TINTS = np.array([[255, 240, 200], [210, 240, 255], [225, 255, 215], [250, 220, 250], [240, 240, 240]])


class TopView:
    """Top-down RGB view of a course at ``px_per_m`` resolution."""

    def __init__(self, course: Course, px_per_m: float = 12.0, max_px: int = 1024):
        lo, hi = np.asarray(course.bounds.lo_m), np.asarray(course.bounds.hi_m)
        span = hi[:2] - lo[:2]
        self.scale = float(min(px_per_m, max_px / max(span)))
        self.lo, self.hi = lo, hi
        self.w = max(int(np.ceil(span[0] * self.scale)), 1)
        self.h = max(int(np.ceil(span[1] * self.scale)), 1)
        self.course = course
        g = course.geometry
        xs = lo[0] + (np.arange(self.w) + 0.5) / self.scale
        ys = hi[1] - (np.arange(self.h) + 0.5) / self.scale
        self._X, self._Y = np.meshgrid(xs, ys)
        img = np.full((self.h, self.w, 3), 235, dtype=np.uint8)
        for k, area in enumerate(course.areas):
            self._fill_rect(img, area.region.lo_m, area.region.hi_m, _AREA_TINTS[k % len(_AREA_TINTS)])
        self._fill_rect(img, course.goal.region.lo_m, course.goal.region.hi_m, np.array([255, 190, 190]))
        # Draw static obstacles lowest first so the tallest shows; floors/ceilings would hide everything.
        self._static = [i for i in np.argsort(g.center_m[:, 2] + g.half_m[:, 2])
                        if g.mover[i] < 0 and g.semantic[i] not in (SEM_FLOOR, SEM_CEILING)]
        for i in self._static:
            self._draw_prim(img, i, np.zeros(3))
        self.background = img

    def _fill_rect(self, img, lo_m, hi_m, color) -> None:
        m = (self._X >= lo_m[0]) & (self._X <= hi_m[0]) & (self._Y >= lo_m[1]) & (self._Y <= hi_m[1])
        img[m] = color

    def _draw_prim(self, img, i: int, offset_m: np.ndarray) -> None:
        g = self.course.geometry
        c = g.center_m[i] + offset_m
        dx, dy = self._X - c[0], self._Y - c[1]
        if g.kind[i] == KIND_BOX:
            cy, sy = np.cos(g.yaw_rad[i]), np.sin(g.yaw_rad[i])
            lx, ly = cy * dx + sy * dy, -sy * dx + cy * dy
            half = np.maximum(g.half_m[i, :2], 0.5 / self.scale)
            m = (np.abs(lx) <= half[0]) & (np.abs(ly) <= half[1])
        else:
            r = max(g.half_m[i, 0], 0.5 / self.scale)
            m = dx * dx + dy * dy <= r * r
        img[m] = (0.8 * g.color[i]).astype(np.uint8)

    def to_px(self, xy_world_m: np.ndarray) -> np.ndarray:
        """World (x, y) → pixel (col, row), float."""
        xy = np.asarray(xy_world_m, dtype=np.float64).reshape(-1, 2)
        return np.stack([(xy[:, 0] - self.lo[0]) * self.scale, (self.hi[1] - xy[:, 1]) * self.scale], axis=1)

    def draw(self, path_world_m: np.ndarray, pos_world_m: np.ndarray, yaw_rad: float,
             mover_offsets_m: np.ndarray | None = None) -> np.ndarray:
        """The background plus movers at their offsets, the path so far and the drone."""
        img = self.background.copy()
        g = self.course.geometry
        if mover_offsets_m is not None and len(mover_offsets_m):
            for i in np.flatnonzero(g.mover >= 0):
                self._draw_prim(img, i, mover_offsets_m[g.mover[i]])
        if len(path_world_m) > 1:
            px = self.to_px(np.asarray(path_world_m)[:, :2])
            for a, b in zip(px[:-1], px[1:]):
                self._line(img, a, b, np.array([20, 60, 220]))
        p = self.to_px(np.asarray(pos_world_m)[:2])[0]
        r = max(2.0, 0.33 * self.scale)
        m = (self._col - p[0]) ** 2 + (self._row - p[1]) ** 2 <= r * r
        img[m] = (230, 30, 30)
        head = p + 2 * r * np.array([np.cos(yaw_rad), -np.sin(yaw_rad)])
        self._line(img, p, head, np.array([120, 0, 0]))
        return img

    @property
    def _col(self):
        return np.arange(self.w)[None, :] + 0.5

    @property
    def _row(self):
        return np.arange(self.h)[:, None] + 0.5

    def _line(self, img, a, b, color) -> None:
        n = int(max(abs(b[0] - a[0]), abs(b[1] - a[1]))) + 2
        t = np.linspace(0.0, 1.0, n)
        cols = np.clip((a[0] + t * (b[0] - a[0])).astype(int), 0, self.w - 1)
        rows = np.clip((a[1] + t * (b[1] - a[1])).astype(int), 0, self.h - 1)
        img[rows, cols] = color
