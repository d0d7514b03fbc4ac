"""Exact signed distance (scannav.world.distance) against closed forms and brute-force surface sampling."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scannav.world.distance import polyline_clearance, sample_polyline, signed_distance
from scannav.world.geometry import Geometry, box, cylinder


def _geom(*rows) -> Geometry:
    return Geometry.from_rows(list(rows))


def _rz(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


# ----------------------------------------------------------------------------- boxes

@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.3])
@pytest.mark.parametrize("local, expected", [
    ((3.0, 0.5, 0.5), 2.0),                       # in front of the +x face
    ((0.2, -2.5, 1.0), 0.5),                      # in front of the -y face
    ((0.0, 0.0, -3.25), 0.25),                    # below the bottom face
    ((2.0, 3.0, 0.0), math.sqrt(2.0)),            # near the (+x, +y) edge
    ((-2.0, 3.0, 4.0), math.sqrt(3.0)),           # near a corner
    ((1.0, 0.3, 0.3), 0.0),                       # on the surface
    ((0.5, 0.0, 0.0), -0.5),                      # inside, nearest face +x
    ((0.0, 1.9, -0.5), -0.1),                     # inside, nearest face +y
])
def test_box_closed_form(yaw, local, expected):
    """Box of half extents (1, 2, 3) centred at c, yawed: distance of c + Rz(yaw) local."""
    c = np.array([4.0, -1.0, 2.0])
    g = _geom(box(c, (1.0, 2.0, 3.0), yaw))
    p = c + _rz(yaw) @ np.array(local)
    d, k = signed_distance(g, p[None])
    assert d[0] == pytest.approx(expected, abs=1e-12)
    assert k[0] == 0


@pytest.mark.parametrize("local, expected", [
    ((2.0, 0.0, 0.0), 1.5),                       # beside the side
    ((0.0, -0.8, 0.4), 0.3),                      # beside the side, off the axis
    ((0.2, 0.1, 1.5), 0.5),                       # above the top cap
    ((0.1, 0.0, -1.2), 0.2),                      # below the bottom cap
    ((1.5, 0.0, 2.0), math.sqrt(2.0)),            # near the rim
    ((0.1, 0.0, 0.2), -0.4),                      # inside, nearest the side
    ((0.0, 0.0, 0.9), -0.1),                      # inside, nearest the top cap
])
def test_cylinder_closed_form(local, expected):
    """Vertical cylinder radius 0.5, half height 1, centred at c."""
    c = np.array([-3.0, 2.0, 1.0])
    g = _geom(cylinder(c, 0.5, 1.0))
    d, _ = signed_distance(g, (c + np.array(local))[None])
    assert d[0] == pytest.approx(expected, abs=1e-12)


def _box_surface(center, half, yaw, step):
    """Points on the six faces of a yawed box, on a grid of pitch ~step."""
    pts = []
    for ax in range(3):
        o1, o2 = [a for a in range(3) if a != ax]
        g1 = np.linspace(-half[o1], half[o1], max(2, int(2 * half[o1] / step) + 1))
        g2 = np.linspace(-half[o2], half[o2], max(2, int(2 * half[o2] / step) + 1))
        a, b = np.meshgrid(g1, g2, indexing="ij")
        for sgn in (-1, 1):
            q = np.zeros((a.size, 3))
            q[:, o1], q[:, o2], q[:, ax] = a.ravel(), b.ravel(), sgn * half[ax]
            pts.append(q)
    return np.concatenate(pts) @ _rz(yaw).T + center


def _cyl_surface(center, r, hh, step):
    th = np.linspace(0, 2 * np.pi, int(2 * np.pi * r / step) + 1)
    zs = np.linspace(-hh, hh, int(2 * hh / step) + 1)
    t, z = np.meshgrid(th, zs, indexing="ij")
    side = np.stack([r * np.cos(t).ravel(), r * np.sin(t).ravel(), z.ravel()], 1)
    rr = np.linspace(0, r, int(r / step) + 1)
    R, T = np.meshgrid(rr, th, indexing="ij")
    disk = np.stack([(R * np.cos(T)).ravel(), (R * np.sin(T)).ravel()], 1)
    caps = [np.column_stack([disk, np.full(len(disk), s * hh)]) for s in (-1, 1)]
    return np.concatenate([side, *caps]) + center


def test_against_brute_force_surface_sampling():
    """|sdf| equals the distance to a densely sampled surface (within the sampling error); sign is in/out."""
    rng = np.random.default_rng(0)
    step = 0.01
    bc, bh, byaw = np.array([0.3, -0.2, 1.0]), np.array([0.4, 0.25, 0.3]), 0.6
    cc, cr, chh = np.array([1.6, 0.5, 0.8]), 0.3, 0.5
    g = _geom(box(bc, bh, byaw), cylinder(cc, cr, chh))
    surf = [_box_surface(bc, bh, byaw, step), _cyl_surface(cc, cr, chh, step)]
    pts = rng.uniform([-0.8, -1.2, -0.2], [2.5, 1.5, 2.0], size=(150, 3))
    d, k = signed_distance(g, pts)
    # Inside tests written independently of the SDF.
    loc = (pts - bc) @ _rz(byaw)
    in_box = np.all(np.abs(loc) < bh, axis=1)
    in_cyl = (np.hypot(*(pts - cc)[:, :2].T) < cr) & (np.abs(pts[:, 2] - cc[2]) < chh)
    brute = np.stack([np.min(np.linalg.norm(pts[:, None] - s[None], axis=2), axis=1) for s in surf], 1)
    inside = np.stack([in_box, in_cyl], 1)
    for i in range(len(pts)):
        if inside[i].any():
            assert d[i] < 0
            # Inside: minus the distance to the own surface of the primitive we are deepest in.
            assert -d[i] == pytest.approx(brute[i][inside[i]].max(), abs=step)
        else:
            assert d[i] == pytest.approx(brute[i].min(), abs=step)
            assert k[i] == int(np.argmin(brute[i])) or abs(brute[i, 0] - brute[i, 1]) < step


def test_union_index_and_mover_offsets():
    g = Geometry.from_rows([box((0, 0, 0), (1, 1, 1)),
                            box((10, 0, 0), (1, 1, 1), mover=0),
                            cylinder((0, 10, 0), 1.0, 1.0, mover=1)])
    p = np.array([[5.0, 0, 0], [6.5, 0, 0], [0.0, 6.5, 0]])
    d, k = signed_distance(g, p)
    np.testing.assert_allclose(d, [4.0, 2.5, 2.5])
    np.testing.assert_array_equal(k, [0, 1, 2])
    off = np.array([[-4.0, 0, 0], [0, -5.0, 0]])      # box 1 to x = 6, cylinder to y = 5
    d, k = signed_distance(g, p, off)
    np.testing.assert_allclose(d, [0.0, -0.5, 0.5])
    np.testing.assert_array_equal(k, [1, 1, 2])
    with pytest.raises(ValueError, match="offsets_m"):
        signed_distance(g, p, np.zeros((1, 3)))
    with pytest.raises(ValueError, match="points_world_m"):
        signed_distance(g, np.zeros(3))


def test_empty_geometry_and_chunking():
    empty = Geometry.from_rows([])
    d, k = signed_distance(empty, np.zeros((4, 3)))
    assert np.all(np.isinf(d)) and np.all(k == -1)
    # More points than one chunk: same as point-by-point.
    g = _geom(box((0, 0, 0), (1, 2, 3), 0.3), cylinder((3, 0, 0), 0.5, 1.0))
    pts = np.random.default_rng(1).normal(size=(5000, 3)) * 3
    d, k = signed_distance(g, pts)
    d1 = np.array([signed_distance(g, p[None])[0][0] for p in pts[::250]])
    np.testing.assert_array_equal(d[::250], d1)


def test_polyline_sampling_and_clearance():
    line = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 2.0, 0]])
    pts, seg = sample_polyline(line, 0.1)
    assert len(pts) == 10 + 20 + 1
    assert np.max(np.linalg.norm(np.diff(pts, axis=0), axis=1)) <= 0.1 + 1e-12
    np.testing.assert_array_equal(pts[[0, 10, -1]], line)
    assert seg[0] == 0 and seg[10] == 1 and seg[-1] == 1
    # A line at y = 1.5 passing a unit box at the origin: clearance 0.5 exactly at x in [-1, 1].
    g = _geom(box((0, 0, 0), (1, 1, 1)))
    dmin, at, s, prim = polyline_clearance(g, np.array([[-5.0, 1.5, 0], [5.0, 1.5, 0]]), 0.05)
    assert dmin == pytest.approx(0.5) and abs(at[0]) <= 1 + 1e-9 and s == 0 and prim == 0


def test_fused_kernel_with_broad_phase_equals_the_numpy_reference_on_a_generated_course():
    """signed_distance (broad phase + the fused numba kernel) against the numpy primitive_sdf over every
    primitive, on a generated course (hundreds of boxes and cylinders, yawed) with movers displaced."""
    from scannav.world.distance import primitive_sdf
    from scannav.world.procgen import generate_course

    course = generate_course(0, 1.0)  # two movers
    g = course.geometry
    rng = np.random.default_rng(0)
    lo, hi = np.asarray(course.bounds.lo_m), np.asarray(course.bounds.hi_m)
    pts = np.vstack([rng.uniform(lo, hi, size=(1500, 3)), course.route_m])
    off = rng.normal(0.0, 0.5, size=(max(g.n_movers, 1), 3))
    for offsets in (None, off):
        ref = primitive_sdf(g, pts, offsets)
        d, k = signed_distance(g, pts, offsets)
        np.testing.assert_allclose(d, ref.min(axis=1), rtol=0, atol=1e-12)
        np.testing.assert_allclose(ref[np.arange(len(pts)), k], d, rtol=0, atol=1e-12)
