"""Onboard obstacle detection from the depth image (paper §3, §6, Algorithm 1).

SCAN does not ask the simulator whether the drone collided: it computes the
collision signal on board so that training can continue on a real drone.
Following the paper (Algorithm 1, "Process the depth frame"):

1. re-project the depth image to 3-D points with the intrinsics and the
   drone's attitude (:func:`reproject`);
2. find the ground plane with RANSAC, constrained by the known gravity
   direction (see :mod:`scannav.perception.ransac` for why and how);
3. remove the floor points; the rest are obstacle points;
4. the obstacle distance is the smallest Euclidean distance from the *drone
   body origin* (its centre, nothing subtracted) to an obstacle point, and a
   collision is declared when it is below ``DetectorConfig.threshold_m``.

Pixels that read exactly ``max_range_m`` (no return) or 0 (sensor dropout,
see :mod:`scannav.env.noise`) carry no point and are ignored.

Points live in the gravity-aligned frame centred at the body origin: world
axes (x along the course, y left, z up), metres, translated to the drone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scannav.config import CameraConfig
from scannav.sensors.camera import ray_dirs_optical, rot_body_optical

from . import ransac as _k

__all__ = ["DetectorConfig", "Detection", "DetectionBatch", "ObstacleDetector", "reproject"]


@dataclass(frozen=True)
class DetectorConfig:
    """Parameters of the onboard detector (paper §3)."""

    threshold_m: float = 0.45
    """Collision when the nearest obstacle point is closer than this to the drone centre, m.

    The Pelican's 0.33 m radius plus 0.12 m. The first version used 0.6 m; with it a drone
    centred in a 1.1 m pipe (the static course's first version) or a 1.2 m window may stray only ~0.12 m before the frame
    edges entering the 90 deg view read as a collision, and PPO on the static course stalled
    at the window walls. At 0.45 m the allowance is ~0.25 m; ground-truth contact (0.33 m)
    still ends an episode as a crash."""
    n_hypotheses: int = 32
    """RANSAC hypotheses per frame (each the gravity-aligned plane through one point below the drone)."""
    inlier_tol_m: float = 0.03
    """Constant part of the point-to-plane inlier tolerance, m."""
    inlier_tol_quad_per_m: float = 0.002
    """Range-growing part: tolerance = inlier_tol_m + this * z^2 (z = pixel z-depth, m), as the Kinect-like depth noise sigma grows with z^2 (:class:`scannav.env.noise.NoiseConfig`). Near the drone, where collisions are decided, the constant part dominates (5 sigma of the default noise at 1.5 m); a larger value lets far walls' feet join the floor fit (on 900 rendered course frames the floor normal came within 2 degrees in 96% of floor-visible frames with 0.006, 98.6% with 0.002; 98.2% with 0.002 and the default noise)."""
    max_normal_tilt_deg: float = 5.0
    """Accept only floor planes whose normal is within this angle of gravity (from the attitude), degrees."""
    min_floor_inliers: int = 25
    """Fewest inliers (counted on the strided RANSAC grid) for a plane to be a floor; fewer means "no floor visible". 25 (≈100 px at stride 2) finds floors filling only 2-3 % of the frame: on the 1,200-frame validation it lifts floor-normal accuracy from 98.4 % (at 30) to 99.1 % (seed 0) / 99.6 % (seed 1) with precision/recall unchanged; 20 starts taking clutter box tops for the floor."""
    min_floor_depth_m: float = 0.05
    """A floor lies at least this far below the drone origin, m; hypotheses are drawn only from points this far below. A plane above is a ceiling, not a floor."""
    max_local_tilt_deg: float = 35.0
    """Only points whose local surface normal (from neighbouring RANSAC-grid points) is within this angle of vertical seed or support a floor plane, degrees; floor removal itself tests every point against the plane."""
    min_floor_extent_m: float = 0.02
    """The floor's inliers must spread at least this much (standard deviation along their narrowest horizontal direction), m; guards the least-squares fit against (near-)collinear inliers."""
    min_floor_share: float = 0.1
    """A further floor plane (stair tread, other storey) needs at least this share of the largest floor plane's inliers."""
    max_floor_planes: int = 2
    """At most this many distinct horizontal planes below the drone are removed as floor (1 = the paper's single ground plane)."""
    max_plane_candidates: int = 4
    """Best hypotheses refined and validated per frame (rejected ones included)."""
    n_refine: int = 3
    """Weighted least-squares refits of each candidate on its inliers (absorb attitude error up to max_normal_tilt_deg)."""
    ransac_stride_px: int = 2
    """RANSAC uses every this-many-th pixel in u and v; the obstacle distance always uses every pixel."""
    near_quantile: float = 0.05
    """The supporting floor is the plane whose inliers' horizontal distance at this quantile is the smallest."""

    def __post_init__(self) -> None:
        for name in ("threshold_m", "inlier_tol_m", "max_normal_tilt_deg", "max_local_tilt_deg"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"DetectorConfig.{name} must be finite and > 0, got {getattr(self, name)}")
        for name in ("inlier_tol_quad_per_m", "min_floor_depth_m", "min_floor_extent_m"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"DetectorConfig.{name} must be finite and >= 0, got {getattr(self, name)}")
        for name in ("n_hypotheses", "min_floor_inliers", "max_floor_planes", "max_plane_candidates",
                     "n_refine", "ransac_stride_px"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
                raise ValueError(f"DetectorConfig.{name} must be an integer >= 1, got {v!r}")
        if self.min_floor_inliers < 3:
            raise ValueError(f"DetectorConfig.min_floor_inliers must be >= 3, got {self.min_floor_inliers}")
        if self.max_normal_tilt_deg >= 45.0:
            raise ValueError(f"DetectorConfig.max_normal_tilt_deg must be < 45, got {self.max_normal_tilt_deg}")
        if self.max_local_tilt_deg >= 90.0:
            raise ValueError(f"DetectorConfig.max_local_tilt_deg must be < 90, got {self.max_local_tilt_deg}")
        if self.max_floor_planes > self.max_plane_candidates:
            raise ValueError("DetectorConfig.max_floor_planes must be <= max_plane_candidates")
        for name in ("min_floor_share", "near_quantile"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"DetectorConfig.{name} must be in [0, 1], got {getattr(self, name)}")


@dataclass(frozen=True)
class Detection:
    """Result of one frame."""

    min_distance_m: float
    """Distance from the drone centre (body origin) to the nearest obstacle point, m; inf if none."""
    collision: bool
    """``min_distance_m < threshold_m``."""
    floor_found: bool
    """Whether a supporting floor plane was found."""
    floor_normal_world: np.ndarray
    """(3,) unit upward normal of the supporting floor in the world frame; NaN if not found."""
    floor_height_m: float
    """Height of the drone body origin above the supporting floor, m; NaN if not found."""
    n_obstacle_points: int
    """Valid pixels left after removing the floor."""


@dataclass(frozen=True)
class DetectionBatch:
    """Results of B frames, one array per :class:`Detection` field (batch index first)."""

    min_distance_m: np.ndarray
    """(B,) float64, m; inf where no obstacle point."""
    collision: np.ndarray
    """(B,) bool."""
    floor_found: np.ndarray
    """(B,) bool."""
    floor_normal_world: np.ndarray
    """(B, 3) float64; NaN rows where no floor."""
    floor_height_m: np.ndarray
    """(B,) float64, m; NaN where no floor."""
    n_obstacle_points: np.ndarray
    """(B,) int64."""

    def __len__(self) -> int:
        return len(self.min_distance_m)

    def frame(self, b: int) -> Detection:
        """The :class:`Detection` of frame ``b``."""
        return Detection(
            min_distance_m=float(self.min_distance_m[b]),
            collision=bool(self.collision[b]),
            floor_found=bool(self.floor_found[b]),
            floor_normal_world=self.floor_normal_world[b].copy(),
            floor_height_m=float(self.floor_height_m[b]),
            n_obstacle_points=int(self.n_obstacle_points[b]),
        )


def _no_return_limit(cfg: CameraConfig) -> float:
    # float32 depth of exactly max_range_m may round either way; a relative
    # margin far below any real measurement resolution keeps "no return" out.
    return cfg.max_range_m * (1.0 - 1e-6)


def _check_depth(depth_m, cfg: CameraConfig, ndim: int, name: str = "depth_m",
                 values: bool = True) -> np.ndarray:
    d = np.asarray(depth_m)
    shape = (cfg.height_px, cfg.width_px)
    if d.ndim != ndim or d.shape[-2:] != shape:
        want = "(H, W)" if ndim == 2 else "(B, H, W)"
        raise ValueError(f"{name} must have shape {want} = {'(B, ' if ndim == 3 else '('}"
                         f"{shape[0]}, {shape[1]}), got {d.shape}")
    if not np.issubdtype(d.dtype, np.floating):
        raise ValueError(f"{name} must be a float array of metres, got dtype {d.dtype}")
    d = np.ascontiguousarray(d, dtype=np.float32)
    if not values:
        return d  # the kernel checks the values in the pass it makes anyway
    if not np.isfinite(d).all():
        raise ValueError(f"{name} contains NaN or inf; use 0 for dropouts and max_range_m for no return")
    if (d < 0).any():
        raise ValueError(f"{name} contains negative depths")
    return d


def _check_rot(rot_world_body, nb: int | None, name: str = "rot_world_body",
               values: bool = True) -> np.ndarray:
    r = np.ascontiguousarray(rot_world_body, dtype=np.float64)
    want = (3, 3) if nb is None else (nb, 3, 3)
    if r.shape != want:
        raise ValueError(f"{name} must have shape {want}, got {r.shape}")
    if not values:
        return r
    if not np.isfinite(r).all():
        raise ValueError(f"{name} contains NaN or inf")
    rr = r.reshape(-1, 3, 3)
    err = np.abs(np.einsum("bji,bjk->bik", rr, rr) - np.eye(3)).max()
    if err > 1e-5 or (np.linalg.det(rr) <= 0).any():
        raise ValueError(f"{name} must be a proper rotation (orthonormal, det +1); |R^T R - I| = {err:.2e}")
    return r


def reproject(depth_m: np.ndarray, rot_world_body: np.ndarray, camera_cfg: CameraConfig
              ) -> tuple[np.ndarray, np.ndarray]:
    """Re-project one depth image to points (paper §3, Algorithm 1 step 1).

    ``depth_m`` (H, W) z-depth, m; ``rot_world_body`` (3, 3). Returns
    ``(points_m (N, 3), pixel_vu (N, 2))``: the valid pixels' points in the
    gravity-aligned frame centred at the body origin, and their (row, column).
    No-return (max range) and dropout (0) pixels are left out.
    """
    d = _check_depth(depth_m, camera_cfg, 2)
    r = _check_rot(rot_world_body, None)
    rot_wo = r @ rot_body_optical(camera_cfg)
    t = r @ np.asarray(camera_cfg.mount_pos_body_m, dtype=np.float64)
    valid = (d > 0) & (d < _no_return_limit(camera_cfg))
    vu = np.argwhere(valid)
    rays = ray_dirs_optical(camera_cfg)[valid]  # (N, 3), optical z = 1
    pts = t + d[valid].astype(np.float64)[:, None] * (rays @ rot_wo.T)
    return pts, vu


class ObstacleDetector:
    """Depth image → floor plane, obstacle distance and collision flag (paper §3).

    ``detect`` handles one frame, ``detect_batch`` B frames in one parallel
    numba call (what the env uses). Hypotheses are drawn from ``rng`` when given,
    else from the detector's own Generator seeded with ``seed``; a batch draws
    its frames' uniforms in frame order, so ``detect_batch`` on B frames equals
    B successive ``detect`` calls of a detector with the same seed.

    Work arrays are kept per batch size, so one detector must not be called
    from two threads at once.
    """

    def __init__(self, camera_cfg: CameraConfig, det_cfg: DetectorConfig | None = None,
                 seed: int | None = 0) -> None:
        if not isinstance(camera_cfg, CameraConfig):
            raise ValueError(f"camera_cfg must be a CameraConfig, got {type(camera_cfg).__name__}")
        det_cfg = DetectorConfig() if det_cfg is None else det_cfg
        if not isinstance(det_cfg, DetectorConfig):
            raise ValueError(f"det_cfg must be a DetectorConfig, got {type(det_cfg).__name__}")
        self.camera_cfg = camera_cfg
        self.det_cfg = det_cfg
        self._rng = np.random.default_rng(seed)
        rays = ray_dirs_optical(camera_cfg)
        self._rays_x = np.ascontiguousarray(rays[:, :, 0].ravel(), dtype=np.float32)
        self._rays_y = np.ascontiguousarray(rays[:, :, 1].ravel(), dtype=np.float32)
        self._rot_body_optical = rot_body_optical(camera_cfg)
        self._mount_body_m = np.asarray(camera_cfg.mount_pos_body_m, dtype=np.float64)
        c = det_cfg
        ip = np.zeros(5, dtype=np.int64)
        ip[[_k.I_STRIDE, _k.I_MIN_INLIERS, _k.I_N_REFINE, _k.I_MAX_CANDIDATES, _k.I_MAX_FLOORS]] = (
            c.ransac_stride_px, c.min_floor_inliers, c.n_refine, c.max_plane_candidates, c.max_floor_planes)
        fp = np.zeros(9)
        fp[_k.F_MAX_DEPTH] = _no_return_limit(camera_cfg)
        fp[_k.F_TOL0] = c.inlier_tol_m
        fp[_k.F_TOL2] = c.inlier_tol_quad_per_m
        fp[_k.F_MIN_BELOW] = c.min_floor_depth_m
        fp[_k.F_COS2_LOCAL] = math.cos(math.radians(c.max_local_tilt_deg)) ** 2
        fp[_k.F_TAN2_TILT] = math.tan(math.radians(c.max_normal_tilt_deg)) ** 2
        fp[_k.F_MIN_EXTENT2] = c.min_floor_extent_m ** 2
        fp[_k.F_MIN_SHARE] = c.min_floor_share
        fp[_k.F_NEAR_Q] = c.near_quantile
        self._ip, self._fp = ip, fp
        self._scratch: dict[int, tuple] = {}  # work arrays per batch size (not thread-safe)

    def detect(self, depth_m: np.ndarray, rot_world_body: np.ndarray,
               rng: np.random.Generator | None = None) -> Detection:
        """One frame: ``depth_m`` (H, W) float z-depth, m; ``rot_world_body`` (3, 3)."""
        d = _check_depth(depth_m, self.camera_cfg, 2, values=False)
        r = _check_rot(rot_world_body, None, values=False)
        return self._run(d[None], r[None], rng, batch=False).frame(0)

    def detect_batch(self, depth_m: np.ndarray, rot_world_body: np.ndarray,
                     rng: np.random.Generator | None = None) -> DetectionBatch:
        """B frames: ``depth_m`` (B, H, W) float z-depth, m; ``rot_world_body`` (B, 3, 3)."""
        d = _check_depth(depth_m, self.camera_cfg, 3, values=False)
        r = _check_rot(rot_world_body, d.shape[0], values=False)
        return self._run(d, r, rng, batch=True)

    def _run(self, depth: np.ndarray, rot: np.ndarray, rng: np.random.Generator | None,
             batch: bool) -> DetectionBatch:
        c = self.det_cfg
        nb = depth.shape[0]
        gen = self._rng if rng is None else rng
        u_hyp = gen.random((nb, c.n_hypotheses))
        scratch = self._scratch.get(nb)
        if scratch is None:
            scratch = _k.make_scratch(nb, self.camera_cfg.height_px, self.camera_cfg.width_px,
                                      c.ransac_stride_px, c.n_hypotheses, c.max_plane_candidates)
            self._scratch[nb] = scratch
        status = np.empty(nb, dtype=np.int8)
        out = np.empty((nb, 7))
        _k.detect_batch_kernel(depth, rot, self._rot_body_optical, self._mount_body_m, self._rays_x,
                               self._rays_y, u_hyp, self._ip, self._fp, *scratch, status, out)
        if status.any():
            b = int(np.flatnonzero(status)[0])
            where = f"[{b}]" if batch else ""
            if status[b] == _k.STATUS_BAD_ROT:
                raise ValueError(f"rot_world_body{where} must be a proper rotation (finite, orthonormal, det +1)")
            raise ValueError(f"depth_m{where} contains NaN, inf or negative depths; "
                             "use 0 for dropouts and max_range_m for no return")
        dist = out[:, _k.O_MIN_DIST].copy()
        return DetectionBatch(min_distance_m=dist, collision=dist < c.threshold_m,
                              floor_found=out[:, _k.O_FOUND] > 0.5,
                              floor_normal_world=out[:, _k.O_NX:_k.O_NZ + 1].copy(),
                              floor_height_m=out[:, _k.O_HEIGHT].copy(),
                              n_obstacle_points=out[:, _k.O_N_OBS].astype(np.int64))
