"""Onboard RGB-D camera: closed-form depth, culled == brute force, batching, goal sign, errors.

Truth comes from outside the ray caster: plane / circle equations solved here
with numpy along *normalised* world rays and projected on the optical axis,
the brute-force path (every primitive for every ray) for the culling, and hand
projections for the goal sign. Run this file as a script for a timing snippet.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from scannav.config import CameraConfig
from scannav.sensors.camera import (Camera, Frame, camera_pose_world, intrinsics, ray_dirs_optical,
                                    rot_body_optical)
from scannav.world.geometry import SEM_FLOOR, TEX_GOAL_H, Geometry, box, cylinder

CFG = CameraConfig()


def rot_z(yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(pitch):
    c, s = math.cos(pitch), math.sin(pitch)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_x(roll):
    c, s = math.cos(roll), math.sin(roll)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def unit_rays_world(pos, rot, cfg=CFG):
    """Optical centre (3,), unit world rays (H, W, 3) and optical axis (3,), from the conventions."""
    o = pos + rot @ np.asarray(cfg.mount_pos_body_m)
    r_wo = rot @ rot_body_optical(cfg)
    u = (np.arange(cfg.width_px) + 0.5 - cfg.cx_px) / cfg.fx_px
    v = (np.arange(cfg.height_px) + 0.5 - cfg.cy_px) / cfg.fy_px
    opt = np.stack(np.broadcast_arrays(u[None, :], v[:, None], 1.0), axis=-1)
    d = opt @ r_wo.T
    return o, d / np.linalg.norm(d, axis=-1, keepdims=True), r_wo[:, 2]


def zdepth(s, d, axis):
    """z-depth of the point at distance s along unit ray d."""
    return s * (d @ axis)


def render_both(cam, pos, rot, offs=None):
    """Culled and brute-force frames; asserts they are identical and returns the culled one."""
    a = cam.render_one(pos, rot, offs, with_ids=True)
    b = cam.render_one(pos, rot, offs, with_ids=True, brute_force=True)
    assert np.array_equal(a.depth_m, b.depth_m)
    assert np.array_equal(a.rgb, b.rgb)
    assert np.array_equal(a.prim_id, b.prim_id)
    return a


# ----------------------------------------------------------------- frames
def test_intrinsics_and_rays_follow_the_conventions():
    cfg = CameraConfig(width_px=64, height_px=48, hfov_deg=90.0)
    k = intrinsics(cfg)
    assert k[0, 0] == pytest.approx(32.0) and k[1, 1] == pytest.approx(32.0)
    assert (k[0, 2], k[1, 2]) == (32.0, 24.0)
    rays = ray_dirs_optical(cfg)
    assert rays.shape == (48, 64, 3)
    # Pixel (u=0, v=47): centre (0.5, 47.5) -> ((0.5-32)/32, (47.5-24)/32, 1).
    np.testing.assert_allclose(rays[47, 0], [-31.5 / 32, 23.5 / 32, 1.0])
    # Re-projection through K lands on the pixel centre.
    uvw = rays @ k.T
    np.testing.assert_allclose(uvw[10, 20, :2], [20.5, 10.5])


def test_optical_frame_and_mount_pitch():
    r0 = rot_body_optical(CameraConfig())
    np.testing.assert_allclose(r0 @ [0, 0, 1], [1, 0, 0], atol=1e-15)   # optical z = body x
    np.testing.assert_allclose(r0 @ [1, 0, 0], [0, -1, 0], atol=1e-15)  # optical x = -body y
    np.testing.assert_allclose(r0 @ [0, 1, 0], [0, 0, -1], atol=1e-15)  # optical y = -body z
    r30 = rot_body_optical(CameraConfig(mount_pitch_down_deg=30.0))
    np.testing.assert_allclose(r30 @ [0, 0, 1], [math.cos(math.pi / 6), 0, -0.5], atol=1e-15)
    assert np.linalg.det(r30) == pytest.approx(1.0)


def test_camera_pose_world_single_and_batched():
    cfg = CameraConfig(mount_pos_body_m=(0.1, 0.0, -0.05), mount_pitch_down_deg=10.0)
    pos = np.array([[1.0, 2.0, 3.0], [-1.0, 0.5, 1.0]])
    rot = np.stack([rot_z(0.7) @ rot_y(0.1), rot_z(-2.0) @ rot_x(0.2)])
    o, r = camera_pose_world(pos, rot, cfg)
    for b in range(2):
        o1, r1 = camera_pose_world(pos[b], rot[b], cfg)
        np.testing.assert_allclose(o[b], o1)
        np.testing.assert_allclose(r[b], r1)
        np.testing.assert_allclose(o1, pos[b] + rot[b] @ [0.1, 0.0, -0.05])
        np.testing.assert_allclose(r1 @ [0, 0, 1], rot[b] @ rot_body_optical(cfg) @ [0, 0, 1])


# ----------------------------------------------------------- closed form
FLOOR = box((0, 0, -0.05), (200, 200, 0.05), semantic=SEM_FLOOR)


@pytest.mark.parametrize("height, pitch_deg, mount_deg, yaw", [(1.5, 0.0, 0.0, 0.0), (2.0, 20.0, 0.0, 0.8),
                                                               (0.7, 10.0, 25.0, -2.5)])
def test_floor_plane_depth_matches_the_plane_equation(height, pitch_deg, mount_deg, yaw):
    cfg = CameraConfig(mount_pitch_down_deg=mount_deg, max_range_m=12.0)
    cam = Camera(Geometry.from_rows([FLOOR]), cfg)
    pos = np.array([3.0, -1.0, height])
    rot = rot_z(yaw) @ rot_y(math.radians(pitch_deg))
    f = render_both(cam, pos, rot)
    o, d, axis = unit_rays_world(pos, rot, cfg)
    with np.errstate(divide="ignore"):
        s = np.where(d[..., 2] < 0, -o[2] / d[..., 2], np.inf)   # plane z = 0
    want = np.minimum(zdepth(s, d, axis), cfg.max_range_m)
    want[~np.isfinite(s)] = cfg.max_range_m
    assert (want < cfg.max_range_m).any() and (want == cfg.max_range_m).any()
    np.testing.assert_allclose(f.depth_m[0], want, atol=1e-4, rtol=0)
    assert np.array_equal(f.prim_id[0] == 0, want < cfg.max_range_m)


def box_depth_planes(o, d, axis, center, half, yaw):
    """Independent ray/box hit: nearest hit among the six face rectangles (plane + in-face test)."""
    rz = rot_z(yaw)
    best = np.full(d.shape[:-1], np.inf)
    for k in range(3):
        for sgn in (-1.0, 1.0):
            n = sgn * rz[:, k]
            p0 = center + n * half[k]
            with np.errstate(divide="ignore", invalid="ignore"):
                s = ((p0 - o) @ n) / (d @ n)
                hit = o + s[..., None] * d
                local = (hit - center) @ rz
            others = [j for j in range(3) if j != k]
            inside = np.all(np.abs(local[..., others]) <= np.asarray(half)[others] + 1e-12, axis=-1)
            ok = inside & (s > 0) & np.isfinite(s)
            best = np.where(ok & (s < best), s, best)
    return zdepth(best, d, axis)


@pytest.mark.parametrize("yaw, center", [(0.0, (5.0, 0.3, 1.2)), (0.5, (4.0, -0.5, 1.0)), (2.2, (6.0, 1.0, 0.5))])
def test_box_depth_matches_face_planes(yaw, center):
    half = (0.5, 1.5, 1.0)
    cam = Camera(Geometry.from_rows([box(center, half, yaw)]), CFG)
    pos, rot = np.array([0.0, 0.0, 1.0]), rot_z(0.05)
    f = render_both(cam, pos, rot)
    o, d, axis = unit_rays_world(pos, rot)
    want = np.minimum(box_depth_planes(o, d, axis, np.array(center), half, yaw), CFG.max_range_m)
    assert (want < CFG.max_range_m).sum() > 100
    np.testing.assert_allclose(f.depth_m[0], want, atol=1e-4, rtol=0)


def test_box_face_straight_ahead_reads_its_distance():
    # Face x = 4.5, spanning y in [-2, 2], z in [-1, 3]; optical centre at (0.1, 0, 1).
    cam = Camera(Geometry.from_rows([box((5, 0, 1), (0.5, 2, 2))]), CFG)
    f = render_both(cam, np.array([0.0, 0, 1]), np.eye(3))
    rays = ray_dirs_optical(CFG)
    on_face = (np.abs(rays[..., 0] * 4.4) <= 2) & (np.abs(rays[..., 1] * 4.4) <= 2)
    assert 0 < on_face.sum() < on_face.size
    np.testing.assert_allclose(f.depth_m[0][on_face], 4.4, atol=1e-5)
    assert np.all(f.depth_m[0][~on_face] == CFG.max_range_m)


def test_axis_aligned_rays_at_odd_resolution():
    """Odd sizes put rays exactly along world axes (zero direction components)."""
    cfg = CameraConfig(width_px=65, height_px=49, mount_pos_body_m=(0.0, 0.0, 0.0))
    g = Geometry.from_rows([FLOOR, cylinder((0, 0, 1), 1.0, 1.0), box((6, 0, 1), (0.5, 1, 1))])
    cam = Camera(g, cfg)
    rays = ray_dirs_optical(cfg)
    # Straight down from z = 5 (exact matrix: body x -> world -z): disc top at z = 2, floor at 0.
    down = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    f = render_both(cam, np.array([0.0, 0, 5]), down)
    on_disc = np.hypot(rays[..., 0] * 3, rays[..., 1] * 3) <= 1
    assert on_disc[24, 32] and not on_disc.all()
    np.testing.assert_allclose(f.depth_m[0], np.where(on_disc, 3.0, 5.0), atol=1e-5)
    # Level, looking along +x at the box (face x = 5.5) from (3, 0, 1), past the cylinder.
    f = render_both(cam, np.array([3.0, 0, 1]), np.eye(3))
    o, d, axis = unit_rays_world(np.array([3.0, 0, 1]), np.eye(3), cfg)
    want = np.minimum(box_depth_planes(o, d, axis, np.array([6.0, 0, 1]), (0.5, 1, 1), 0.0), cfg.max_range_m)
    hit = want < cfg.max_range_m
    np.testing.assert_allclose(f.depth_m[0][hit], want[hit], atol=1e-4)
    assert np.all(f.prim_id[0][hit] == 2)


def test_vertical_cylinder_depth_matches_ray_circle_intersection():
    c, radius = np.array([4.0, 0.7, 0.0]), 0.6
    cam = Camera(Geometry.from_rows([cylinder(c, radius, 50.0)]), CFG)   # taller than the view
    pos, rot = np.array([0.0, 0.0, 1.0]), rot_z(0.1) @ rot_y(0.2)
    f = render_both(cam, pos, rot)
    o, d, axis = unit_rays_world(pos, rot)
    # |(o + s d - c)_xy| = r: a s^2 + b s + cc = 0 with the textbook formula.
    q = (o - c)[:2]
    a = d[..., 0] ** 2 + d[..., 1] ** 2
    b = 2 * (d[..., :2] @ q)
    cc = q @ q - radius ** 2
    disc = b * b - 4 * a * cc
    with np.errstate(invalid="ignore"):
        s = (-b - np.sqrt(disc)) / (2 * a)
    ok = (disc >= 0) & (s > 0)
    want = np.where(ok, zdepth(np.where(ok, s, 0), d, axis), CFG.max_range_m)
    assert ok.sum() > 100 and (~ok).sum() > 100
    np.testing.assert_allclose(f.depth_m[0], np.minimum(want, CFG.max_range_m), atol=1e-4, rtol=0)


def test_range_cut_is_on_z_depth_and_no_hit_reads_max_range():
    cfg = CameraConfig(max_range_m=5.0)
    # Wall plane x = 5.1 seen from x = 0 (optical centre at 0.1): z-depth exactly 5.0 would be
    # the limit; at x = 5.05 everything is inside range, at x = 5.2 nothing is.
    for wall_x, inside in ((5.05, True), (5.2, False)):
        cam = Camera(Geometry.from_rows([box((wall_x + 1.0, 0, 0), (1.0, 50, 50))]), cfg)
        f = render_both(cam, np.zeros(3), np.eye(3))
        if inside:
            np.testing.assert_allclose(f.depth_m, wall_x - 0.1, atol=1e-5)
            assert np.all(f.prim_id == 0)
        else:
            assert np.all(f.depth_m == np.float32(5.0)) and np.all(f.prim_id == -1)
            assert np.all(f.rgb == (135, 206, 235))


def test_optical_centre_inside_a_solid_reads_zero_depth():
    cam = Camera(Geometry.from_rows([box((0, 0, 1), (1, 1, 1))]), CFG)
    f = render_both(cam, np.array([0.0, 0.0, 1.0]), np.eye(3))
    assert np.all(f.depth_m == 0.0) and np.all(f.prim_id == 0)


def test_mover_offset_moves_the_primitive():
    cam = Camera(Geometry.from_rows([box((5, 0, 1), (0.5, 2, 2), mover=0)]), CFG)
    d0 = render_both(cam, np.array([0.0, 0, 1]), np.eye(3)).depth_m[0, 32, 32]
    d1 = render_both(cam, np.array([0.0, 0, 1]), np.eye(3), np.array([[1.0, 0, 0]])).depth_m[0, 32, 32]
    assert d0 == pytest.approx(4.4, abs=1e-5) and d1 == pytest.approx(5.4, abs=1e-5)


# ---------------------------------------------------- culling == brute force
def course_like(rng, n_small=200, n_movers=3):
    """Random ~300-primitive scene resembling a course in a 40 x 10 x 4 m hall."""
    rows = [box((20, 0, -0.05), (20, 5, 0.05), semantic=SEM_FLOOR), box((20, 0, 4.05), (20, 5, 0.05)),
            box((20, 5.05, 2), (20, 0.05, 2)), box((20, -5.05, 2), (20, 0.05, 2)),
            box((-0.05, 0, 2), (0.05, 5, 2)), box((40.05, 0, 2), (0.05, 5, 2))]
    for x in (8.0, 24.0):   # window walls: four boxes around a hole
        rows += [box((x, -3.5, 2), (0.1, 1.5, 2)), box((x, 3.5, 2), (0.1, 1.5, 2)),
                 box((x, 0, 0.5), (0.1, 2, 0.5)), box((x, 0, 3.5), (0.1, 2, 0.5))]
    for x, mv in ((14.0, 0), (30.0, 1)):   # nets of thin strands, moving
        rows += [box((x, 0, 0.2 + 0.18 * k), (0.01, 5, 0.01), mover=mv) for k in range(20)]
        rows += [cylinder((x, -4.8 + 0.4 * k, 2), 0.01, 2, mover=mv) for k in range(25)]
    rows.append(box((39.5, 0, 2), (0.05, 1, 1), texture=TEX_GOAL_H))
    for _ in range(n_small):
        c = (rng.uniform(1, 39), rng.uniform(-4.5, 4.5), rng.uniform(0.2, 3.5))
        col = tuple(int(v) for v in rng.integers(30, 255, 3))
        mv = int(rng.integers(-1, n_movers)) if rng.random() < 0.2 else -1
        if rng.random() < 0.5:
            rows.append(box(c, tuple(rng.uniform(0.05, 0.6, 3)), rng.uniform(-np.pi, np.pi), color=col, mover=mv))
        else:
            rows.append(cylinder(c, rng.uniform(0.03, 0.4), rng.uniform(0.1, 1.5), color=col, mover=mv))
    return Geometry.from_rows(rows)


def random_poses(rng, n):
    pos = np.column_stack([rng.uniform(0.5, 39, n), rng.uniform(-4.5, 4.5, n), rng.uniform(0.3, 3.7, n)])
    rot = np.stack([rot_z(rng.uniform(-np.pi, np.pi)) @ rot_y(rng.uniform(-0.4, 0.4)) @ rot_x(rng.uniform(-0.4, 0.4))
                    for _ in range(n)])
    return pos, rot


@pytest.fixture(scope="module")
def scene():
    rng = np.random.default_rng(7)
    g = course_like(rng)
    return g, Camera(g, CameraConfig(mount_pitch_down_deg=5.0)), rng


def test_culled_equals_brute_force_on_a_random_course(scene):
    g, cam, rng = scene
    assert 290 <= g.n <= 320
    pos, rot = random_poses(rng, 48)
    offs = rng.uniform(-1.5, 1.5, (48, g.n_movers, 3))
    a = cam.render(pos, rot, offs, with_ids=True)
    b = cam.render(pos, rot, offs, with_ids=True, brute_force=True)
    assert np.array_equal(a.depth_m, b.depth_m)
    assert np.array_equal(a.rgb, b.rgb)
    assert np.array_equal(a.prim_id, b.prim_id)
    # The scene is busy: many different primitives seen, few pixels see nothing.
    assert len(np.unique(a.prim_id)) > 100 and (a.prim_id < 0).mean() < 0.5


def test_culled_equals_brute_force_for_any_attitude(scene):
    """Uniformly random rotations (upside down, looking straight up or down) and exact axis views."""
    g, cam, rng = scene
    q, r = np.linalg.qr(rng.normal(size=(40, 3, 3)))
    rot = q * np.sign(np.diagonal(r, axis1=1, axis2=2))[:, None, :]
    rot[np.linalg.det(rot) < 0] *= -1.0
    down = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    rot = np.concatenate([rot, [down, down.T, np.eye(3), rot_z(math.pi / 2)]])
    pos, _ = random_poses(rng, len(rot))
    offs = rng.uniform(-1.5, 1.5, (len(rot), g.n_movers, 3))
    a = cam.render(pos, rot, offs, with_ids=True)
    b = cam.render(pos, rot, offs, with_ids=True, brute_force=True)
    assert np.array_equal(a.depth_m, b.depth_m) and np.array_equal(a.prim_id, b.prim_id)
    assert np.array_equal(a.rgb, b.rgb)


def test_batch_render_equals_single_renders_and_is_deterministic(scene):
    g, cam, rng = scene
    pos, rot = random_poses(rng, 20)
    offs = rng.uniform(-1, 1, (20, g.n_movers, 3))
    batch = cam.render(pos, rot, offs, with_ids=True)
    for b in (0, 7, 19):
        one = cam.render_one(pos[b], rot[b], offs[b], with_ids=True)
        assert np.array_equal(one.depth_m[0], batch.depth_m[b])
        assert np.array_equal(one.rgb[0], batch.rgb[b])
        assert np.array_equal(one.prim_id[0], batch.prim_id[b])
    few = cam.render(pos[:3], rot[:3], offs[:3], with_ids=True)
    assert np.array_equal(few.depth_m, batch.depth_m[:3]) and np.array_equal(few.rgb, batch.rgb[:3])
    again = cam.render(pos, rot, offs, with_ids=True)
    for name in ("depth_m", "rgb", "prim_id"):
        assert getattr(again, name).tobytes() == getattr(batch, name).tobytes()
    out = Frame(np.zeros_like(batch.depth_m), np.zeros_like(batch.rgb), np.zeros_like(batch.prim_id))
    assert cam.render(pos, rot, offs, with_ids=True, out=out) is out
    assert out.depth_m.tobytes() == batch.depth_m.tobytes() and out.rgb.tobytes() == batch.rgb.tobytes()


def test_coincident_faces_resolve_to_the_lowest_index():
    # Same front plane x = 5; the wider box (index 1) has the nearer bounding corner, so the
    # culled path visits it first: the lowest-index rule must still give box 0 where both hit.
    g = Geometry.from_rows([box((5.5, 0, 1), (0.5, 1, 1)), box((5.5, 0, 1), (0.5, 3, 1))])
    cam = Camera(g, CFG)
    f = render_both(cam, np.array([0.0, 0.0, 1.0]), rot_z(0.3))
    rays = ray_dirs_optical(CFG)
    o, d, axis = unit_rays_world(np.array([0.0, 0.0, 1.0]), rot_z(0.3))
    s = (5.0 - o[0]) / d[..., 0]
    on_box0 = (np.abs(o[1] + s * d[..., 1]) < 0.99) & (np.abs(o[2] + s * d[..., 2] - 1) < 0.99)
    assert on_box0.sum() > 50 and rays.shape[:2] == on_box0.shape
    assert np.all(f.prim_id[0][on_box0] == 0)
    assert np.any(f.prim_id[0] == 1)


def test_faces_of_a_box_are_shaded_differently():
    cam = Camera(Geometry.from_rows([box((4, 0, 1), (0.7, 0.7, 0.7), yaw_rad=math.pi / 4, color=(200, 120, 60))]), CFG)
    f = render_both(cam, np.array([0.0, 0, 2.5]), rot_y(0.3))   # sees two side faces and the top
    colours = {tuple(c) for c in f.rgb[0][f.prim_id[0] == 0]}
    assert len(colours) == 3


# ------------------------------------------------------------ goal sign
def test_goal_sign_shows_a_red_h_head_on():
    cfg = CameraConfig(mount_pos_body_m=(0.0, 0.0, 0.0))
    # Sign face (local -x) at x = 2.9, 2 m wide x 2 m tall, centred on the optical axis at z = 1.5.
    g = Geometry.from_rows([box((3.0, 0.0, 1.5), (0.1, 1.0, 1.0), texture=TEX_GOAL_H)])
    cam = Camera(g, cfg)
    f = render_both(cam, np.array([0.0, 0.0, 1.5]), np.eye(3))
    rgb = f.rgb[0].astype(int)

    def px(fu, fv):
        """Pixel showing face coordinates (fu = y / hy, fv = z / hz) of the sign."""
        y, z, dist = fu * 1.0, fv * 1.0, 2.9
        return int(cfg.cy_px - z / dist * cfg.fy_px), int(cfg.cx_px - y / dist * cfg.fx_px)

    def red(p):
        r, g_, b = rgb[p]
        return r > 150 and g_ < 60 and b < 60

    def white(p):
        return bool(np.all(rgb[p] > 150) and np.ptp(rgb[p]) < 10)

    assert red(px(0.0, 0.0)) and red(px(0.2, 0.05))                     # crossbar
    for fu in (-0.45, 0.45):
        for fv in (-0.5, -0.3, 0.3, 0.5):
            assert red(px(fu, fv)), (fu, fv)                             # the two bars
    for fv in (-0.45, 0.45):
        assert white(px(0.0, fv)) and white(px(0.15, fv))                # between the bars
    for fu, fv in ((0.8, 0.0), (-0.8, 0.5), (0.0, 0.8), (0.45, -0.8)):
        assert white(px(fu, fv)), (fu, fv)                               # outside the H
    # The red pixels form a left-right mirror-symmetric H.
    is_red = (rgb[..., 0] > 150) & (rgb[..., 1] < 60)
    assert is_red.sum() > 100
    assert np.array_equal(is_red, is_red[:, ::-1])


def test_goal_sign_other_faces_are_white():
    g = Geometry.from_rows([box((0.0, 3.0, 1.5), (1.0, 0.1, 1.0), texture=TEX_GOAL_H)])
    cam = Camera(g, CFG)
    f = render_both(cam, np.array([0.0, 0.0, 1.5]), rot_z(math.pi / 2))   # looking at its -y face
    seen = f.rgb[0][f.prim_id[0] == 0].astype(int)
    assert len(seen) > 300 and np.all(np.ptp(seen, axis=1) < 10)


# ------------------------------------------------------------ bad inputs
@pytest.mark.parametrize("args, match", [
    ((np.zeros((2, 2)), np.stack([np.eye(3)] * 2)), "pos_world_m"),
    ((np.zeros((2, 3)), np.stack([np.eye(3)] * 3)), "rot_world_body"),
    ((np.zeros((1, 3)), np.zeros((1, 3, 4))), "rot_world_body"),
    ((np.array([[0.0, np.nan, 0.0]]), np.eye(3)[None]), r"pos_world_m\[0\] is not finite"),
    ((np.zeros((1, 3)), np.full((1, 3, 3), np.inf)), r"rot_world_body\[0\] is not finite"),
    ((np.zeros((2, 3)), np.stack([np.eye(3), 2 * np.eye(3)])), r"rot_world_body\[1\] is not a rotation"),
    ((np.zeros((1, 3)), np.diag([1.0, 1.0, -1.0])[None]), "not a rotation"),
    ((np.zeros((1, 3)), np.eye(3)[None], np.zeros((1, 0, 3))), "mover_offsets_m"),
    ((np.zeros((1, 3)), np.eye(3)[None], np.full((1, 1, 3), np.nan)), r"mover_offsets_m\[0\] is not finite"),
])
def test_bad_inputs_raise_value_error_naming_the_argument(args, match):
    cam = Camera(Geometry.from_rows([box((5, 0, 1), (0.5, 2, 2), mover=0)]), CFG)
    with pytest.raises(ValueError, match=match):
        cam.render(*args)


def test_bad_single_inputs_and_out_buffers():
    cam = Camera(Geometry.from_rows([box((5, 0, 1), (0.5, 2, 2))]), CFG)
    with pytest.raises(ValueError, match="pos_world_m"):
        cam.render_one(np.zeros(2), np.eye(3))
    with pytest.raises(ValueError, match="rot_world_body"):
        cam.render_one(np.zeros(3), np.eye(2))
    good = cam.render(np.zeros((2, 3)), np.stack([np.eye(3)] * 2))
    with pytest.raises(ValueError, match="out.depth_m"):
        cam.render(np.zeros((1, 3)), np.eye(3)[None], out=good)
    with pytest.raises(ValueError, match="out.prim_id"):
        cam.render(np.zeros((2, 3)), np.stack([np.eye(3)] * 2), with_ids=True, out=good)
    with pytest.raises(ValueError, match="geometry"):
        Camera("not a geometry", CFG)


if __name__ == "__main__":
    # Timing snippet (not a test): frames/s for B = 1 and B = 16 on a random course,
    # Python overhead included. Set NUMBA_NUM_THREADS to choose the thread count.
    import time

    import numba

    rng = np.random.default_rng(0)
    g = course_like(rng)
    cam = Camera(g, CFG)
    pos, rot = random_poses(rng, 1024)
    offs = rng.uniform(-1, 1, (1024, g.n_movers, 3))
    print(f"{g.n} primitives, 64x64, threads={numba.get_num_threads()}")
    for nb in (1, 16):
        out = cam.render(pos[:nb], rot[:nb], offs[:nb])
        best = 0.0
        for rep in range(5):
            t0 = time.perf_counter()
            for k in range(0, 1024, nb):
                cam.render(pos[k:k + nb], rot[k:k + nb], offs[k:k + nb], out=out)
            best = max(best, 1024 / (time.perf_counter() - t0))
        print(f"B={nb:2d}: {best:8.0f} frames/s (best of 5 x 1024 frames)")
