"""Onboard obstacle detector (paper §3): checked against closed-form scenes.

Depth images are built here by exact ray/box intersection, written from the
conventions (docs/conventions.md) independently of the detector and camera code:
the drone body sits at the origin of a world-aligned frame, floors, walls,
treads and clutter are axis-aligned boxes, and each pixel also returns the
exact 3-D point it sees and which box it hit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from scannav.config import CameraConfig
from scannav.env.noise import NoiseConfig, apply_noise
from scannav.perception.obstacles import (Detection, DetectorConfig, ObstacleDetector,
                                          reproject)
from scannav.sensors.camera import rot_body_optical

BIG = 100.0


def rot_rpy(roll_deg=0.0, pitch_deg=0.0, yaw_deg=0.0) -> np.ndarray:
    """rot_world_body = Rz(yaw) Ry(pitch) Rx(roll); positive pitch = nose down (FLU)."""
    r, p, y = np.radians([roll_deg, pitch_deg, yaw_deg])
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def body_from_optical(pitch_down_deg: float) -> np.ndarray:
    """Columns = optical x, y, z axes in the body frame, straight from the conventions."""
    c, s = math.cos(math.radians(pitch_down_deg)), math.sin(math.radians(pitch_down_deg))
    x_o = [0.0, -1.0, 0.0]        # image right = body right (-y)
    y_o = [-s, 0.0, -c]           # image down = body down, tilted with the axis
    z_o = [c, 0.0, -s]            # optical axis = forward, pitched down
    return np.array([x_o, y_o, z_o]).T


def floor(z_top):
    return (np.array([-BIG, -BIG, z_top - 1.0]), np.array([BIG, BIG, z_top]))


def render(cam: CameraConfig, rot_wb: np.ndarray, boxes):
    """Exact z-depth (H, W) float32, hit box index (-1 = none) and hit points (H, W, 3)."""
    h, w = cam.height_px, cam.width_px
    f = w / (2 * math.tan(math.radians(cam.hfov_deg) / 2))
    uu, vv = np.meshgrid((np.arange(w) + 0.5 - w / 2) / f, (np.arange(h) + 0.5 - h / 2) / f)
    rays = np.stack([uu, vv, np.ones_like(uu)], axis=-1)
    d = rays @ (rot_wb @ body_from_optical(cam.mount_pitch_down_deg)).T  # optical z = 1 -> s = z-depth
    c = rot_wb @ np.asarray(cam.mount_pos_body_m)
    best = np.full((h, w), np.inf)
    label = np.full((h, w), -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        for k, (lo, hi) in enumerate(boxes):
            t1, t2 = (lo - c) / d, (hi - c) / d
            tmin = np.minimum(t1, t2).max(axis=-1)
            tmax = np.maximum(t1, t2).min(axis=-1)
            hit = (tmax >= tmin) & (tmin > 0) & (tmin < best)
            best[hit] = tmin[hit]
            label[hit] = k
    far = best >= cam.max_range_m
    label[far] = -1
    depth = np.where(far, cam.max_range_m, best).astype(np.float32)
    pts = c + best[..., None] * d
    return depth, label, pts


def box_distance(lo, hi):
    """Closed-form distance from the origin to an axis-aligned box."""
    return float(np.linalg.norm(np.clip(0.0, lo, hi)))


CAM = CameraConfig()


# ---------------------------------------------------------------- geometry

@pytest.mark.parametrize("pitch", [0.0, 20.0, -10.0])
def test_rot_body_optical_matches_conventions(pitch):
    cam = CameraConfig(mount_pitch_down_deg=pitch)
    np.testing.assert_allclose(rot_body_optical(cam), body_from_optical(pitch), atol=1e-12)


@pytest.mark.parametrize("mount_pitch", [0.0, 15.0])
def test_reproject_matches_exact_points(mount_pitch):
    cam = CameraConfig(mount_pitch_down_deg=mount_pitch, mount_pos_body_m=(0.12, -0.03, 0.05))
    rot = rot_rpy(7.0, -5.0, 40.0)
    boxes = [floor(-1.1), (np.array([2.0, -0.5, -1.1]), np.array([2.6, 0.4, 0.5]))]
    depth, label, pts = render(cam, rot, boxes)
    got, vu = reproject(depth, rot, cam)
    valid = label >= 0
    assert len(got) == valid.sum() > 0
    want = pts[vu[:, 0], vu[:, 1]]
    z = depth[vu[:, 0], vu[:, 1]].astype(np.float64)
    # float32 depth: relative error ~ 6e-8 of the range.
    np.testing.assert_allclose(got, want, atol=1e-6 * z.max() * 4)


# ---------------------------------------------------------------- ground plane

@pytest.mark.parametrize("roll,pitch,yaw,height,mount", [
    (0.0, 0.0, 0.0, 1.0, 0.0),
    (10.0, -8.0, 30.0, 1.3, 0.0),
    (-12.0, 12.0, -70.0, 0.6, 10.0),
    (5.0, 20.0, 110.0, 2.2, 0.0),
])
def test_tilted_floor_with_clutter_and_outliers(roll, pitch, yaw, height, mount):
    cam = CameraConfig(mount_pitch_down_deg=mount)
    rot = rot_rpy(roll, pitch, yaw)
    fwd = rot[:, 0]
    # Clutter in front of the drone whatever the yaw: boxes standing on the floor and a wall.
    boxes = [floor(-height)]
    for k, (dist, lat, hgt) in enumerate([(2.0, 0.6, 0.5), (3.0, -1.0, 1.5), (4.5, 0.2, 3.0)]):
        ctr = dist * fwd[:2] + lat * np.array([-fwd[1], fwd[0]])
        boxes.append((np.array([ctr[0] - 0.3, ctr[1] - 0.3, -height]),
                      np.array([ctr[0] + 0.3, ctr[1] + 0.3, -height + hgt])))
    wall_c = 6.0 * fwd[:2]
    boxes.append((np.array([wall_c[0] - 0.2, wall_c[1] - 0.2, -height]) - [3, 3, 0],
                  np.array([wall_c[0] + 0.2, wall_c[1] + 0.2, 3.0]) + [3, 3, 0]))
    depth, label, _ = render(cam, rot, boxes)
    # Gross outliers: 5% of pixels read a random depth.
    rng = np.random.default_rng(3)
    mask = rng.random(depth.shape) < 0.05
    depth[mask] = rng.uniform(0.3, 9.0, mask.sum()).astype(np.float32)
    assert (label == 0).mean() > 0.05
    det = ObstacleDetector(cam, seed=1).detect(depth, rot)
    assert isinstance(det, Detection)
    assert det.floor_found
    tilt = math.degrees(math.acos(min(1.0, det.floor_normal_world @ [0, 0, 1])))
    assert tilt < 1.0
    assert abs(det.floor_height_m - height) < 0.02


def test_floor_removed_and_distance_is_to_the_nearest_obstacle():
    cam = CameraConfig()
    rot = rot_rpy(4.0, 6.0, 0.0)
    height = 1.2
    wall = (np.array([3.0, -BIG, -height]), np.array([3.3, BIG, 3.0]))
    box = (np.array([1.6, 0.5, -height]), np.array([2.1, 1.3, 0.4]))  # nearest face at drone height
    depth, label, pts = render(cam, rot, [floor(-height), wall, box])
    det = ObstacleDetector(cam, seed=0).detect(depth, rot)
    assert det.floor_found
    obstacle = label >= 1
    truth = np.linalg.norm(pts[obstacle], axis=-1).min()
    assert abs(det.min_distance_m - truth) < 2e-3
    # ... and the sampled minimum is the box's closed-form distance within a pixel footprint.
    analytic = box_distance(*box)
    assert analytic - 1e-9 <= truth < analytic + 0.03
    assert det.min_distance_m > 1.0 and not det.collision
    # Every obstacle pixel clearly off the floor is counted; no floor pixel is.
    tol = 0.03 + 0.006 * depth.astype(np.float64) ** 2
    clear = obstacle & (pts[..., 2] > -height + tol)
    assert clear.sum() <= det.n_obstacle_points <= obstacle.sum()


def test_floor_only_has_no_obstacles():
    rot = rot_rpy(3.0, 25.0, 10.0)
    depth, label, _ = render(CAM, rot, [floor(-0.8)])
    assert (label == 0).mean() > 0.3
    det = ObstacleDetector(CAM).detect(depth, rot)
    assert det.floor_found and det.n_obstacle_points == 0
    assert det.min_distance_m == math.inf and not det.collision


def test_close_obstacle_is_a_collision_and_threshold_is_configurable():
    rot = rot_rpy()
    box = (np.array([0.4, -0.5, -1.0]), np.array([0.8, 0.5, 0.5]))
    depth, _, _ = render(CAM, rot, [floor(-1.0), box])
    det = ObstacleDetector(CAM).detect(depth, rot)
    assert det.collision and 0.4 <= det.min_distance_m < 0.42  # default threshold 0.45 m
    det2 = ObstacleDetector(CAM, DetectorConfig(threshold_m=0.35)).detect(depth, rot)
    assert not det2.collision and det2.min_distance_m == det.min_distance_m


@pytest.mark.parametrize("roll,pitch", [(0.0, 0.0), (10.0, 5.0), (-15.0, -10.0)])
def test_wall_only_means_no_floor(roll, pitch):
    rot = rot_rpy(roll, pitch, 0.0)
    wall = (np.array([1.0, -BIG, -BIG]), np.array([1.5, BIG, BIG]))
    depth, label, pts = render(CAM, rot, [wall])
    assert (label == 0).all()
    det = ObstacleDetector(CAM).detect(depth, rot)
    assert not det.floor_found
    assert np.isnan(det.floor_height_m) and np.isnan(det.floor_normal_world).all()
    assert det.n_obstacle_points == depth.size
    assert abs(det.min_distance_m - np.linalg.norm(pts, axis=-1).min()) < 1e-4
    assert det.min_distance_m >= 1.0


def test_looking_up_at_a_ceiling_means_no_floor():
    rot = rot_rpy(0.0, -60.0, 0.0)  # nose up: every ray climbs
    ceiling = (np.array([-BIG, -BIG, 2.0]), np.array([BIG, BIG, 3.0]))
    depth, label, _ = render(CAM, rot, [floor(-1.0), ceiling])
    assert (label == 1).all()
    det = ObstacleDetector(CAM).detect(depth, rot)
    assert not det.floor_found and det.n_obstacle_points == depth.size


def test_empty_view_is_infinite_distance():
    depth = np.full((64, 64), CAM.max_range_m, dtype=np.float32)
    det = ObstacleDetector(CAM).detect(depth, np.eye(3))
    assert not det.floor_found and det.n_obstacle_points == 0 and det.min_distance_m == math.inf


def _strided(mask, s=2):
    return mask[::s, ::s].sum()


def test_staircase_up_picks_the_plane_under_the_drone():
    """Drone 3 m above tread A (x < 2); the higher tread B (1 m up) ahead has more points."""
    rot = rot_rpy(0.0, 20.0, 0.0)
    tread_a = floor(-3.0)
    tread_b = (np.array([2.0, -BIG, -3.0]), np.array([BIG, BIG, -2.0]))
    depth, label, pts = render(CAM, rot, [tread_a, tread_b])
    top_b = (label == 1) & (pts[..., 2] > -2.0 - 1e-9)
    riser = (label == 1) & ~top_b
    # Plain consensus would pick B: it covers more of the RANSAC grid than A.
    assert _strided(top_b) > 1.5 * _strided(label == 0) > 30
    for max_planes in (1, 2):
        det = ObstacleDetector(CAM, DetectorConfig(max_floor_planes=max_planes)).detect(depth, rot)
        assert det.floor_found
        assert abs(det.floor_height_m - 3.0) < 0.02
    # With two floor planes both treads go and only the riser remains (its
    # top and bottom rows lie within the inlier tolerance of the treads).
    assert riser.sum() - 4 * 64 <= det.n_obstacle_points <= riser.sum()
    riser_d = np.linalg.norm(pts[riser], axis=-1).min()
    assert abs(det.min_distance_m - riser_d) < 0.1


def test_staircase_down_picks_the_upper_floor():
    """Drone 1 m above a landing that ends at x = 0.5; the storey below (3 m down) fills the view."""
    rot = rot_rpy(0.0, 30.0, 0.0)
    landing = (np.array([-BIG, -BIG, -2.0]), np.array([0.5, BIG, -1.0]))
    lower = floor(-4.0)
    depth, label, _ = render(CAM, rot, [landing, lower])
    assert _strided(label == 1) > 1.5 * _strided(label == 0) > 30
    det = ObstacleDetector(CAM).detect(depth, rot)
    assert det.floor_found and abs(det.floor_height_m - 1.0) < 0.02


def test_floor_found_when_it_is_a_small_share_of_the_points():
    rot = rot_rpy(0.0, 0.0, 0.0)
    wall = (np.array([1.8, -BIG, -1.0]), np.array([2.0, BIG, BIG]))
    pillar = (np.array([0.9, -0.4, -1.0]), np.array([1.2, 0.1, BIG]))
    depth, label, _ = render(CAM, rot, [floor(-1.0), wall, pillar])
    share = (label == 0).mean()
    assert share < 0.15
    for seed in range(20):
        det = ObstacleDetector(CAM, seed=seed).detect(depth, rot)
        assert det.floor_found and abs(det.floor_height_m - 1.0) < 0.02


def test_attitude_error_is_absorbed_by_the_refit():
    true_rot = rot_rpy(0.0, 5.0, 0.0)
    believed = rot_rpy(2.5, 5.0, 0.0)  # the estimator is 2.5 degrees off in roll
    depth, _, _ = render(CAM, true_rot, [floor(-1.2)])
    det = ObstacleDetector(CAM).detect(depth, believed)
    assert det.floor_found
    # Points share the body frame: the floor normal seen with the wrong attitude.
    want = believed @ true_rot.T @ np.array([0.0, 0.0, 1.0])
    ang = math.degrees(math.acos(min(1.0, det.floor_normal_world @ want)))
    assert ang < 0.3
    assert abs(det.floor_height_m - 1.2) < 0.02
    assert det.n_obstacle_points < 0.01 * depth.size


def test_noisy_depth_with_dropouts():
    rot = rot_rpy(3.0, 8.0, 0.0)
    wall = (np.array([3.0, -BIG, -1.0]), np.array([3.2, BIG, BIG]))
    depth, _, pts = render(CAM, rot, [floor(-1.0), wall])
    b = 8
    rgb = np.zeros((b, 64, 64, 3), np.uint8)
    noisy, _ = apply_noise(np.repeat(depth[None], b, 0), rgb, NoiseConfig(enabled=True, depth_dropout_prob=0.03),
                           np.random.default_rng(0), max_range_m=CAM.max_range_m)
    assert (noisy == 0).mean() > 0.02
    res = ObstacleDetector(CAM).detect_batch(noisy, np.repeat(rot[None], b, 0))
    assert res.floor_found.all()
    tilt = np.degrees(np.arccos(np.clip(res.floor_normal_world[:, 2], -1, 1)))
    assert (tilt < 1.5).all()
    assert (np.abs(res.floor_height_m - 1.0) < 0.03).all()
    # Dropouts (0) are ignored: otherwise they would sit at the camera, 0.1 m away.
    assert (np.abs(res.min_distance_m - 3.0) < 0.1).all() and not res.collision.any()


# ---------------------------------------------------------------- API

def _frames(n, seed=0):
    rng = np.random.default_rng(seed)
    depths, rots = [], []
    for _ in range(n):
        rot = rot_rpy(*rng.uniform(-12, 12, 2), rng.uniform(-180, 180))
        fwd = rot[:, 0]
        ctr = rng.uniform(0.8, 4.0) * fwd[:2]
        box = (np.array([ctr[0] - 0.3, ctr[1] - 0.3, -1.0]), np.array([ctr[0] + 0.3, ctr[1] + 0.3, 1.0]))
        depth, _, _ = render(CAM, rot, [floor(-rng.uniform(0.4, 2.0)), box])
        depth += rng.normal(0, 0.01, depth.shape).astype(np.float32)  # hypotheses then matter
        depths.append(np.clip(depth, 0, CAM.max_range_m))
        rots.append(rot)
    return np.stack(depths), np.stack(rots)


def _as_tuple(res):
    return (res.min_distance_m, res.collision, res.floor_found, res.floor_normal_world,
            res.floor_height_m, res.n_obstacle_points)


def test_batch_equals_single_frames_and_is_deterministic():
    depths, rots = _frames(6)
    batch = ObstacleDetector(CAM, seed=11).detect_batch(depths, rots)
    single_det = ObstacleDetector(CAM, seed=11)
    singles = [single_det.detect(depths[b], rots[b]) for b in range(6)]
    for b, s in enumerate(singles):
        f = batch.frame(b)
        assert f.min_distance_m == s.min_distance_m and f.n_obstacle_points == s.n_obstacle_points
        assert f.floor_found == s.floor_found and f.collision == s.collision
        np.testing.assert_array_equal(f.floor_normal_world, s.floor_normal_world)
        assert f.floor_height_m == s.floor_height_m or (np.isnan(f.floor_height_m) and np.isnan(s.floor_height_m))
    again = ObstacleDetector(CAM, seed=11).detect_batch(depths, rots)
    for x, y in zip(_as_tuple(batch), _as_tuple(again)):
        np.testing.assert_array_equal(x, y)
    # A passed Generator replaces the detector's own stream.
    det = ObstacleDetector(CAM, seed=99)
    via_rng = det.detect_batch(depths, rots, rng=np.random.default_rng(11))
    for x, y in zip(_as_tuple(batch), _as_tuple(via_rng)):
        np.testing.assert_array_equal(x, y)
    assert batch.floor_found.all()


def test_bad_inputs_raise():
    det = ObstacleDetector(CAM)
    good = np.full((64, 64), 5.0, np.float32)
    with pytest.raises(ValueError, match="depth_m"):
        det.detect(good[None], np.eye(3))
    with pytest.raises(ValueError, match="depth_m"):
        det.detect(np.ones((32, 64), np.float32), np.eye(3))
    for bad in (np.nan, np.inf, -1.0):
        d = good.copy()
        d[3, 4] = bad
        with pytest.raises(ValueError, match="depth_m"):
            det.detect(d, np.eye(3))
    with pytest.raises(ValueError, match="depth_m"):
        det.detect(good.astype(np.int32), np.eye(3))
    with pytest.raises(ValueError, match="rot_world_body"):
        det.detect(good, np.eye(4))
    with pytest.raises(ValueError, match="rot_world_body"):
        det.detect(good, 2 * np.eye(3))
    with pytest.raises(ValueError, match="rot_world_body"):
        det.detect(good, np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="rot_world_body"):
        det.detect(good, np.full((3, 3), np.nan))
    rots = np.stack([np.eye(3)] * 3)
    rots[2, 0, 0] = 1.1
    with pytest.raises(ValueError, match=r"rot_world_body\[2\]"):
        det.detect_batch(np.stack([good] * 3), rots)
    bad_b = np.stack([good] * 3)
    bad_b[1, 5, 5] = np.nan
    with pytest.raises(ValueError, match=r"depth_m\[1\]"):
        det.detect_batch(bad_b, np.stack([np.eye(3)] * 3))
    with pytest.raises(ValueError, match="rot_world_body"):
        det.detect_batch(np.stack([good] * 3), np.stack([np.eye(3)] * 2))
    with pytest.raises(ValueError, match="depth_m"):
        det.detect_batch(good, np.eye(3))


@pytest.mark.parametrize("kw", [dict(threshold_m=0.0), dict(n_hypotheses=0), dict(inlier_tol_m=-0.01),
                                dict(max_normal_tilt_deg=50.0), dict(min_floor_inliers=2),
                                dict(max_floor_planes=5, max_plane_candidates=4),
                                dict(ransac_stride_px=1.5), dict(min_floor_share=1.5),
                                dict(inlier_tol_quad_per_m=float("nan"))])
def test_config_validation(kw):
    with pytest.raises(ValueError, match="DetectorConfig"):
        DetectorConfig(**kw)
