"""Fused-depth 3-D map (scannav.eval.map3d): back-projection by hand, fusion of a known scene, writers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from PIL import Image

from scannav.config import CameraConfig
from scannav.eval import map3d as M
from scannav.sensors.camera import Camera
from scannav.world.distance import signed_distance
from scannav.world.geometry import SEM_FLOOR, Geometry, box


def _rz(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_backproject_one_pixel_by_hand():
    cam = CameraConfig(width_px=8, height_px=6, hfov_deg=90.0, max_range_m=10.0, mount_pos_body_m=(0.1, 0.0, 0.0))
    depth = np.full((6, 8), cam.max_range_m, np.float32)   # no return everywhere ...
    depth[1, 6] = 2.0                                      # ... except pixel (u=6, v=1)
    pos = np.array([1.0, 2.0, 1.5])
    pts, valid = M.backproject(depth, cam, pos, np.eye(3))
    assert valid.sum() == 1 and valid[1, 6]
    f = 8 / (2 * math.tan(math.radians(45)))                # fx = fy = 4
    ray_x, ray_y = (6 + 0.5 - 4) / f, (1 + 0.5 - 3) / f     # optical: x right, y down, z forward
    # yaw 0: optical z = world x, optical x = -world y, optical y = -world z; mount 0.1 m ahead.
    want = pos + np.array([0.1 + 2.0, -ray_x * 2.0, -ray_y * 2.0])
    np.testing.assert_allclose(pts[0], want, atol=1e-12)
    # A 90-degree left turn maps the forward axis to +y.
    pts2, _ = M.backproject(depth, cam, pos, _rz(math.pi / 2))
    np.testing.assert_allclose(pts2[0], pos + np.array([ray_x * 2.0, 0.1 + 2.0, -ray_y * 2.0]), atol=1e-12)


def test_voxel_downsample_matches_brute_force():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-1.0, 1.0, (2000, 3))
    cols = rng.integers(0, 256, (2000, 3))
    vox = 0.25
    cloud = M.voxel_downsample(pts, cols, vox)
    groups: dict[tuple, list[int]] = {}
    for i, p in enumerate(pts):
        groups.setdefault(tuple(np.floor(p / vox).astype(int)), []).append(i)
    assert len(cloud) == len(groups)
    got = {tuple(np.floor(p / vox).astype(int)): (p, c) for p, c in zip(cloud.points_world_m, cloud.colors)}
    for key, idx in groups.items():
        p, c = got[key]
        np.testing.assert_allclose(p, pts[idx].mean(axis=0), atol=1e-12)
        np.testing.assert_array_equal(c, np.rint(cols[idx].mean(axis=0)).astype(np.uint8))
    # Adding in two halves gives the same cloud as adding at once (running sums).
    g = M.VoxelGrid(vox)
    g.add(pts[:700], cols[:700])
    g.add(pts[700:], cols[700:])
    c2 = g.cloud()
    np.testing.assert_allclose(np.sort(c2.points_world_m, axis=0), np.sort(cloud.points_world_m, axis=0), atol=1e-12)


def _scene() -> Geometry:
    return Geometry.from_rows([
        box((5.0, 0.0, -0.1), (8.0, 8.0, 0.1), semantic=SEM_FLOOR, color=(90, 90, 90)),   # floor, top at z = 0
        box((4.0, 0.3, 0.75), (0.4, 0.8, 0.75), yaw_rad=0.3, color=(200, 40, 40)),        # one yawed box
    ])


def test_fused_known_scene_lies_on_true_surfaces():
    geom = _scene()
    cam = CameraConfig(width_px=48, height_px=48, hfov_deg=90.0, max_range_m=8.0, mount_pitch_down_deg=10.0)
    camera = Camera(geom, cam)
    poses = [(np.array([0.5, 0.0, 1.2]), 0.0), (np.array([1.0, -1.0, 1.0]), 0.4), (np.array([1.5, 1.2, 1.6]), -0.3)]
    depths, rgbs = [], []
    for pos, yaw in poses:
        fr = camera.render_one(pos, _rz(yaw))
        depths.append(fr.depth_m[0])
        rgbs.append(fr.rgb[0])
    # The camera looks above the box at the sky too: those no-return pixels must not become points.
    assert any((d >= cam.max_range_m).any() for d in depths)
    vox = 0.1
    cloud = M.fuse_frames(depths, rgbs, np.array([p for p, _ in poses]), np.array([_rz(y) for _, y in poses]),
                          cam, voxel_m=vox)
    assert len(cloud) > 200
    dist, prim = signed_distance(geom, cloud.points_world_m)
    assert np.abs(dist).max() <= vox, f"max surface distance {np.abs(dist).max():.3f} m"
    on_box = prim == 1
    assert on_box.sum() > 20 and (~on_box).sum() > 20                # both surfaces were mapped
    # Colours come from the RGB frames: box points are reddish, floor points grey.
    assert cloud.colors[on_box, 0].mean() > cloud.colors[on_box, 1].mean() + 40
    floor = cloud.colors[~on_box].astype(int)
    assert np.abs(floor[:, 0] - floor[:, 1]).mean() < 15
    # Without the RGB frames the fusion still works (height colours).
    gray = M.fuse_frames(depths, None, np.array([p for p, _ in poses]), np.array([_rz(y) for _, y in poses]), cam, vox)
    np.testing.assert_allclose(gray.points_world_m, cloud.points_world_m)


def test_fuse_rejects_bad_input():
    cam = CameraConfig(width_px=8, height_px=8)
    with pytest.raises(ValueError, match="voxel_m"):
        M.VoxelGrid(0.0)
    with pytest.raises(ValueError, match="2 depth frames, 1 positions"):
        M.fuse_frames([np.ones((8, 8))] * 2, None, np.zeros((1, 3)), np.eye(3)[None], cam)
    with pytest.raises(ValueError, match="camera is 8x8"):
        M.backproject(np.ones((4, 4)), cam, np.zeros(3), np.eye(3))


def _read_ply(path):
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode()
    n = int(next(line.split()[2] for line in header.splitlines() if line.startswith("element vertex")))
    rec = np.frombuffer(data[end:], dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                                           ("r", "u1"), ("g", "u1"), ("b", "u1")])
    assert len(rec) == n and "binary_little_endian" in header
    return rec


def test_writers_ply_html_png(tmp_path):
    rng = np.random.default_rng(0)
    cloud = M.PointCloud(rng.uniform(0, 3, (500, 3)), rng.integers(0, 256, (500, 3)).astype(np.uint8))
    path = np.stack([np.linspace(0, 3, 20), np.zeros(20), np.full(20, 1.5)], axis=1)
    files = M.write_map3d(cloud, path, tmp_path, "m")
    assert [f.name for f in files] == ["m.ply", "m.html", "m.png"]
    rec = _read_ply(tmp_path / "m.ply")
    np.testing.assert_allclose(np.stack([rec["x"], rec["y"], rec["z"]], axis=1), cloud.points_world_m, atol=1e-6)
    np.testing.assert_array_equal(np.stack([rec["r"], rec["g"], rec["b"]], axis=1), cloud.colors)
    html = (tmp_path / "m.html").read_text()
    assert "trajectory" in html and len(html) > 1_000_000        # plotly.js is inlined (works offline)
    img = np.asarray(Image.open(tmp_path / "m.png").convert("RGB"), dtype=float)
    assert img.std() > 5
    fig = M.map_figure_html(cloud, path)
    assert [t.name for t in fig.data] == ["map", "trajectory", "start / end"] and len(fig.data[0].x) == 500
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.html", "m.ply", "m.png"]   # no temp files left


def test_fused_env_episode_matches_course_geometry():
    """Frames and poses recorded by fly_episode line up: the fused cloud of a real flight lies on the course."""
    from scannav.eval.episodes import fly_episode, oracle_policy
    from scannav.eval.evaluate import make_eval_env

    env = make_eval_env("tiny", obs_mode="rgbd")
    rec = fly_episode(env, oracle_policy(env), seed=0, record_frames=True)
    assert rec.success and len(rec.frames) == rec.length + 1
    tilt = [np.degrees(np.arccos(np.clip(r[2, 2], -1, 1))) for r in rec.rot_world_body]
    assert max(tilt) > 1.0                          # the attitude really tilts, so using it matters
    cloud = M.fuse_episode(rec, env.cfg.world.camera, voxel_m=0.1)
    dist, _ = signed_distance(env.course.geometry, cloud.points_world_m)
    assert len(cloud) > 500 and np.abs(dist).max() <= 0.1
