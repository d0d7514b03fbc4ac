"""Course format, composites and the shipped courses (paper §4.1, §4.2), checked with the exact SDF."""

from __future__ import annotations

import copy
import itertools
import math
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
import yaml

from scannav.world import primitives as P
from scannav.world.course import Course
from scannav.world.course_yaml import (EXAMPLES_DIR, CourseError, example_courses, list_courses, load_course,
                                      mover_offsets_m)
from scannav.world.distance import polyline_clearance, signed_distance
from scannav.world.geometry import (KIND_BOX, KIND_CYL, SEM_CEILING, SEM_FLOOR, SEM_GOAL, SEM_OBSTACLE, TEX_GOAL_H,
                                    Geometry)

DRONE_RADIUS_M = 0.33
ROUTE_CLEARANCE_M = 0.45
SHIPPED = ["corridor", "dynamic", "slalom", "static", "tiny", "unknown"]
EXAMPLES = [str(p) for p in example_courses()]
"""The hand-written example courses (docs/course_format.md), loaded by path."""
EXAMPLE_NAMES = ["forest", "lturn", "mezzanine", "movers", "pipe", "reverse", "windows"]
EXAMPLE_IDS = [Path(p).stem for p in EXAMPLES]


@lru_cache(maxsize=None)
def course(name: str) -> Course:
    return load_course(name)


def subset(g: Geometry, name: str) -> Geometry:
    """The primitives of one element."""
    m = np.array([n == name for n in g.names])
    assert m.any(), name
    return Geometry(g.kind[m], g.center_m[m], g.half_m[m], g.yaw_rad[m], g.color[m], g.mover[m], g.texture[m],
                    g.semantic[m], tuple(n for n, k in zip(g.names, m) if k))


def sdf(g: Geometry, pts, off=None) -> np.ndarray:
    return signed_distance(g, np.atleast_2d(np.asarray(pts, dtype=float)), off)[0]


def s0_offsets(c: Course):
    return mover_offsets_m(c.movers) if c.movers else None


# ----------------------------------------------------------------------------- shipped courses

def test_list_courses():
    assert set(SHIPPED) <= set(list_courses())


def _assert_flyable(c: Course) -> None:
    """The route runs from the start region to the goal region inside the bounds and keeps >= 0.45 m from
    everything (exact SDF, movers at s0); the start centre is free at every combination of mover limits; the
    regions lie inside the bounds."""
    b = c.bounds
    assert c.start.region.contains(c.route_m[0]) and c.goal.region.contains(c.route_m[-1])
    spacing = 0.01  # the SDF is 1-Lipschitz: the true minimum is at most spacing/2 lower
    dmin, at, _, prim = polyline_clearance(c.geometry, c.route_m, spacing, s0_offsets(c))
    assert dmin - spacing / 2 >= ROUTE_CLEARANCE_M, (at, c.geometry.names[prim], dmin)
    assert np.all(c.route_m >= np.array(b.lo_m)) and np.all(c.route_m <= np.array(b.hi_m))
    limits = [(m.s_min_m, m.s0_m, m.s_max_m) for m in c.movers]
    for s in itertools.product(*limits) if limits else [None]:
        off = mover_offsets_m(c.movers, np.array(s)) if limits else None
        assert sdf(c.geometry, c.start.region.center_m, off)[0] >= ROUTE_CLEARANCE_M
    for r in [c.goal.region, c.start.region, *[a.region for a in c.areas]]:
        assert np.all(np.array(r.lo_m) >= np.array(b.lo_m)) and np.all(np.array(r.hi_m) <= np.array(b.hi_m))


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_course_is_flyable(name):
    c = course(name)
    assert c.name == name and c.source.endswith(f"{name}.yaml")
    _assert_flyable(c)
    assert c.start.yaw_rad == 0.0


def test_example_courses_are_all_there():
    """The examples the docs list are the files in EXAMPLES_DIR (docs/course_format.md names each), and
    list_courses() keeps to the shipped courses."""
    assert EXAMPLE_IDS == EXAMPLE_NAMES
    assert list_courses() == SHIPPED
    doc = (Path(__file__).resolve().parents[1] / "docs" / "course_format.md").read_text()
    assert f"`{EXAMPLES_DIR.relative_to(Path(__file__).resolve().parents[1]).as_posix()}/`" in doc
    for stem in EXAMPLE_NAMES:
        assert f"`{stem}.yaml`" in doc, stem


