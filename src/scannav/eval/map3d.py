"""Fused-depth 3-D map along a flown trajectory (paper §4.3.1; visualization only).

The paper draws its Figure 1 and Figures 19-33 with RTAB-Map fed the RGB-D
images and the simulator's odometry. With ground-truth poses there is nothing
to localise, so the map here is the plain fusion: every depth pixel is
back-projected through the pinhole model and moved to the world frame with
the drone's pose at that frame, then the cloud is voxel-downsampled (one point
per voxel: the mean position and the mean RGB colour of the points in it).
Like the paper's SLAM output, it is never used for training or control.

Back-projection (docs/conventions.md): the optical ray of pixel (u, v) is
``((u + 0.5 - cx)/fx, (v + 0.5 - cy)/fy, 1)`` and depth is z-depth, so the
optical point is ``ray * depth``; pixels reading ``max_range_m`` (no return)
are dropped. World point = ``origin_world_m + rot_world_optical @ p_optical``
with the pose from :func:`scannav.sensors.camera.camera_pose_world`.

Outputs: a PLY (binary, xyz float32 + rgb uchar), an interactive HTML (plotly,
the library inlined so it works offline) and a PNG (matplotlib 3-D scatter),
each with the trajectory drawn through the cloud.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from ..config import CameraConfig
from ..sensors.camera import camera_pose_world, ray_dirs_optical

_KEY_BITS = 21
_KEY_OFF = 1 << (_KEY_BITS - 1)
NO_RETURN_REL_TOL = 1e-6
"""A depth within this relative distance of ``max_range_m`` counts as "no return"."""


@dataclass
class PointCloud:
    """Coloured world-frame points."""

    points_world_m: np.ndarray
    """(N, 3) float64 positions, world frame, metres."""
    colors: np.ndarray
    """(N, 3) uint8 RGB."""

    def __len__(self) -> int:
        return len(self.points_world_m)


def backproject(depth_m: np.ndarray, cam: CameraConfig, pos_world_m: np.ndarray, rot_world_body: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """World points (K, 3) of the valid pixels of one z-depth image (H, W) or (H, W, 1), and the (H, W) mask."""
    d = np.asarray(depth_m, dtype=np.float64)
    if d.ndim == 3 and d.shape[2] == 1:
        d = d[:, :, 0]
    if d.shape != (cam.height_px, cam.width_px):
        raise ValueError(f"backproject: depth has shape {np.shape(depth_m)}, camera is "
                         f"{cam.height_px}x{cam.width_px}")
    valid = np.isfinite(d) & (d > 0) & (d < cam.max_range_m * (1.0 - NO_RETURN_REL_TOL))
    origin, rot_wo = camera_pose_world(pos_world_m, rot_world_body, cam)
    p_opt = ray_dirs_optical(cam)[valid] * d[valid][:, None]
    return origin + p_opt @ rot_wo.T, valid


def _pack_keys(idx: np.ndarray) -> np.ndarray:
    if idx.size and (idx.min() < -_KEY_OFF or idx.max() >= _KEY_OFF):
        raise ValueError("voxel index out of range: the cloud spans more than 2^21 voxels per axis; use a larger voxel")
    u = (idx + _KEY_OFF).astype(np.int64)
    return (u[:, 0] << (2 * _KEY_BITS)) | (u[:, 1] << _KEY_BITS) | u[:, 2]


class VoxelGrid:
    """Running per-voxel sums of positions and colours (memory bounded by the number of occupied voxels)."""

    def __init__(self, voxel_m: float):
        if not voxel_m > 0:
            raise ValueError(f"voxel_m must be > 0, got {voxel_m}")
        self.voxel_m = float(voxel_m)
        self._keys = np.empty(0, np.int64)
        self._sum_p = np.empty((0, 3))
        self._sum_c = np.empty((0, 3))
        self._count = np.empty(0)

    def add(self, points_world_m: np.ndarray, colors: np.ndarray) -> None:
        """Fold points (P, 3) with colours (P, 3) into the grid."""
        p = np.asarray(points_world_m, dtype=np.float64).reshape(-1, 3)
        c = np.asarray(colors, dtype=np.float64).reshape(-1, 3)
        if len(p) != len(c):
            raise ValueError(f"VoxelGrid.add: {len(p)} points but {len(c)} colours")
        if not len(p):
            return
        keys = np.concatenate([self._keys, _pack_keys(np.floor(p / self.voxel_m).astype(np.int64))])
        uk, inv = np.unique(keys, return_inverse=True)
        w = np.concatenate([self._count, np.ones(len(p))])
        sp, sc = np.concatenate([self._sum_p, p]), np.concatenate([self._sum_c, c])
        self._keys = uk
        self._count = np.bincount(inv, weights=w, minlength=len(uk))
        self._sum_p = np.stack([np.bincount(inv, weights=sp[:, j], minlength=len(uk)) for j in range(3)], axis=1)
        self._sum_c = np.stack([np.bincount(inv, weights=sc[:, j], minlength=len(uk)) for j in range(3)], axis=1)

    def cloud(self) -> PointCloud:
        """One point per occupied voxel: the mean position and the mean colour."""
        n = self._count[:, None]
        if not len(n):
            return PointCloud(np.empty((0, 3)), np.empty((0, 3), np.uint8))
        return PointCloud(self._sum_p / n, np.clip(np.rint(self._sum_c / n), 0, 255).astype(np.uint8))


def voxel_downsample(points_world_m: np.ndarray, colors: np.ndarray, voxel_m: float) -> PointCloud:
    """One point per voxel of side ``voxel_m`` (mean position and mean colour)."""
    g = VoxelGrid(voxel_m)
    g.add(points_world_m, colors)
    return g.cloud()


def height_colors(z_m: np.ndarray, z_lo_m: float, z_hi_m: float) -> np.ndarray:
    """(P, 3) uint8 colours from a colormap over height, for depth-only recordings."""
    import matplotlib

    t = np.clip((np.asarray(z_m) - z_lo_m) / max(z_hi_m - z_lo_m, 1e-9), 0, 1)
    return (matplotlib.colormaps["viridis"](t)[:, :3] * 255).astype(np.uint8)


def fuse_frames(depths: Sequence[np.ndarray], rgbs: Sequence[np.ndarray | None] | None,
                pos_world_m: np.ndarray, rot_world_body: np.ndarray, cam: CameraConfig,
                voxel_m: float = 0.1, chunk_frames: int = 64) -> PointCloud:
    """Fuse T depth frames taken at body poses ``pos_world_m`` (T, 3), ``rot_world_body`` (T, 3, 3).

    Colours come from the matching RGB frames; where a frame has no RGB, points are coloured by height.
    """
    pos = np.asarray(pos_world_m, dtype=np.float64).reshape(-1, 3)
    rot = np.asarray(rot_world_body, dtype=np.float64).reshape(-1, 3, 3)
    if not (len(depths) == len(pos) == len(rot)):
        raise ValueError(f"fuse_frames: {len(depths)} depth frames, {len(pos)} positions, {len(rot)} rotations")
    if rgbs is not None and len(rgbs) != len(depths):
        raise ValueError(f"fuse_frames: {len(rgbs)} RGB frames for {len(depths)} depth frames")
    grid = VoxelGrid(voxel_m)
    buf_p: list[np.ndarray] = []
    buf_c: list[np.ndarray] = []
    for t, depth in enumerate(depths):
        pts, valid = backproject(depth, cam, pos[t], rot[t])
        rgb = None if rgbs is None else rgbs[t]
        if rgb is not None:
            cols = np.asarray(rgb)[valid]
        else:
            cols = height_colors(pts[:, 2], 0.0, max(3.0, float(pos[:, 2].max()) + 1.0))
        buf_p.append(pts)
        buf_c.append(cols)
        if len(buf_p) >= chunk_frames:
            grid.add(np.concatenate(buf_p), np.concatenate(buf_c))
            buf_p, buf_c = [], []
    if buf_p:
        grid.add(np.concatenate(buf_p), np.concatenate(buf_c))
    return grid.cloud()


def fuse_episode(record, cam: CameraConfig, voxel_m: float = 0.1) -> PointCloud:
    """Fuse an :class:`~scannav.eval.episodes.EpisodeRecord` flown with ``record_frames=True``."""
    if not record.frames or len(record.rot_world_body) != len(record.frames):
        raise ValueError("fuse_episode: the episode was not recorded with record_frames=True")
    depths, rgbs, pos = [], [], []
    for rgb, depth, info in record.frames:
        if depth is None:
            raise ValueError("fuse_episode: the recording has no depth frames (fly with obs_mode 'depth' or 'rgbd')")
        depths.append(depth)
        rgbs.append(rgb)
        pos.append(info["pos_world_m"])
    return fuse_frames(depths, rgbs, np.array(pos), np.array(record.rot_world_body), cam, voxel_m)


# --------------------------------------------------------------------------- writers

def _file_mode() -> int:
    mask = os.umask(0)  # read the umask (set it back at once): new outputs get the usual permissions
    os.umask(mask)
    return 0o666 & ~mask


def _atomic(path: Path, write) -> Path:
    if not path.parent.is_dir():
        raise ValueError(f"output folder does not exist: {path.parent}")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, _file_mode())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def ply_bytes(cloud: PointCloud) -> bytes:
    """Binary little-endian PLY: ``x y z`` float32, ``red green blue`` uchar per vertex."""
    n = len(cloud)
    header = ("ply\nformat binary_little_endian 1.0\ncomment scannav fused-depth map (world frame, metres)\n"
              f"element vertex {n}\nproperty float x\nproperty float y\nproperty float z\n"
              "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n").encode("ascii")
    rec = np.empty(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "u1"), ("g", "u1"), ("b", "u1")])
    for j, k in enumerate("xyz"):
        rec[k] = cloud.points_world_m[:, j]
    for j, k in enumerate("rgb"):
        rec[k] = cloud.colors[:, j]
    return header + rec.tobytes()


def write_ply(cloud: PointCloud, path: str | Path) -> Path:
    """Write :func:`ply_bytes` atomically."""
    data = ply_bytes(cloud)
    return _atomic(Path(path), lambda tmp: Path(tmp).write_bytes(data))


def _subsample(cloud: PointCloud, max_points: int) -> PointCloud:
    if len(cloud) <= max_points:
        return cloud
    # Deterministic thinning (no RNG needed): every k-th point.
    idx = np.linspace(0, len(cloud) - 1, max_points).astype(np.int64)
    return PointCloud(cloud.points_world_m[idx], cloud.colors[idx])


def map_figure_html(cloud: PointCloud, path_world_m: np.ndarray, title: str = "fused depth map",
                    max_points: int = 150_000):
    """A plotly figure: the cloud as coloured markers and the trajectory as a line (start green, end red)."""
    import plotly.graph_objects as go

    c = _subsample(cloud, max_points)
    p = np.asarray(path_world_m, dtype=np.float64).reshape(-1, 3)
    colors = [f"rgb({r},{g},{b})" for r, g, b in c.colors]
    fig = go.Figure([
        go.Scatter3d(x=c.points_world_m[:, 0], y=c.points_world_m[:, 1], z=c.points_world_m[:, 2], mode="markers",
                     marker=dict(size=1.5, color=colors), name="map"),
        go.Scatter3d(x=p[:, 0], y=p[:, 1], z=p[:, 2], mode="lines", line=dict(color="red", width=6),
                     name="trajectory"),
        go.Scatter3d(x=p[[0, -1], 0], y=p[[0, -1], 1], z=p[[0, -1], 2], mode="markers",
                     marker=dict(size=6, color=["green", "red"]), name="start / end"),
    ])
    fig.update_layout(title=title, scene=dict(aspectmode="data", xaxis_title="x [m]", yaxis_title="y [m]",
                                              zaxis_title="z [m]"), margin=dict(l=0, r=0, t=40, b=0))
    return fig


def write_html(cloud: PointCloud, path_world_m: np.ndarray, path: str | Path, title: str = "fused depth map") -> Path:
    """Interactive HTML with plotly.js inlined (opens offline)."""
    fig = map_figure_html(cloud, path_world_m, title)
    return _atomic(Path(path), lambda tmp: fig.write_html(tmp, include_plotlyjs=True, full_html=True))


def map_figure_png(cloud: PointCloud, path_world_m: np.ndarray, title: str = "fused depth map",
                   max_points: int = 40_000):
    """A matplotlib 3-D scatter of the cloud with the trajectory; returns the figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = _subsample(cloud, max_points)
    p = np.asarray(path_world_m, dtype=np.float64).reshape(-1, 3)
    fig = plt.figure(figsize=(10, 6))
    ax = fig.add_subplot(projection="3d")
    if len(c):
        ax.scatter(*c.points_world_m.T, c=c.colors / 255.0, s=1, depthshade=False)
    ax.plot(*p.T, color="red", lw=2, label="trajectory")
    ax.scatter(*p[0], color="green", s=30)
    ax.scatter(*p[-1], color="red", s=30, marker="x")
    allp = np.concatenate([c.points_world_m, p]) if len(c) else p
    span = np.maximum(allp.max(axis=0) - allp.min(axis=0), 1e-3)
    ax.set_box_aspect(span)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(title)
    ax.view_init(elev=35, azim=-100)
    return fig


def write_png(cloud: PointCloud, path_world_m: np.ndarray, path: str | Path, title: str = "fused depth map") -> Path:
    """Write :func:`map_figure_png` atomically."""
    from .trajectory_plots import save_figure

    return save_figure(map_figure_png(cloud, path_world_m, title), path, dpi=110)


def write_map3d(cloud: PointCloud, path_world_m: np.ndarray, out_dir: str | Path, stem: str = "map3d",
                title: str = "fused depth map") -> list[Path]:
    """``<stem>.ply``, ``<stem>.html`` and ``<stem>.png`` in an existing folder."""
    out = Path(out_dir)
    return [write_ply(cloud, out / f"{stem}.ply"), write_html(cloud, path_world_m, out / f"{stem}.html", title),
            write_png(cloud, path_world_m, out / f"{stem}.png", title)]
