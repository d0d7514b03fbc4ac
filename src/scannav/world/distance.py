"""Exact signed distance from points to a :class:`~scannav.world.geometry.Geometry` (numpy).

This is the independent ground truth for course validation (start and route
clearance) and for the flight-model tests; it shares no code with the ray
caster or the collision sweep.

Per primitive the signed distance is the classic exact SDF (Quilez):
``q = |p_local| - half``; ``sdf = |max(q, 0)| + min(max_i q_i, 0)``, where for a
yawed box ``p_local`` is the point in the box frame (3 axes) and for a capped
vertical cylinder ``q = (radial - r, |dz| - half_height)`` (2 axes). The result
is exact outside and on the surface; inside it is minus the distance to the
primitive's own nearest face. Over the table we take the minimum, so outside
any primitive it is the exact distance to the union, and inside it is negative.
Frames and units: world frame, metres.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .geometry import KIND_BOX, KIND_CYL, Geometry

_CHUNK = 96
"""Points per block of :func:`signed_distance`: along a route sampled every 2-10 cm a block spans
about 2-10 m, so its broad phase keeps only the primitives near it (fewer points per block cost
more Python overhead per point; measured on generated courses, 96 is the fastest of 48/96/256)."""


def world_centers_m(geometry: Geometry, offsets_m: np.ndarray | None = None) -> np.ndarray:
    """Primitive centres (N, 3) in the world frame with each mover at its offset ``offsets_m`` (M, 3)."""
    c = geometry.center_m.copy()
    moving = geometry.mover >= 0
    if np.any(moving):
        if offsets_m is None:
            return c
        off = np.asarray(offsets_m, dtype=np.float64)
        if off.ndim != 2 or off.shape[1] != 3 or off.shape[0] < geometry.n_movers:
            raise ValueError(f"offsets_m has shape {off.shape}, expected ({geometry.n_movers}, 3) or more rows")
        c[moving] += off[geometry.mover[moving]]
    return c


def primitive_sdf(geometry: Geometry, points_world_m: np.ndarray, offsets_m: np.ndarray | None = None,
                  prims: np.ndarray | None = None) -> np.ndarray:
    """Signed distance (P, N) from every point to every primitive, metres (negative inside).

    ``prims`` (K,) restricts the columns to those primitive indices: (P, K).
    """
    p = np.asarray(points_world_m, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points_world_m has shape {p.shape}, expected (P, 3)")
    if not np.all((geometry.kind == KIND_BOX) | (geometry.kind == KIND_CYL)):
        raise ValueError("geometry.kind holds an unknown primitive kind")
    sel = slice(None) if prims is None else np.asarray(prims, dtype=np.int64)
    c = world_centers_m(geometry, offsets_m)[sel]
    d = p[:, None, :] - c[None, :, :]                      # (P, N, 3)
    yaw = geometry.yaw_rad[sel]
    cos, sin = np.cos(yaw), np.sin(yaw)
    is_box = geometry.kind[sel] == KIND_BOX
    # Box: rotate the offset into the box frame (R(yaw)^T d).
    lx = cos * d[..., 0] + sin * d[..., 1]
    ly = -sin * d[..., 0] + cos * d[..., 1]
    lx = np.where(is_box, np.abs(lx), np.hypot(d[..., 0], d[..., 1]))  # radial distance for cylinders
    ly = np.where(is_box, np.abs(ly), 0.0)
    lz = np.abs(d[..., 2])
    half = geometry.half_m[sel]
    qx = lx - half[:, 0]
    qy = np.where(is_box, ly - half[:, 1], -np.inf)        # cylinders have only two axes
    qz = lz - half[:, 2]
    outside = np.sqrt(np.maximum(qx, 0) ** 2 + np.maximum(qy, 0) ** 2 + np.maximum(qz, 0) ** 2)
    inside = np.minimum(np.maximum(np.maximum(qx, qy), qz), 0.0)
    return outside + inside


def signed_distance(geometry: Geometry, points_world_m: np.ndarray,
                    offsets_m: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance from each point to the nearest primitive surface (negative inside).

    Parameters: ``points_world_m`` (P, 3) world points, metres; ``offsets_m``
    (M, 3) mover offsets (``None``: every mover at offset 0).
    Returns ``(dist_m (P,), prim_index (P,))``: the distance and the index of the
    primitive attaining it; with an empty geometry ``(inf, -1)``.
    """
    p = np.asarray(points_world_m, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points_world_m has shape {p.shape}, expected (P, 3)")
    dist = np.full(len(p), np.inf)
    idx = np.full(len(p), -1, dtype=np.int64)
    if geometry.n == 0:
        return dist, idx
    if not np.all((geometry.kind == KIND_BOX) | (geometry.kind == KIND_CYL)):
        raise ValueError("geometry.kind holds an unknown primitive kind")
    centers = world_centers_m(geometry, offsets_m)  # validates offsets_m before aabb_m indexes with it
    lo, hi = geometry.aabb_m(offsets_m)
    cos, sin = np.cos(geometry.yaw_rad), np.sin(geometry.yaw_rad)
    is_box = geometry.kind == KIND_BOX
    d_c, k_c = np.empty(1), np.empty(1, dtype=np.int64)  # the nearest surface to a chunk's centre
    for s in range(0, len(p), _CHUNK):
        chunk = p[s:s + _CHUNK]
        # Broad phase (exact, not an approximation): every point of the chunk is within d(c) + r of
        # the nearest surface, where c is a chunk point and r bounds |p - c|; a primitive whose AABB
        # is farther than that from the chunk's AABB can attain the minimum for no point in it.
        c_lo, c_hi = chunk.min(axis=0), chunk.max(axis=0)
        gap = np.linalg.norm(np.maximum(0.0, np.maximum(lo - c_hi, c_lo - hi)), axis=1)
        centre = 0.5 * (c_lo + c_hi)
        _min_sdf_kernel(centre[None], centers, geometry.half_m, cos, sin, is_box, d_c, k_c)
        ub = float(d_c[0]) + float(np.linalg.norm(c_hi - c_lo))
        cand = np.flatnonzero(gap <= max(ub, 0.0) + 1e-9)
        _min_sdf_kernel(chunk, centers[cand], geometry.half_m[cand], cos[cand], sin[cand], is_box[cand],
                        dist[s:s + _CHUNK], idx[s:s + _CHUNK])
        idx[s:s + _CHUNK] = cand[idx[s:s + _CHUNK]]
    return dist, idx


@njit(cache=True, nogil=True)
def _min_sdf_kernel(p, c, half, cos, sin, is_box, out_dist, out_idx):  # pragma: no cover - compiled
    """Minimum over primitives of :func:`primitive_sdf`'s formula, fused (no (P, K) temporaries).

    The same per-primitive SDF as the numpy reference, evaluated in the same order of operations;
    ``tests/test_distance.py`` checks the two agree. Ties keep the lowest index, as ``argmin``.
    """
    for i in range(p.shape[0]):
        best, arg = np.inf, -1
        for k in range(c.shape[0]):
            dx, dy, dz = p[i, 0] - c[k, 0], p[i, 1] - c[k, 1], p[i, 2] - c[k, 2]
            if is_box[k]:
                lx = abs(cos[k] * dx + sin[k] * dy)
                ly = abs(-sin[k] * dx + cos[k] * dy)
                qy = ly - half[k, 1]
            else:
                lx = math.hypot(dx, dy)
                qy = -np.inf
            qx = lx - half[k, 0]
            qz = abs(dz) - half[k, 2]
            ox, oy, oz = max(qx, 0.0), max(qy, 0.0), max(qz, 0.0)
            d = math.sqrt(ox * ox + oy * oy + oz * oz) + min(max(max(qx, qy), qz), 0.0)
            if d < best:
                best, arg = d, k
        out_dist[i] = best
        out_idx[i] = arg


def sample_polyline(polyline_m: np.ndarray, spacing_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Points (S, 3) along a polyline (K, 3) at most ``spacing_m`` apart, vertices included.

    Also returns, for each sample, the index of the segment it lies on (the
    last vertex is attributed to the last segment).
    """
    pts = np.asarray(polyline_m, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 1:
        raise ValueError(f"polyline_m has shape {pts.shape}, expected (K, 3) with K >= 1")
    if not spacing_m > 0:
        raise ValueError(f"spacing_m must be > 0, got {spacing_m}")
    if len(pts) == 1:
        return pts.copy(), np.zeros(1, dtype=np.int64)
    out, seg = [], []
    for k, (a, b) in enumerate(zip(pts[:-1], pts[1:])):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing_m)))
        t = np.arange(n)[:, None] / n
        out.append(a + t * (b - a))
        seg.append(np.full(n, k))
    out.append(pts[-1:])
    seg.append(np.array([len(pts) - 2]))
    return np.concatenate(out), np.concatenate(seg).astype(np.int64)


def polyline_clearance(geometry: Geometry, polyline_m: np.ndarray, spacing_m: float = 0.02,
                       offsets_m: np.ndarray | None = None) -> tuple[float, np.ndarray, int, int]:
    """Smallest signed distance along a polyline, sampled every ``spacing_m`` metres.

    Since the signed distance is 1-Lipschitz, the true minimum is at most
    ``spacing_m / 2`` below the returned value. Returns
    ``(min_dist_m, where_m (3,), segment_index, prim_index)``.
    """
    pts, seg = sample_polyline(polyline_m, spacing_m)
    dist, idx = signed_distance(geometry, pts, offsets_m)
    i = int(np.argmin(dist))
    return float(dist[i]), pts[i], int(seg[i]), int(idx[i])