@pytest.mark.parametrize("path", EXAMPLES, ids=EXAMPLE_IDS)
def test_example_course_is_flyable(path):
    """A hand-written example keeps the shipped courses' 0.45 m route clearance (exact SDF, movers at s0), its
    start is free at every combination of mover limits, and the privileged route follower (waiting for movers)
    reaches its goal without ground-truth contact."""
    from course_helpers import fly_oracle, oracle_step_budget

    c = course(path)
    assert c.name == f"example_{Path(path).stem}"
    _assert_flyable(c)
    ok, why = fly_oracle(c, oracle_step_budget(c))
    assert ok, why


@pytest.mark.parametrize("name", SHIPPED + EXAMPLES, ids=SHIPPED + EXAMPLE_IDS)
def test_areas_ordered_along_route(name):
    c = course(name)
    assert len(c.areas) >= 2
    # Disjoint interiors.
    for a, b in itertools.combinations(c.areas, 2):
        overlap = np.minimum(a.region.hi_m, b.region.hi_m) - np.maximum(a.region.lo_m, b.region.lo_m)
        assert np.any(overlap <= 1e-9), (a.name, b.name)
    pts = np.concatenate([np.linspace(p, q, 200, endpoint=False) for p, q in zip(c.route_m[:-1], c.route_m[1:])])
    first = [next((i for i, p in enumerate(pts) if a.region.contains(p)), None) for a in c.areas]
    assert None not in first, "every area is visited by the route"
    assert first == sorted(first) and len(set(first)) == len(first)
    assert c.areas[0].region.contains(c.start.region.center_m)
    assert c.areas[-1].region.contains(c.goal.region.center_m)


@pytest.mark.parametrize("name", SHIPPED + EXAMPLES, ids=SHIPPED + EXAMPLE_IDS)
def test_goal_sign_faces_goal_region(name):
    g = course(name).geometry
    goal = course(name).goal.region
    signs = np.flatnonzero(g.semantic == SEM_GOAL)
    assert len(signs) == 1 and g.texture[signs[0]] == TEX_GOAL_H and g.kind[signs[0]] == KIND_BOX
    i = signs[0]
    minus_x = -np.array([math.cos(g.yaw_rad[i]), math.sin(g.yaw_rad[i]), 0.0])
    to_goal = goal.center_m - g.center_m[i]
    assert np.dot(to_goal, minus_x) > 0.9 * np.linalg.norm(to_goal)  # the H looks at the goal region
    # The H face: the goal region sees the sign within ~2 m.
    assert 0.45 < sdf(g, goal.center_m)[0] < 2.0


def test_primitive_counts_and_semantics():
    counts = {n: course(n).geometry.n for n in SHIPPED}
    assert 150 <= counts["static"] <= 350 and 150 <= counts["dynamic"] <= 350
    assert counts["tiny"] < 20 and counts["corridor"] < 10
    for n in SHIPPED:
        g = course(n).geometry
        assert set(np.unique(g.semantic)) <= {SEM_OBSTACLE, SEM_FLOOR, SEM_CEILING, SEM_GOAL}
        floors = [nm for nm, s in zip(g.names, g.semantic) if s == SEM_FLOOR]
        assert "floor" in floors
    g = course("static").geometry
    for t in range(1, 11):  # each tree: one brown trunk, a green crown
        cyl = [i for i, nm in enumerate(g.names) if nm == f"tree_{t}"]
        assert all(g.kind[i] == KIND_CYL for i in cyl)
        assert sum(g.color[i, 0] > g.color[i, 1] for i in cyl) == 1
        assert sum(int(g.color[i, 1]) > int(g.color[i, 0]) + 50 for i in cyl) == len(cyl) - 1 >= 1


