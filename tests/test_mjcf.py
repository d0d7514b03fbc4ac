"""MJCF export and the MuJoCo depth reference, checked against closed-form geometry.

Truth here never comes from scannav's own camera: ray directions are written
out by hand from docs/conventions.md for a few fixed drone attitudes, and hit
distances are planes / circles solved on paper.
"""

from __future__ import annotations

import math
import os

import mujoco
import numpy as np
import pytest

from scannav.config import CameraConfig
from scannav.world.course import Area, Course, Goal, Mover, Region, Start
from scannav.world.geometry import SEM_CEILING, SEM_FLOOR, Geometry, box, cylinder
from scannav.world.mjcf import MjRayCaster, course_to_mjcf, export_mjcf, geometry_to_mjcf

CFG = CameraConfig(width_px=64, height_px=48, hfov_deg=90.0, max_range_m=10.0, mount_pos_body_m=(0.1, 0.0, 0.0))


def _rz(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _pixel_rays_opt(cfg: CameraConfig) -> np.ndarray:
    """(H, W, 3) optical-frame rays with z = 1, written from the conventions (not from scannav)."""
    f = cfg.width_px / (2 * math.tan(math.radians(cfg.hfov_deg) / 2))
    u = (np.arange(cfg.width_px) + 0.5 - cfg.width_px / 2) / f
    v = (np.arange(cfg.height_px) + 0.5 - cfg.height_px / 2) / f
    uu, vv = np.meshgrid(u, v)
    return np.stack([uu, vv, np.ones_like(uu)], axis=-1)


def _geom():
    rows = [
        box((6.0, 0.0, 1.0), (0.5, 2.0, 1.0), 0.0, color=(200, 10, 10), name="wall"),
        box((3.0, -4.0, 0.5), (0.3, 0.7, 0.5), 0.7, name="crate"),
        box((-2.0, 3.0, 2.0), (1.0, 0.2, 0.4), -2.5, name="crate"),
        cylinder((2.0, 2.0, 1.5), 0.25, 1.5, color=(0, 255, 0), name="pole"),
        cylinder((4.0, -1.0, 1.0), 0.4, 1.0, mover=0, name=""),
        box((0.0, 0.0, -0.05), (10.0, 10.0, 0.05), 0.0, semantic=SEM_FLOOR, name="floor"),
        box((0.0, 0.0, 3.05), (10.0, 10.0, 0.05), 0.0, semantic=SEM_CEILING, name="ceiling"),
    ]
    return Geometry.from_rows(rows)


def _course(geometry: Geometry, **kw) -> Course:
    args = dict(
        name="unit", bounds=Region((-10, -10, 0), (10, 10, 3)), geometry=geometry,
        areas=(Area("a1", Region((-10, -10, 0), (0, 10, 3))), Area("a2", Region((0, -10, 0), (10, 10, 3)))),
        start=Start(Region((-1.0, -0.5, 1.0), (-0.5, 0.5, 1.2)), yaw_rad=0.3),
        goal=Goal(Region((8, -1, 0.5), (9, 1, 2.5))),
        movers=(Mover("m0", (0.0, 1.0, 0.0), -1.0, 1.0, 0.2),),
        route_m=np.array([[-0.75, 0.0, 1.1], [4.0, 0.0, 1.1], [8.5, 0.0, 1.5]]),
    )
    args.update(kw)
    return Course(**args)


def test_export_loads_with_sizes_positions_yaw_colours_names():
    g = _geom()
    off = np.array([[0.0, 0.8, -0.1]])
    m = mujoco.MjModel.from_xml_string(geometry_to_mjcf(g, off))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    assert m.ngeom == g.n
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, i) for i in range(m.ngeom)]
    assert len(set(names)) == g.n and all(names)
    assert {"wall", "pole", "floor", "ceiling"} <= set(names)
    assert sum(nm.startswith("crate") for nm in names) == 2
    # Every primitive centre is distinct in this fixture: match compiled geoms by position.
    for i in range(g.n):
        pos = g.center_m[i] + (off[g.mover[i]] if g.mover[i] >= 0 else 0.0)
        j = int(np.argmin(np.linalg.norm(d.geom_xpos - pos, axis=1)))
        np.testing.assert_allclose(d.geom_xpos[j], pos, atol=1e-9)
        np.testing.assert_allclose(m.geom_rgba[j], [*(g.color[i] / 255.0), 1.0], atol=1e-6)
        if g.names[i]:
            assert names[j].startswith(g.names[i])
        if g.kind[i] == 0:
            assert m.geom_type[j] == mujoco.mjtGeom.mjGEOM_BOX
            np.testing.assert_allclose(m.geom_size[j], g.half_m[i], atol=1e-9)
            # A box rotated by yaw about z: its local x axis is (cos yaw, sin yaw, 0).
            np.testing.assert_allclose(d.geom_xmat[j].reshape(3, 3), _rz(g.yaw_rad[i]), atol=1e-9)
        else:
            assert m.geom_type[j] == mujoco.mjtGeom.mjGEOM_CYLINDER
            np.testing.assert_allclose(m.geom_size[j, :2], [g.half_m[i, 0], g.half_m[i, 2]], atol=1e-9)
            np.testing.assert_allclose(d.geom_xmat[j].reshape(3, 3), np.eye(3), atol=1e-9)


