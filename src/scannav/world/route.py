"""Arc-length parametrisation of a course's route polyline.

The route is a polyline through free space from the start to the goal
(``Course.route_m``). Progress along it drives the motivation reward, and the
RSP/CSS start samplers (paper §3.1) draw start positions along it.
"""

from __future__ import annotations

import numpy as np


class Route:
    """A 3-D polyline with arc-length queries. All positions in the world frame, metres."""

    def __init__(self, points_world_m: np.ndarray):
        pts = np.asarray(points_world_m, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 2:
            raise ValueError(f"route must be a (K>=2, 3) array of points, got shape {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError("route contains non-finite points")
        seg = np.diff(pts, axis=0)
        seg_len = np.linalg.norm(seg, axis=1)
        if np.any(seg_len <= 0):
            raise ValueError("route has repeated consecutive points")
        self.points_m = pts
        self._a = pts[:-1]
        self._seg = seg
        self._seg_len = seg_len
        self._s0 = np.concatenate([[0.0], np.cumsum(seg_len)[:-1]])
        self.length_m = float(seg_len.sum())
        """Total route length, metres."""

    def project(self, pos_world_m: np.ndarray) -> np.ndarray:
        """Arc length (metres) of the route point nearest to each position; accepts (3,) or (B, 3)."""
        return self.project_with_distance(pos_world_m)[0]

    def project_with_distance(self, pos_world_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(arc length, distance to the route), metres, of the nearest route point; (3,) or (B, 3) input."""
        p = np.asarray(pos_world_m, dtype=np.float64)
        single = p.ndim == 1
        p = p.reshape(-1, 3)
        rel = p[:, None, :] - self._a[None, :, :]  # (B, S, 3)
        t = np.einsum("bsk,sk->bs", rel, self._seg) / self._seg_len**2
        t = np.clip(t, 0.0, 1.0)
        closest = self._a[None] + t[..., None] * self._seg[None]
        d2 = np.sum((p[:, None, :] - closest) ** 2, axis=2)
        k = np.argmin(d2, axis=1)
        rows = np.arange(len(p))
        s = self._s0[k] + t[rows, k] * self._seg_len[k]
        d = np.sqrt(d2[rows, k])
        return (s[0], d[0]) if single else (s, d)

    def point_at(self, s_m: np.ndarray | float) -> np.ndarray:
        """World position at arc length ``s_m`` (clipped to the route); (3,) or (B, 3)."""
        s = np.clip(np.asarray(s_m, dtype=np.float64), 0.0, self.length_m)
        k = np.clip(np.searchsorted(self._s0, s, side="right") - 1, 0, len(self._seg) - 1)
        t = (s - self._s0[k]) / self._seg_len[k]
        return self._a[k] + t[..., None] * self._seg[k]

    def heading_at(self, s_m: np.ndarray | float) -> np.ndarray:
        """Heading (yaw, radians, CCW from +x) of the route's horizontal tangent at ``s_m``.

        Vertical segments (a pure climb) take the heading of the nearest
        segment with horizontal extent, so a start on a stairwell still faces
        along the course.
        """
        s = np.clip(np.asarray(s_m, dtype=np.float64), 0.0, self.length_m)
        k = np.clip(np.searchsorted(self._s0, s, side="right") - 1, 0, len(self._seg) - 1)
        horiz = np.linalg.norm(self._seg[:, :2], axis=1) > 1e-6
        yaw_seg = np.arctan2(self._seg[:, 1], self._seg[:, 0])
        if not horiz.all():
            idx = np.arange(len(self._seg))
            valid = idx[horiz]
            nearest = valid[np.argmin(np.abs(idx[:, None] - valid[None, :]), axis=1)]
            yaw_seg = yaw_seg[nearest]
        return yaw_seg[k]


class RouteStack:
    """The routes of B drones, each on its own course, projected in one vectorised call.

    A vector env whose sub-envs fly different courses scores every step with each sub-env's route;
    B calls of :meth:`Route.project_with_distance` cost ~0.1 ms of numpy overhead each. Here the
    routes are padded to one segment count and projected together. Row i's result is bit-identical to
    ``routes[i].project_with_distance(pos[i:i + 1])``: the same elementwise arithmetic and the same
    3-term reductions over the last axis, and padding repeats a route's last segment, so a padded
    segment only ever ties with the real one and ``argmin`` keeps the real (first) one.
    """

    def __init__(self, n: int):
        self.n = int(n)
        self.routes: list[Route | None] = [None] * self.n
        self._cap = 0  # padded segment count (grows, never shrinks)

    def set(self, i: int, route: Route) -> None:
        """Drone ``i`` is scored against ``route`` from now on."""
        self.routes[i] = route
        if len(route._seg) > self._cap or self._cap == 0:
            self._cap = len(route._seg)
            b, c = self.n, self._cap
            self._a, self._seg = np.zeros((b, c, 3)), np.zeros((b, c, 3))
            self._seg_len, self._s0 = np.ones((b, c)), np.zeros((b, c))
            for j in range(b):
                if self.routes[j] is not None:
                    self._fill(j)
        else:
            self._fill(i)

    def _fill(self, i: int) -> None:
        r, k = self.routes[i], len(self.routes[i]._seg)
        for name in ("_a", "_seg", "_seg_len", "_s0"):
            dst, src = getattr(self, name), getattr(r, name)
            dst[i, :k] = src
            dst[i, k:] = src[-1]  # padding repeats the last segment (see class doc)

    def project_with_distance(self, pos_world_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(arc length (B,), distance to the route (B,)), metres, of each drone's position (B, 3) on its route."""
        p = np.asarray(pos_world_m, dtype=np.float64).reshape(self.n, 3)
        rel = p[:, None, :] - self._a  # (B, S, 3)
        t = np.einsum("bsk,bsk->bs", rel, self._seg) / self._seg_len**2
        t = np.clip(t, 0.0, 1.0)
        closest = self._a + t[..., None] * self._seg
        d2 = np.sum((p[:, None, :] - closest) ** 2, axis=2)
        k = np.argmin(d2, axis=1)
        rows = np.arange(self.n)
        s = self._s0[rows, k] + t[rows, k] * self._seg_len[rows, k]
        return s, np.sqrt(d2[rows, k])