def test_dynamic_includes_static_and_movers_stay_in_hall():
    s, d = course("static"), course("dynamic")
    n = s.geometry.n
    np.testing.assert_array_equal(d.geometry.center_m[:n], s.geometry.center_m)
    np.testing.assert_array_equal(d.geometry.half_m[:n], s.geometry.half_m)
    assert d.geometry.names[:n] == s.geometry.names and np.all(d.geometry.mover[:n] == -1)
    # Its own route: the static one, except between the trees and the pipe and over the nets (the movers).
    same = lambda r: r[(r[:, 0] < 17.9) | ((r[:, 0] > 25.4) & (r[:, 0] < 35.8)) | (r[:, 0] > 44.1)]
    np.testing.assert_array_equal(same(d.route_m), same(s.route_m))
    assert not np.array_equal(d.route_m, s.route_m)
    assert [m.name for m in d.movers] == ["moving_wall_1", "moving_wall_2", "moving_net_1", "moving_net_2"]
    g, b = d.geometry, d.bounds
    for j, m in enumerate(d.movers):
        assert {nm for nm, k in zip(g.names, g.mover) if k == j} == {m.name}
        assert m.s_min_m <= m.s0_m <= m.s_max_m and m.step_m > 0
        ext = []
        for s_ in (m.s_min_m, m.s_max_m):
            s_all = np.array([mm.s0_m for mm in d.movers])
            s_all[j] = s_
            lo, hi = g.aabb_m(mover_offsets_m(d.movers, s_all))
            ext.append((lo[g.mover == j].min(0), hi[g.mover == j].max(0)))
        if m.name.startswith("moving_wall"):
            assert m.axis == (0.0, 1.0, 0.0)
            # Slides until it reaches each side wall of the hall, never through it.
            assert ext[0][0][1] == pytest.approx(b.lo_m[1]) and ext[1][1][1] == pytest.approx(b.hi_m[1])
            # "Slightly slower than the UAV": it flies 0.6 m per action at most; movers step every action.
            assert 0.4 <= m.step_m < 0.6
        else:
            assert m.axis == (0.0, 0.0, 1.0)
            # Between the ground and 3.0 m (paper §4.1).
            assert ext[0][0][2] == pytest.approx(0.0) and ext[1][1][2] == pytest.approx(3.0)
            assert m.step_m < 0.3  # slower than the UAV climbs (0.3 m per action)


# ----------------------------------------------------------------------------- composites

def test_window_wall_leaves_specified_holes():
    wins = [P.Window(1.0, 1.2, 1.0, 2.2), P.Window(-1.5, 0.8, 0.0, 2.0)]  # a window and a door
    yaw, c = math.radians(30), (5.0, 2.0)
    rows = P.window_wall(c, 6.0, yaw, 0.2, 3.0, 0.0, wins)
    g = Geometry.from_rows(rows)
    # Solid area = wall minus openings: no overlaps, no gaps (with the grid test below).
    area = sum(4 * r.half_m[0] * r.half_m[2] for r in rows)
    assert area == pytest.approx(6 * 3 - 1.2 * 1.2 - 0.8 * 2.0)
    assert all(r.half_m[1] == pytest.approx(0.1) for r in rows)
    u, z = np.meshgrid(np.linspace(-2.99, 2.99, 121), np.linspace(0.01, 2.99, 61), indexing="ij")
    u, z = u.ravel(), z.ravel()
    pts = np.column_stack([c[0] + math.cos(yaw) * u, c[1] + math.sin(yaw) * u, z])
    d = sdf(g, pts)
    for w in wins:
        inside = (np.abs(u - w.offset_m) < w.width_m / 2) & (z > w.z_bottom_m) & (z < w.z_top_m)
        # On the wall's mid-plane, inside an opening: distance to the nearest opening edge (closed form).
        edge = np.minimum.reduce([u - (w.offset_m - w.width_m / 2), w.offset_m + w.width_m / 2 - u,
                                  z - w.z_bottom_m if w.z_bottom_m > 0 else np.inf + z, w.z_top_m - z])
        np.testing.assert_allclose(d[inside], edge[inside], atol=1e-9)
    in_any = np.any([(np.abs(u - w.offset_m) <= w.width_m / 2) & (z >= w.z_bottom_m) & (z <= w.z_top_m)
                     for w in wins], axis=0)
    assert np.all(d[~in_any] < 0)
    # The door centre is 0.4 m from its jambs: a 0.33 m drone passes, barely.
    assert sdf(g, [c[0] + math.cos(yaw) * -1.5, c[1] + math.sin(yaw) * -1.5, 1.0])[0] == pytest.approx(0.4)