def test_course_export_has_markers_but_no_extra_geoms():
    g = _geom()
    c = _course(g)
    m = mujoco.MjModel.from_xml_string(course_to_mjcf(c))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    assert m.ngeom == g.n and m.nmocap == 1 + 1 and m.nlight >= 1 and m.ncam >= 1
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "start_marker")
    np.testing.assert_allclose(d.site_xpos[sid], c.start.region.center_m, atol=1e-9)
    gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "goal_region")
    np.testing.assert_allclose(d.site_xpos[gid], c.goal.region.center_m, atol=1e-9)


def test_box_face_depth_is_constant_plane_distance():
    # Drone at (0, 0, 1) looking along +x: the wall's near face is the plane
    # x = 5.5, perpendicular to the optical axis, so every pixel that sees it
    # reads z-depth 5.5 - 0.1 (camera mount) = 5.4 exactly.
    g = Geometry.from_rows([box((6.0, 0.0, 1.0), (0.5, 2.0, 1.0))])
    depth = MjRayCaster(g, CFG).render_depth(np.array([0.0, 0.0, 1.0]), np.eye(3))
    assert depth.shape == (CFG.height_px, CFG.width_px) and depth.dtype == np.float32
    rays = _pixel_rays_opt(CFG)
    # Identity attitude: optical (x, y, z) -> world (z, -x, -y).
    t = 5.4
    hit_y, hit_z = -rays[..., 0] * t, 1.0 - rays[..., 1] * t
    on_face = (np.abs(hit_y) < 2.0 - 1e-3) & (np.abs(hit_z - 1.0) < 1.0 - 1e-3)
    assert on_face.sum() > 100 and (~on_face).sum() > 100
    np.testing.assert_allclose(depth[on_face], 5.4, atol=1e-4)
    # Outside the face the ray misses everything (nothing else in the scene).
    off_face = (np.abs(hit_y) > 2.0 + 1e-3) | (np.abs(hit_z - 1.0) > 1.0 + 1e-3)
    assert np.all(depth[off_face] == CFG.max_range_m)


def test_cylinder_depth_matches_circle_intersection_when_yawed():
    # Drone yawed +90 deg (facing +y): optical (x, y, z) -> world (x, z, -y).
    # Cylinder axis at (0.3, 4, *) radius 0.5, z in [0, 2]; camera at (0, 0.1, 1).
    g = Geometry.from_rows([cylinder((0.3, 4.0, 1.0), 0.5, 1.0)])
    depth = MjRayCaster(g, CFG).render_depth(np.array([0.0, 0.0, 1.0]), _rz(math.pi / 2))
    rays = _pixel_rays_opt(CFG)
    dx, dy, dz = rays[..., 0], rays[..., 2], -rays[..., 1]
    ox, oy = 0.0 - 0.3, 0.1 - 4.0
    a, b, c = dx**2 + dy**2, 2 * (ox * dx + oy * dy), ox**2 + oy**2 - 0.25
    disc = b**2 - 4 * a * c
    t = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)  # ray parameter = z-depth since optical z = 1
    z_hit = 1.0 + dz * t
    hit = (disc > 1e-3) & (z_hit > 0.01) & (z_hit < 1.99)
    assert hit.sum() > 50
    np.testing.assert_allclose(depth[hit], t[hit], atol=1e-4)
    miss = (disc < -1e-3)
    assert miss.sum() > 100 and np.all(depth[miss] == CFG.max_range_m)


