"""The onboard pinhole RGB-D camera: a numba ray caster over the primitive table.

The paper's agent sees 64x64 depth or RGB images (§3); the embedded simulator
replaces Gazebo's camera with this analytic ray caster (design notes,
"Ray casting with numba"). Depth is z-depth in metres along the optical axis;
a ray that hits nothing within ``max_range_m`` (as z-depth) reads exactly
``max_range_m``. RGB is the primitive's flat colour, shaded by face normal so
edges stay visible, with the goal sign's red "H" (``TEX_GOAL_H``) and a sky
colour where nothing is hit. See ``docs/conventions.md`` for the frames.

Speed: per-8x8-tile frustum culling with depth-sorted candidate lists (see
:mod:`scannav.sensors._raycast`); a batch of B worlds is one kernel call so the
per-frame Python work is paid once per batch. ``brute_force=True`` tests every
primitive for every ray and gives bit-identical images (used by the tests).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from scannav.config import CameraConfig
from scannav.world.geometry import KIND_BOX, TEX_GOAL_H, Geometry

from . import _raycast as rc

__all__ = ["Camera", "Frame", "camera_pose_world", "intrinsics", "ray_dirs_optical",
           "rot_body_optical"]


def rot_body_optical(cfg: CameraConfig) -> np.ndarray:
    """(3, 3) rotation taking optical-frame vectors to body (FLU) vectors, mount pitch included.

    With zero pitch optical z = body x, optical x = -body y, optical y = -body z;
    ``mount_pitch_down_deg`` then turns the optical axis down about body y.
    """
    base = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    th = math.radians(cfg.mount_pitch_down_deg)
    c, s = math.cos(th), math.sin(th)
    # Ry(th) maps body x to (cos th, 0, -sin th): positive th looks down.
    ry = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return ry @ base


def camera_pose_world(pos_world_m, rot_world_body, cfg: CameraConfig) -> tuple[np.ndarray, np.ndarray]:
    """Optical centre ``origin_world_m`` and ``rot_world_optical`` from the body pose.

    Accepts one pose ((3,), (3, 3)) or a batch ((B, 3), (B, 3, 3)).
    """
    pos = np.asarray(pos_world_m, dtype=np.float64)
    rot = np.asarray(rot_world_body, dtype=np.float64)
    if pos.shape[-1:] != (3,) or rot.shape != pos.shape[:-1] + (3, 3):
        raise ValueError(f"camera_pose_world: pos_world_m {pos.shape} and rot_world_body "
                         f"{rot.shape} must be (3,), (3, 3) or (B, 3), (B, 3, 3)")
    mount = np.asarray(cfg.mount_pos_body_m, dtype=np.float64)
    origin = pos + rot @ mount
    return origin, rot @ rot_body_optical(cfg)


def intrinsics(cfg: CameraConfig) -> np.ndarray:
    """(3, 3) pinhole matrix K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] in pixels."""
    return np.array([[cfg.fx_px, 0.0, cfg.cx_px], [0.0, cfg.fy_px, cfg.cy_px], [0.0, 0.0, 1.0]])


def ray_dirs_optical(cfg: CameraConfig) -> np.ndarray:
    """(H, W, 3) optical-frame rays through the pixel centres, ``((u+0.5-cx)/fx, (v+0.5-cy)/fy, 1)``."""
    u = (np.arange(cfg.width_px) + 0.5 - cfg.cx_px) / cfg.fx_px
    v = (np.arange(cfg.height_px) + 0.5 - cfg.cy_px) / cfg.fy_px
    rays = np.empty((cfg.height_px, cfg.width_px, 3))
    rays[:, :, 0] = u[None, :]
    rays[:, :, 1] = v[:, None]
    rays[:, :, 2] = 1.0
    return rays


@dataclass
class Frame:
    """A batch of B rendered frames."""

    depth_m: np.ndarray
    """(B, H, W) float32 z-depth, metres; no hit reads ``max_range_m``."""
    rgb: np.ndarray
    """(B, H, W, 3) uint8 colour."""
    prim_id: np.ndarray | None
    """(B, H, W) int32 index of the primitive seen, -1 for no hit; None unless requested."""


def _tile_order(n: int) -> np.ndarray:
    """A permutation of range(n) in bit-reversed order, so contiguous chunks spread over the image."""
    bits = max(1, (n - 1).bit_length())
    rev = [int(format(i, f"0{bits}b")[::-1], 2) for i in range(1 << bits)]
    return np.array([r for r in rev if r < n], dtype=np.int64)


class _Scratch:
    """Per-batch-size work arrays reused between calls (a Camera is not thread-safe)."""

    def __init__(self, nb: int, n: int, n_movers: int):
        self.org = np.zeros((nb, 3))
        self.rwo = np.zeros((nb, 3, 3))
        self.loc = np.zeros((nb, n, 6))
        self.znear = np.zeros((nb, n))
        self.order = np.zeros((nb, n), dtype=np.int32)
        self.vcol = np.zeros((nb, n), dtype=np.int64)
        self.vrow = np.zeros((nb, n), dtype=np.int64)
        self.nvis = np.zeros(nb, dtype=np.int64)
        self.zero_offs = np.zeros((nb, n_movers, 3))  # mover_offsets_m=None


_STATUS_MESSAGES = {
    rc.BAD_POS: "pos_world_m[{b}] is not finite",
    rc.BAD_ROT: "rot_world_body[{b}] is not finite",
    rc.NOT_ROTATION: "rot_world_body[{b}] is not a rotation matrix (orthonormal, det +1)",
    rc.BAD_OFFSETS: "mover_offsets_m[{b}] is not finite",
}


class Camera:
    """RGB-D ray caster for one course geometry and camera configuration.

    Construction packs the primitive table and compiles (or loads from the
    numba cache) the kernel. :meth:`render` is not thread-safe: it reuses
    scratch buffers. Rendering rules: z-depth of the nearest surface, exactly
    ``max_range_m`` (and the sky colour, prim_id -1) where nothing is hit
    within range; 0 everywhere when the optical centre is inside a solid.
    Colour is the primitive's flat colour times ``0.55 + 0.45 n.l`` for a
    fixed light direction l (each face of a box gets its own shade), and the
    goal sign's red "H" on white.
    """

    def __init__(self, geometry: Geometry, cfg: CameraConfig):
        if not isinstance(geometry, Geometry):
            raise ValueError(f"Camera: geometry must be a Geometry, got {type(geometry).__name__}")
        if not isinstance(cfg, CameraConfig):
            raise ValueError(f"Camera: cfg must be a CameraConfig, got {type(cfg).__name__}")
        if max(cfg.width_px, cfg.height_px) > 64 * rc.TILE:
            # Tile rows / columns are int64 bit masks in the kernel.
            raise ValueError(f"Camera: resolution {cfg.width_px}x{cfg.height_px} exceeds "
                             f"{64 * rc.TILE} pixels per side")
        self.geometry = geometry
        self.cfg = cfg
        n = geometry.n
        self.n_movers = geometry.n_movers
        box = geometry.kind == KIND_BOX
        cos_yaw, sin_yaw = np.cos(geometry.yaw_rad), np.sin(geometry.yaw_rad)
        # Unrotated boxes (and cylinders, which are rotation-invariant) use a
        # world-aligned local frame so they share the per-ray reciprocals.
        aligned = ~box | ((np.abs(sin_yaw) < 1e-12) & (cos_yaw > 0))
        primf = np.zeros((n, 8))
        primf[:, 0:3] = geometry.center_m
        primf[:, 3:6] = geometry.half_m
        primf[:, 6] = np.where(aligned, 1.0, cos_yaw)
        primf[:, 7] = np.where(aligned, 0.0, sin_yaw)
        primi = np.zeros((n, 6), dtype=np.int32)
        primi[:, 0] = np.where(box, np.where(aligned, rc.KIND_AABB_K, rc.KIND_BOX_K), rc.KIND_CYL_K)
        primi[:, 1] = geometry.mover
        primi[:, 2] = np.where(geometry.texture == TEX_GOAL_H, rc.TEX_GOAL_H_K, 0)
        primi[:, 3:6] = geometry.color
        self._primf, self._primi = primf, primi
        self._fcol = rc.face_colors(primf, primi)
        self._cam = np.concatenate([[cfg.max_range_m], np.asarray(cfg.mount_pos_body_m, dtype=np.float64),
                                    rot_body_optical(cfg).ravel()])
        rays = ray_dirs_optical(cfg)
        # Optical rays are (x[u], y[v], 1): the kernel takes the two factors.
        self._xs = np.ascontiguousarray(rays[0, :, 0])
        self._ys = np.ascontiguousarray(rays[:, 0, 1])
        h, w = cfg.height_px, cfg.width_px
        t = rc.TILE
        c0 = np.arange(0, w, t)
        r0 = np.arange(0, h, t)
        # Tile side planes go through the outermost pixel-centre rays of the tile.
        self._colx = np.stack([self._xs[c0], self._xs[np.minimum(c0 + t, w) - 1]], axis=1)
        self._rowy = np.stack([self._ys[r0], self._ys[np.minimum(r0 + t, h) - 1]], axis=1)
        # One set of per-tile work arrays per numba thread (indexed by get_thread_id()).
        n_threads = numba.config.NUMBA_NUM_THREADS
        self._tbuf = np.zeros((n_threads, 8, t * t))
        self._tbi = np.zeros((n_threads, t * t), dtype=np.int64)
        self._tcand = np.zeros((n_threads, max(n, 1)), dtype=np.int32)
        self._perm = _tile_order(len(c0) * len(r0))
        self._allidx = np.arange(n, dtype=np.int32)
        self._dummy_ids = np.zeros((1, 1, 1), dtype=np.int32)
        self._scratch: dict[int, _Scratch] = {}
        # Trigger compilation (or cache load) now rather than on the first step.
        self.render_one(np.zeros(3), np.eye(3))

    @property
    def kernel_tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The scene as the ray-cast kernel reads it: (primitive floats (N, 8), primitive ints (N, 6), face
        colours), for renderers that batch several cameras' scenes in one kernel call
        (:mod:`scannav.env.multi_render`). Shared, not copied: do not write to them."""
        return self._primf, self._primi, self._fcol

    @property
    def kernel_constants(self) -> tuple[np.ndarray, ...]:
        """The pose-independent camera arrays the kernel reads: (mount and range, pixel ray factors x and y,
        tile side planes x and y, tile order). Equal for every camera of one CameraConfig; do not write."""
        return self._cam, self._xs, self._ys, self._colx, self._rowy, self._perm

    def _get_scratch(self, nb: int) -> _Scratch:
        s = self._scratch.get(nb)
        if s is None:
            s = _Scratch(nb, self.geometry.n, self.n_movers)
            self._scratch[nb] = s
        return s

    def render(self, pos_world_m, rot_world_body, mover_offsets_m=None, *, with_ids: bool = False,
               out: Frame | None = None, brute_force: bool = False) -> Frame:
        """Render B frames from body poses ``pos_world_m`` (B, 3), ``rot_world_body`` (B, 3, 3).

        ``rot_world_body`` must be rotations (orthonormal to 1e-6, det +1).
        ``mover_offsets_m`` (B, M, 3), M >= ``geometry.n_movers``, moves each
        world's movers (None: all at offset 0). ``out`` is filled in place when
        given (its arrays must have the right shapes and dtypes); ``prim_id`` is
        filled only ``with_ids``. ``brute_force`` tests every primitive for
        every ray (the reference the culled path must equal bit for bit).
        Bad shapes or non-finite values raise ValueError naming the argument,
        before anything is written.
        """
        pos = np.ascontiguousarray(pos_world_m, dtype=np.float64)
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise ValueError(f"pos_world_m must have shape (B, 3), got {pos.shape}")
        nb = pos.shape[0]
        rot = np.ascontiguousarray(rot_world_body, dtype=np.float64)
        if rot.shape != (nb, 3, 3):
            raise ValueError(f"rot_world_body must have shape ({nb}, 3, 3), got {rot.shape}")
        scratch = self._get_scratch(nb)
        if mover_offsets_m is None:
            offs = scratch.zero_offs
        else:
            offs = np.ascontiguousarray(mover_offsets_m, dtype=np.float64)
            if offs.ndim != 3 or offs.shape[0] != nb or offs.shape[2] != 3 or offs.shape[1] < self.n_movers:
                raise ValueError(f"mover_offsets_m must have shape ({nb}, M >= {self.n_movers}, 3), "
                                 f"got {offs.shape}")
        h, w = self.cfg.height_px, self.cfg.width_px
        if out is None:
            out = Frame(np.empty((nb, h, w), np.float32), np.empty((nb, h, w, 3), np.uint8),
                        np.empty((nb, h, w), np.int32) if with_ids else None)
        else:
            self._check_out(out, nb, with_ids)
        ids = out.prim_id if with_ids else self._dummy_ids
        s = scratch
        status, bad = rc.render_kernel(pos, rot, offs, self._primf, self._primi, self._fcol, self._cam,
                                       self._xs, self._ys, self._colx, self._rowy, self._perm,
                                       bool(brute_force), s.org, s.rwo, s.loc, s.znear, s.order,
                                       s.vcol, s.vrow, s.nvis, self._allidx, self._tcand,
                                       self._tbuf, self._tbi, out.depth_m, out.rgb, ids, bool(with_ids))
        if status != rc.OK:
            raise ValueError(_STATUS_MESSAGES[status].format(b=bad))
        return out

    def render_one(self, pos_world_m, rot_world_body, mover_offsets_m=None, with_ids: bool = False,
                   brute_force: bool = False) -> Frame:
        """Render a single frame (B = 1) from ``pos_world_m`` (3,), ``rot_world_body`` (3, 3), offsets (M, 3)."""
        pos = np.asarray(pos_world_m, dtype=np.float64)
        rot = np.asarray(rot_world_body, dtype=np.float64)
        if pos.shape != (3,):
            raise ValueError(f"pos_world_m must have shape (3,), got {pos.shape}")
        if rot.shape != (3, 3):
            raise ValueError(f"rot_world_body must have shape (3, 3), got {rot.shape}")
        offs = None
        if mover_offsets_m is not None:
            offs = np.asarray(mover_offsets_m, dtype=np.float64)
            if offs.ndim != 2:
                raise ValueError(f"mover_offsets_m must have shape (M, 3), got {offs.shape}")
            offs = offs[None]
        return self.render(pos[None], rot[None], offs, with_ids=with_ids, brute_force=brute_force)

    def _check_out(self, out: Frame, nb: int, with_ids: bool) -> None:
        h, w = self.cfg.height_px, self.cfg.width_px
        want = [("depth_m", out.depth_m, (nb, h, w), np.float32), ("rgb", out.rgb, (nb, h, w, 3), np.uint8)]
        if with_ids:
            if out.prim_id is None:
                raise ValueError("out.prim_id is None but with_ids=True")
            want.append(("prim_id", out.prim_id, (nb, h, w), np.int32))
        for name, arr, shape, dtype in want:
            if (not isinstance(arr, np.ndarray) or arr.shape != shape or arr.dtype != dtype
                    or not arr.flags.c_contiguous or not arr.flags.writeable):
                raise ValueError(f"out.{name} must be a writeable C-contiguous {np.dtype(dtype).name} "
                                 f"array of shape {shape}")