def test_net_holes_smaller_than_drone():
    rows = P.net((2.0, 0.0), 3.0, math.radians(90), 0.5, 2.0, pitch_m=0.25, strand_m=0.04)
    g = Geometry.from_rows(rows)
    hs = np.array([r.half_m for r in rows])
    assert np.all(np.sort(hs, axis=1)[:, :2] == pytest.approx(0.02))  # 4 cm strands
    v = sorted(r.center_m[1] for r in rows if r.half_m[2] > 0.5)     # vertical strands' y
    h = sorted(r.center_m[2] for r in rows if r.half_m[0] > 0.5)     # horizontal strands (along own x)
    assert max(np.diff(v)) <= 0.25 + 1e-12 and max(np.diff(h)) <= 0.25 + 1e-12
    assert v[0] - 0.02 == pytest.approx(-1.5) and v[-1] + 0.02 == pytest.approx(1.5)
    assert h[0] - 0.02 == pytest.approx(0.5) and h[-1] + 0.02 == pytest.approx(2.5)
    # Every drone-centre position on the net's plane touches a strand: the holes cannot be flown through ...
    y, z = np.meshgrid(np.linspace(-1.5, 1.5, 151), np.linspace(0.5, 2.5, 101), indexing="ij")
    d = sdf(g, np.column_stack([np.full(y.size, 2.0), y.ravel(), z.ravel()]))
    assert d.max() < DRONE_RADIUS_M
    # ... but they are open (rays pass through hole centres).
    assert d.max() >= 0.09
    for name in ("net_low", "net_high", "net_side"):                 # the shipped nets too
        sub = subset(course("static").geometry, name)
        lo, hi = sub.aabb_m()
        lo, hi = lo.min(0), hi.max(0)
        grid = np.stack(np.meshgrid(np.linspace(lo[1], hi[1], 120), np.linspace(lo[2], hi[2], 60)), -1).reshape(-1, 2)
        pts = np.column_stack([np.full(len(grid), 0.5 * (lo[0] + hi[0])), grid])
        assert sdf(sub, pts).max() < DRONE_RADIUS_M


def _pipe_frames(c: Course, name: str):
    """Centreline vertices (z = pipe height) with unit horizontal normals (bisectors at the joints)."""
    sub = subset(c.geometry, name)
    line = c.route_m[np.isclose(c.route_m[:, 2], 1.5)]
    # Take the pipe's own centreline from the primitives module, as the loader does.
    pts = P.pipe_centerline((26.5, -2.0), 0.0, [P.PipeSection(length_m=0.5), P.PipeSection(0, math.radians(35), 3.5),
                                                 P.PipeSection(0, math.radians(-35), 3.5), P.PipeSection(length_m=1.8)])
    assert all(np.min(np.linalg.norm(line[:, :2] - p, axis=1)) < 1e-9 for p in pts)  # the route follows it
    return sub, pts


def test_pipe_interior_free_and_walls_gap_free():
    c = course("static")
    sub, pts = _pipe_frames(c, "pipe")
    w2, h2, t, zc = 0.75, 0.75, 0.1, 1.5
    assert pts[-1] == pytest.approx([26.5 + 0.5 + 2 * 3.5 * math.sin(math.radians(35)) + 1.8,
                                     -2.0 + 2 * 3.5 * (1 - math.cos(math.radians(35)))])
    # Dense samples along the polygonal centreline with their local normal.
    samples, normals = [], []
    for a, b in zip(pts[:-1], pts[1:]):
        d = (b - a) / np.linalg.norm(b - a)
        for s in np.linspace(0, 1, 40, endpoint=False):
            samples.append(a + s * (b - a))
            normals.append([-d[1], d[0]])
    samples, normals = np.array(samples), np.array(normals)
    # Joints: use the bisector normal.
    for k in range(1, len(pts) - 1):
        d0 = (pts[k] - pts[k - 1]) / np.linalg.norm(pts[k] - pts[k - 1])
        d1 = (pts[k + 1] - pts[k]) / np.linalg.norm(pts[k + 1] - pts[k])
        m = d0 + d1
        samples = np.vstack([samples, pts[k]])
        normals = np.vstack([normals, [-m[1] / np.linalg.norm(m), m[0] / np.linalg.norm(m)]])

    def at(lat, dz):
        xy = samples + lat * normals
        return np.column_stack([xy, np.full(len(xy), zc + dz)])

    # Interior: the centreline keeps >= 0.735 m (inner half width 0.75 m, polygon corners cost < 1 cm).
    assert sdf(sub, at(0.0, 0.0)).min() > 0.735
    for lat, dz in itertools.product((-0.4, 0.4), (-0.4, 0.4)):
        assert sdf(sub, at(lat, dz)).min() > 0.33  # the 0.33 m drone fits 0.4 m off-centre both ways
    # Walls: just outside the inner width / height is inside geometry everywhere, joints included.
    for lat in (-(w2 + 0.02), w2 + 0.02, -(w2 + t / 2), w2 + t / 2):
        for dz in np.linspace(-h2, h2, 7):
            assert sdf(sub, at(lat, dz)).max() < 1e-9, (lat, dz)  # inside, or on a face at the corners
    for dz in (-(h2 + 0.02), h2 + 0.02):
        for lat in np.linspace(-w2, w2, 7):
            assert sdf(sub, at(lat, dz)).max() < 1e-9, (lat, dz)