def test_straight_ahead_centre_pixels_and_image_orientation():
    # Cylinder straight ahead: the two centre columns look 0.5 px off axis; the
    # closed form depth there is the near root of the circle equation.
    cfg = CameraConfig(width_px=64, height_px=64, hfov_deg=90.0, max_range_m=10.0)
    g = Geometry.from_rows([
        cylinder((5.1, 0.0, 1.0), 0.5, 1.0),
        box((3.1, 2.0, 2.5), (0.2, 0.5, 0.2)),  # up and to the left of the axis
    ])
    depth = MjRayCaster(g, cfg).render_depth(np.array([0.0, 0.0, 1.0]), np.eye(3))
    f = 32.0  # 64 / (2 tan 45 deg)
    u = 0.5 / f  # the pixel at column 32 looks 0.5 px right, i.e. world -y
    # Ray (1, -u) * t from the camera at x = 0.1: hit (t, -u t) on circle centre (5.1,0)-0.1.
    a, b, c = 1 + u**2, -2 * 5.0, 25.0 - 0.25
    t = (-b - math.sqrt(b * b - 4 * a * c)) / (2 * a)
    assert depth[32, 32] == pytest.approx(t, abs=1e-4)
    assert depth[32, 31] == pytest.approx(t, abs=1e-4)  # symmetric
    # The box is up and left: it appears at small v (rows, y down) and small u (x right).
    # (The cylinder is at least 4.5 m away, the box at most 3.3 m.)
    rows, cols = np.nonzero(depth < 4.0)
    assert len(rows) > 0 and rows.max() < 32 and cols.max() < 32
    # Its near face x = 2.9 is perpendicular to the axis: z-depth 2.8 on many pixels, none nearer.
    assert depth.min() == pytest.approx(2.8, abs=1e-4)
    assert np.sum(np.abs(depth - 2.8) < 1e-4) > 20


def test_mount_pitch_down_and_range_limit():
    # Mount pitched 90 deg down over a floor top at z = 0: every pixel reads the height.
    cfg = CameraConfig(width_px=16, height_px=16, max_range_m=10.0, mount_pos_body_m=(0.0, 0.0, 0.0),
                       mount_pitch_down_deg=90.0)
    floor = Geometry.from_rows([box((0.0, 0.0, -0.5), (50.0, 50.0, 0.5))])
    np.testing.assert_allclose(MjRayCaster(floor, cfg).render_depth(np.array([1.0, 2.0, 2.0]), np.eye(3)), 2.0,
                               atol=1e-5)
    # Pitched up instead: the floor is behind the optical axis, nothing in view.
    up = CameraConfig(width_px=16, height_px=16, mount_pos_body_m=(0.0, 0.0, 0.0), mount_pitch_down_deg=-90.0)
    assert np.all(MjRayCaster(floor, up).render_depth(np.array([1.0, 2.0, 2.0]), np.eye(3)) == 10.0)
    # A wall face just inside range at z-depth 9.95: corner rays are ~17 m long, must still hit.
    wall = Geometry.from_rows([box((10.5, 0.0, 0.0), (0.5, 50.0, 50.0))])
    np.testing.assert_allclose(MjRayCaster(wall, CFG).render_depth(np.array([-0.05, 0.0, 0.0]), np.eye(3)), 9.95,
                               atol=1e-4)
    # A small cube near the image corner at z-depth 9.5: its ray is ~14 m long, beyond
    # max_range as a length, so a cutoff taken as ray length = max_range would drop it.
    corner = Geometry.from_rows([box((0.1 + 9.8, -0.85 * 9.8, -0.55 * 9.8), (0.3, 0.3, 0.3))])
    d_corner = MjRayCaster(corner, CFG).render_depth(np.zeros(3), np.eye(3))
    assert d_corner.min() == pytest.approx(9.5, abs=1e-4)
    rows, cols = np.nonzero(d_corner < 10.0)
    assert rows.min() > CFG.height_px / 2 and cols.min() > CFG.width_px / 2  # low right
    # Just beyond range (z-depth 10.05): exactly max_range.
    far = MjRayCaster(wall, CFG).render_depth(np.array([-0.15, 0.0, 0.0]), np.eye(3))
    assert np.all(far == CFG.max_range_m)