def test_pipe_is_the_only_passage_through_its_wall():
    g = course("static").geometry
    y, z = np.meshgrid(np.linspace(-4.49, 4.49, 181), np.linspace(0.01, 3.99, 81), indexing="ij")
    pts = np.column_stack([np.full(y.size, 32.0), y.ravel(), z.ravel()])
    d = sdf(g, pts)
    y_pipe = -2.0 + 2 * 3.5 * (1 - math.cos(math.radians(35)))
    in_pipe = (np.abs(pts[:, 1] - y_pipe) < 0.75) & (np.abs(pts[:, 2] - 1.5) < 0.75)
    assert np.all(d[~in_pipe] < 0.01)   # blocked (or on a face) everywhere else
    assert d[in_pipe].max() > 0.7       # open in the pipe


def test_stairs_and_slab_are_the_only_way_up():
    c = course("unknown")
    g = c.geometry
    steps = [i for i, n in enumerate(g.names) if n == "staircase"]
    assert len(steps) == 16 and all(g.semantic[i] == SEM_FLOOR for i in steps)
    tops = sorted(g.center_m[i, 2] + g.half_m[i, 2] for i in steps)
    np.testing.assert_allclose(tops, 3.7 * np.arange(1, 17) / 16)
    for i in steps:  # just above a tread is free, just below is solid
        top = g.center_m[i] + [0, 0, g.half_m[i, 2]]
        assert sdf(g, top + [0, 0, 0.01])[0] > 0 and sdf(g, top - [0, 0, 0.01])[0] < 0
    # At slab height every point is solid except the stairwell above the stairs.
    x, y = np.meshgrid(np.linspace(0.01, 31.99, 161), np.linspace(-5.99, 5.99, 61), indexing="ij")
    pts = np.column_stack([x.ravel(), y.ravel(), np.full(x.size, 3.6)])
    d = sdf(g, pts)
    well = (pts[:, 0] > 23.3) & (pts[:, 0] < 28.6) & (np.abs(pts[:, 1]) < 1.4)
    assert np.all(d[~well] < 0.01) and np.any(d[well] > 0.3)
    assert c.goal.region.lo_m[2] > 3.7 and c.start.region.hi_m[2] < 3.5


def test_tree_and_room_helpers():
    rows = P.tree((1.0, 2.0, 0.5), 0.15, 1.5, 3.5, 1.0, layers=2)
    assert [r.kind for r in rows] == [KIND_CYL] * 3
    assert rows[0].color == P.COLOR_TRUNK and rows[1].color == rows[2].color == P.COLOR_CROWN
    g = Geometry.from_rows(rows)
    assert sdf(g, [1.0, 2.0, 0.5 + 3.5 + 0.2])[0] == pytest.approx(0.2)     # above the crown top
    assert sdf(g, [1.0 + 1.0 + 0.3, 2.0, 0.5 + 1.6])[0] == pytest.approx(0.3)  # beside the lower crown
    assert sdf(g, [1.0 + 0.5, 2.0, 0.5 + 0.7])[0] == pytest.approx(0.35)      # beside the trunk, under the crown
    walls = Geometry.from_rows(P.boundary_walls((0, -1, 0), (4, 1, 3), 0.2))
    inner = np.array([[0.0, 0, 1.5], [4.0, 0, 1.5], [2.0, -1.0, 1.5], [2.0, 1.0, 1.5], [0.0, 1.0, 1.0]])
    np.testing.assert_allclose(sdf(walls, inner), 0.0, atol=1e-12)           # inner faces are the bounds
    assert sdf(walls, [2.0, 0.0, 1.5])[0] == pytest.approx(1.0)
    slab = Geometry.from_rows(P.slab((0, 0), (10, 6), 3.5, 3.7, [((2, 1), (5, 3)), ((7, 2), (9, 5))]))
    assert all(r.semantic == SEM_FLOOR for r in P.slab((0, 0), (1, 1), 0, 1))
    area = float(np.sum(4 * slab.half_m[:, 0] * slab.half_m[:, 1]))
    assert area == pytest.approx(60 - 6 - 6)
    assert sdf(slab, [3.5, 2.0, 3.6])[0] == pytest.approx(1.0) and sdf(slab, [6.0, 2.0, 3.6])[0] < 0
    assert P.ceiling((0, 0), (1, 1), 3.0)[0].semantic == SEM_CEILING
    assert P.floor_slab((0, 0), (1, 1), 0.0)[0].center_m[2] + P.floor_slab((0, 0), (1, 1), 0.0)[0].half_m[2] == 0.0


def test_primitive_argument_errors_name_the_argument():
    with pytest.raises(ValueError, match=r"windows\[0\]: .*not inside the wall"):
        P.window_wall((0, 0), 2.0, 0.0, 0.2, 3.0, 0.0, [P.Window(0.8, 0.6, 1.0, 2.0)])
    with pytest.raises(ValueError, match="strand_m 0.2 must be < pitch_m 0.1"):
        P.net((0, 0), 1.0, 0.0, 0.0, 1.0, 0.1, 0.2)
    with pytest.raises(ValueError, match=r"sections\[0\]\.radius_m"):
        P.pipe((0, 0), 0.0, 1.0, [P.PipeSection(angle_rad=1.0, radius_m=0.6)])
    with pytest.raises(ValueError, match="size_m\\[1\\] must be"):
        P.box_element((0, 0, 0), (1, 0, 1))


def test_sign_h_face_convention():
    r = P.sign((5.0, 1.0, 1.5), 1.2, 1.0, 0.1, math.radians(180))[0]
    assert r.texture == TEX_GOAL_H and r.semantic == SEM_GOAL and r.half_m == (0.05, 0.6, 0.5)
    # Local -x of a sign yawed 180 deg points along world +x: it faces a drone flying along -x.
    assert -math.cos(r.yaw_rad) == pytest.approx(1.0)


# ----------------------------------------------------------------------------- broken files

BASE = {
    "name": "t",
    "bounds": {"lo": [0, -2, 0], "hi": [10, 2, 3]},
    "elements": [
        {"type": "floor", "name": "floor"},
        {"type": "boundary_walls", "name": "walls"},
        {"type": "box", "name": "block", "center": [5, 1, 1.5], "size": [1, 2, 3]},
        {"type": "window_wall", "name": "ww", "center": [7, 0], "length": 4, "yaw_deg": 90, "height": 3,
         "windows": [{"offset": -1, "width": 1.2, "z_bottom": 1, "z_top": 2.2}]},
        {"type": "sign", "name": "sign", "center": [9.95, 0, 1.5], "width": 1, "height": 1},
    ],
    "movers": [{"name": "m", "elements": ["block"], "axis": [0, 1, 0], "limits": [-1, 0], "step": 0.5}],
    "areas": [{"name": "a1", "lo": [0, -2, 0], "hi": [5, 2, 3]}, {"name": "a2", "lo": [5, -2, 0], "hi": [10, 2, 3]}],
    "start": {"lo": [0.7, -0.3, 1.2], "hi": [1.3, 0.3, 1.8]},
    "goal": {"lo": [8.5, -0.5, 1.0], "hi": [9.3, 0.5, 2.0]},
    "route": [[1, 0, 1.5], [5, -1, 1.5], [7, -1, 1.6], [8.9, 0, 1.5]],
}


def _write(tmp_path, doc, fname="broken.yaml"):
    p = tmp_path / fname
    p.write_text(doc if isinstance(doc, str) else yaml.safe_dump(doc))
    return p


def test_base_case_loads_with_movers(tmp_path):
    c = load_course(_write(tmp_path, BASE, "ok.yaml"))
    g = c.geometry
    assert c.movers[0].s0_m == 0.0 and c.movers[0].axis == (0.0, 1.0, 0.0)
    assert {g.names[i] for i in np.flatnonzero(g.mover == 0)} == {"block"} and np.sum(g.mover >= 0) == 1
    assert c.source == str(tmp_path / "ok.yaml")


def _set(doc, path, value):
    cur = doc
    for k in path[:-1]:
        cur = cur[k]
    if value is KeyError:
        del cur[path[-1]]
    else:
        cur[path[-1]] = value