def test_mover_offsets_move_geoms():
    g = Geometry.from_rows([box((6.0, 0.0, 1.0), (0.5, 20.0, 20.0), mover=0),
                            box((9.0, 0.0, 1.0), (0.5, 20.0, 20.0))])
    caster = MjRayCaster(g, CFG)
    pos = np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(caster.render_depth(pos, np.eye(3)), 5.4, atol=1e-4)
    np.testing.assert_allclose(caster.render_depth(pos, np.eye(3), np.array([[-1.25, 3.0, 0.0]])), 4.15, atol=1e-4)
    # Moved behind the static wall: the static wall at 8.5 - 0.1 is seen.
    np.testing.assert_allclose(caster.render_depth(pos, np.eye(3), np.array([[4.0, 0.0, 0.0]])), 8.4, atol=1e-4)
    np.testing.assert_allclose(caster.render_depth(pos, np.eye(3), None), 5.4, atol=1e-4)
    assert np.all(caster.last_primitive == 0)
    # A mover taken far outside where every primitive started is still seen
    # (regression: moving geoms via model.geom_pos left MuJoCo's BVH stale).
    small = Geometry.from_rows([box((6.0, 0.0, 1.0), (0.5, 0.5, 0.5), mover=0),
                                box((7.0, 0.0, 1.0), (0.5, 0.5, 0.5))])
    c2 = MjRayCaster(small, CFG)
    d2 = c2.render_depth(pos, _rz(math.pi / 2), np.array([[-6.0, 6.0, 0.0]]))  # mover now at (0, 6, 1)
    assert d2.min() == pytest.approx(6.0 - 0.5 - 0.1, abs=1e-4)
    assert np.all(c2.last_primitive[d2 < 10.0] == 0)
    with pytest.raises(ValueError, match="mover_offsets_m"):
        caster.render_depth(pos, np.eye(3), np.zeros((1, 2)))
    with pytest.raises(ValueError, match="pos_world_m"):
        caster.render_depth(np.zeros(2), np.eye(3))


def test_export_is_atomic_and_refuses_bad_paths_and_courses(tmp_path, monkeypatch):
    course = _course(_geom())
    out = tmp_path / "course.xml"
    assert export_mjcf(course, out) == out
    assert os.listdir(tmp_path) == ["course.xml"]  # no temp files left
    m = mujoco.MjModel.from_xml_path(str(out))
    assert m.ngeom == course.geometry.n
    before = out.read_text()

    with pytest.raises(ValueError, match="does not exist"):
        export_mjcf(course, tmp_path / "missing" / "course.xml")
    assert not (tmp_path / "missing").exists()
    with pytest.raises(ValueError, match="directory"):
        export_mjcf(course, tmp_path)

    # Invalid courses: nothing written, the old file untouched.
    bad_movers = _course(_geom(), movers=())
    with pytest.raises(ValueError, match="mover"):
        export_mjcf(bad_movers, out)
    bad_route = _course(_geom(), route_m=np.zeros((1, 3)))
    with pytest.raises(ValueError, match="route_m"):
        export_mjcf(bad_route, out)
    with pytest.raises(ValueError, match="offsets_m"):
        export_mjcf(course, out, offsets_m=np.zeros((0, 3)))
    assert out.read_text() == before and os.listdir(tmp_path) == ["course.xml"]

    # A failure at the rename step removes the temp file and leaves the target alone.
    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(ValueError, match="disk full"):
        export_mjcf(course, out, offsets_m=np.array([[0.0, 0.5, 0.0]]))
    assert out.read_text() == before and os.listdir(tmp_path) == ["course.xml"]