BROKEN = [
    # (what to change, value, key path in the message, problem in the message)
    (("elements", 2, "type"), "boxx", "elements[2].type", "unknown element type"),
    (("elements", 2, "sise"), [1, 1, 1], "elements[2].sise", "unknown key"),
    (("elements", 2, "size"), KeyError, "elements[2].size", "missing required key"),
    (("elements", 2, "size", 1), -1.0, "elements[2].size[1]", "must be > 0"),
    (("elements", 2, "size", 2), 0, "elements[2].size[2]", "must be > 0"),
    (("elements", 2, "size"), [1, 2], "elements[2].size", "expected a list of 3 numbers"),
    (("elements", 2, "center", 0), "five", "elements[2].center[0]", "expected a number"),
    (("elements", 3, "windows", 0, "offset"), -1.7, "elements[3].windows[0]", "outside the wall"),
    (("elements", 3, "windows", 0, "z_top"), 0.5, "elements[3].windows[0].z_top", "must be > z_bottom"),
    (("elements", 4, "name"), "block", "elements[4].name", "duplicate element name"),
    (("start",), {"lo": [4.7, 0.7, 1.2], "hi": [5.3, 1.3, 1.8]}, "start", "drone radius"),   # inside the block
    (("start",), {"lo": [0.7, -0.3, 1.2], "hi": [1.3, 0.3, 1.8]}, None, None),                # (valid, control)
    (("goal",), {"lo": [8.5, -0.5, 1.0], "hi": [10.5, 0.5, 2.0]}, "goal", "outside the bounds"),
    (("route", 1), [5, 0.5, 1.5], "route[1]", "inside element 'block'"),
    (("route", 0), [2, 0, 1.5], "route[0]", "not inside the start region"),
    (("movers", 0, "elements", 0), "nope", "movers[0].elements[0]", "unknown element 'nope'"),
    (("movers", 0, "limits"), [-1, 1], "movers[0].limits", "leaves the bounds"),
    (("movers", 0, "limits"), [0, 1, 2], "movers[0].limits", "expected a list of 2 numbers"),
    (("areas", 1, "hi", 0), 11, "areas[1]", "out of the bounds"),
    (("bounds", "hi", 2), -1, "bounds.hi[2]", "must be > lo[2]"),
    (("colour",), 1, "colour", "unknown key"),
    (("route",), KeyError, "route", "missing required key"),
]


@pytest.mark.parametrize("change, value, key, problem", BROKEN)
def test_broken_file_names_file_key_and_problem(tmp_path, change, value, key, problem):
    doc = copy.deepcopy(BASE)
    _set(doc, change, value)
    p = _write(tmp_path, doc)
    if key is None:
        load_course(p)
        return
    with pytest.raises(CourseError) as e:
        load_course(p)
    msg = str(e.value)
    assert "broken.yaml" in msg and f": {key}: " in msg and problem in msg, msg


def test_start_within_drone_radius_is_rejected(tmp_path):
    doc = copy.deepcopy(BASE)
    # Start centre 0.2 m in front of the block's -x face (x = 4.5): outside it, but closer than 0.33 m.
    doc["start"] = {"lo": [4.0, 0.8, 1.2], "hi": [4.6, 1.2, 1.8]}
    doc["route"][0] = [4.3, 1.0, 1.5]
    with pytest.raises(CourseError, match=r"broken\.yaml: start: .*0\.200 m from element 'block'.*drone radius"):
        load_course(_write(tmp_path, doc))


def test_yaml_syntax_include_and_cycles(tmp_path):
    with pytest.raises(CourseError, match=r"bad\.yaml: YAML syntax error"):
        load_course(_write(tmp_path, "name: [unclosed\n", "bad.yaml"))
    with pytest.raises(CourseError, match="no such course file"):
        load_course(tmp_path / "missing.yaml")
    _write(tmp_path, BASE, "base.yaml")
    child = {"include": "base.yaml", "name": "child",
             "elements": [{"type": "box", "name": "extra", "center": [3, -1.5, 0.5], "size": [0.4, 0.4, 1]}]}
    c = load_course(_write(tmp_path, child, "child.yaml"))
    assert c.name == "child" and c.geometry.names[-1] == "extra" and "block" in c.geometry.names
    # An error in an included element names the included file and its own index.
    bad = copy.deepcopy(BASE)
    bad["elements"][2]["size"] = [1, -2, 3]
    _write(tmp_path, bad, "base.yaml")
    with pytest.raises(CourseError, match=r"base\.yaml: elements\[2\]\.size\[1\]: must be > 0"):
        load_course(tmp_path / "child.yaml")
    _write(tmp_path, {"include": "b.yaml", "name": "a"}, "a.yaml")
    _write(tmp_path, {"include": "a.yaml", "name": "b"}, "b.yaml")
    with pytest.raises(CourseError, match="include cycle"):
        load_course(tmp_path / "a.yaml")


EXTRA = [
    # (an element appended as elements[5], key path, problem)
    ({"type": "pipe", "start": [2, 0], "z": 1.5, "sections": [{"arc_deg": 30, "radius": 0.5}]},
     "elements[5].sections[0].radius", "would fold"),
    ({"type": "pipe", "start": [2, 0], "z": 1.5, "sections": [{"arc_deg": 0, "radius": 2}]},
     "elements[5].sections[0].arc_deg", "must not be 0"),
    ({"type": "pipe", "start": [2, 0], "z": 1.5, "sections": []}, "elements[5].sections", "non-empty list"),
    ({"type": "stairs", "start": [2, 0], "z_from": 1, "z_to": 1, "steps": 3, "tread": 0.3, "width": 1},
     "elements[5].z_to", "must be > z_from"),
    ({"type": "stairs", "start": [2, 0], "z_from": 0, "z_to": 1, "steps": 2.5, "tread": 0.3, "width": 1},
     "elements[5].steps", "expected an integer"),
    ({"type": "tree", "base": [2, 1], "crown_bottom": 2, "crown_top": 1.5, "crown_radius": 0.5},
     "elements[5].crown_top", "must be > crown_bottom"),
    ({"type": "net", "center": [2, 0], "length": 1, "height": 1, "pitch": 0.1, "strand": 0.2},
     "elements[5].strand", "must be < pitch"),
    ({"type": "slab", "lo": [0, 0], "hi": [2, 2], "z_bottom": 2, "z_top": 2.2,
      "openings": [{"lo": [1, 1], "hi": [3, 1.5]}]}, "elements[5].openings[0]", "not inside the slab"),
    ({"type": "box", "center": [2, 1, 1], "size": [1, 1, 1], "color": [0, 300, 0]}, "elements[5].color[1]", "<= 255"),
    ({"type": "box", "center": [2, 1, 1], "size": [1, True, 1]}, "elements[5].size[1]", "expected a number"),
    ({"name": "x", "center": [2, 1, 1]}, "elements[5].type", "missing required key"),
]


@pytest.mark.parametrize("element, key, problem", EXTRA)
def test_broken_element_names_file_key_and_problem(tmp_path, element, key, problem):
    doc = copy.deepcopy(BASE)
    doc["elements"].append(element)
    with pytest.raises(CourseError) as e:
        load_course(_write(tmp_path, doc))
    msg = str(e.value)
    assert "broken.yaml" in msg and f": {key}: " in msg and problem in msg, msg


def test_broken_movers_and_route_follow(tmp_path):
    doc = copy.deepcopy(BASE)
    doc["movers"].append({"name": "m2", "elements": ["block"], "axis": [0, 0, 1], "limits": [0, 0.1], "step": 0.1})
    with pytest.raises(CourseError, match=r"broken\.yaml: movers\[1\]\.elements\[0\]: .*already moves with mover 'm'"):
        load_course(_write(tmp_path, doc))
    doc = copy.deepcopy(BASE)
    doc["movers"][0]["axis"] = [0, 0, 0]
    with pytest.raises(CourseError, match=r"broken\.yaml: movers\[0\]\.axis: must not be the zero vector"):
        load_course(_write(tmp_path, doc))
    doc = copy.deepcopy(BASE)
    doc["movers"][0]["s0"] = 0.5
    with pytest.raises(CourseError, match=r"broken\.yaml: movers\[0\]\.s0: must lie within limits"):
        load_course(_write(tmp_path, doc))
    doc = copy.deepcopy(BASE)
    doc["route"].insert(1, {"follow": "block"})
    with pytest.raises(CourseError, match=r"broken\.yaml: route\[1\]\.follow: 'block' is not a pipe element"):
        load_course(_write(tmp_path, doc))
    doc = {"include": "nowhere.yaml", "name": "x"}
    with pytest.raises(CourseError, match=r"broken\.yaml: include: cannot read .*nowhere\.yaml"):
        load_course(_write(tmp_path, doc))
