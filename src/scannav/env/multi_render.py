"""One ray-casting kernel call for B drones that each fly their own course.

:class:`~scannav.sensors.camera.Camera` renders a batch of worlds that share one primitive table.
The procgen vector env (:mod:`scannav.env.procgen_env`) flies a different course in every sub-env,
so it rendered with one ``Camera.render`` per sub-env: 16 parallel regions per step instead of one.
On a loaded machine each region waits for its slowest thread, and that wait, not the ray casting,
was most of the procgen env's step time.

:class:`MultiCourseRenderer` concatenates the packed primitive tables of the courses in use and runs
the camera's own per-world setup and per-tile jobs (``_raycast.prepare_world`` / ``_tile_job``) for
each world on its course's slice of that table, all worlds' tiles in one parallel loop. Each frame
is therefore the very computation ``Camera.render`` does for that course alone, and bit-identical
to it (tests/test_procgen_fast_path.py checks that against ``Camera.render``).
"""

from __future__ import annotations

import numba
import numpy as np
from numba import get_thread_id, njit, prange

from ..sensors import _raycast as rc
from ..sensors.camera import Camera


@njit(parallel=True, cache=True, error_model="numpy")
def render_multi_kernel(pos, rot, offs, start, count, primf, primi, fcol, cam, xs, ys, colx, rowy, perm,
                        org, rwo, loc, znear, order, vcol, vrow, nvis, allidx, tcand, tbuf, tbi, depth, rgb, ids):
    """Render world b against primitives ``start[b] : start[b] + count[b]`` (see module doc).

    Returns :func:`~scannav.sensors._raycast.check_inputs`' (status, world index); nothing is written
    unless the inputs are valid.
    """
    status, bad = rc.check_inputs(pos, rot, offs)
    if status != rc.OK:
        return status, bad
    nb = pos.shape[0]
    h, w = ys.shape[0], xs.shape[0]
    tcn = colx.shape[0]
    ntile = tcn * rowy.shape[0]
    for b in prange(nb):
        s, e = start[b], start[b] + count[b]
        rc.prepare_world(b, pos, rot, offs, primf[s:e], primi[s:e], cam, colx, rowy, False,
                         org, rwo, loc, znear, order, vcol, vrow, nvis)
    for k in prange(nb * ntile):
        b = k // ntile
        s, e = start[b], start[b] + count[b]
        tid = get_thread_id()
        rc._tile_job(b, perm[k % ntile], tcn, h, w, False, count[b], allidx, xs, ys, rwo, loc, znear,
                     primf[s:e], primi[s:e], fcol[s:e], cam[0], depth, rgb, ids, False, order, vcol, vrow, nvis,
                     tcand[tid], tbuf[tid], tbi[tid])
    return rc.OK, -1


class MultiCourseRenderer:
    """Frames of N drones, drone i seen by the camera of its own course (``set(i, camera)``).

    Every camera must share one :class:`~scannav.config.CameraConfig` (the env's). Not thread-safe
    (work arrays are reused between calls), like :class:`Camera`.
    """

    def __init__(self, n: int):
        self.n = int(n)
        self.cameras: list[Camera | None] = [None] * self.n
        self._dirty = True
        self._cap = -1
        self._dummy_ids = np.zeros((1, 1, 1), dtype=np.int32)

    def set(self, i: int, camera: Camera) -> None:
        """Drone ``i`` is rendered with ``camera`` (its course's) from now on."""
        if self.cameras[i] is not camera:
            self.cameras[i] = camera
            self._dirty = True

    def _pack(self) -> None:
        """Concatenate the cameras' packed primitive tables (the camera's own arrays, unchanged)."""
        tables = [c.kernel_tables for c in self.cameras]
        self.count = np.array([t[0].shape[0] for t in tables], dtype=np.int64)
        self.start = np.concatenate([[0], np.cumsum(self.count)[:-1]]).astype(np.int64)
        self.primf, self.primi, self.fcol = (np.ascontiguousarray(np.concatenate([t[j] for t in tables]))
                                             for j in range(3))
        # Pose-independent camera constants: equal for every camera of one CameraConfig.
        self._consts = self.cameras[0].kernel_constants
        cap = int(self.count.max()) if self.n else 0
        if cap > self._cap:  # per-world work arrays sized for the largest course
            n, c = self.n, max(cap, 1)
            self._cap = cap
            self._work = (np.zeros((n, 3)), np.zeros((n, 3, 3)), np.zeros((n, c, 6)), np.zeros((n, c)),
                          np.zeros((n, c), dtype=np.int32), np.zeros((n, c), dtype=np.int64),
                          np.zeros((n, c), dtype=np.int64), np.zeros(n, dtype=np.int64))
            self._allidx = np.arange(c, dtype=np.int32)
            threads = numba.config.NUMBA_NUM_THREADS
            self._threads = (np.zeros((threads, c), dtype=np.int32), np.zeros((threads, 8, rc.TILE * rc.TILE)),
                             np.zeros((threads, rc.TILE * rc.TILE), dtype=np.int64))
        self._dirty = False

    def render(self, sel: np.ndarray, pos: np.ndarray, rot: np.ndarray, offs: np.ndarray,
               depth_out: np.ndarray, rgb_out: np.ndarray) -> None:
        """Render drones ``sel`` (K,) from poses ``pos`` (K, 3), ``rot`` (K, 3, 3) and mover offsets
        ``offs`` (K, M, 3) (each row in its course's mover order) into ``depth_out`` (K, H, W) float32
        and ``rgb_out`` (K, H, W, 3) uint8 (C-contiguous; every pixel is written)."""
        if self._dirty:
            self._pack()
        cam, xs, ys, colx, rowy, perm = self._consts
        tcand, tbuf, tbi = self._threads
        status, bad = render_multi_kernel(
            np.ascontiguousarray(pos, dtype=np.float64), np.ascontiguousarray(rot, dtype=np.float64),
            np.ascontiguousarray(offs, dtype=np.float64), self.start[sel], self.count[sel],
            self.primf, self.primi, self.fcol, cam, xs, ys, colx, rowy, perm, *self._work, self._allidx,
            tcand, tbuf, tbi, depth_out, rgb_out, self._dummy_ids)
        if status != rc.OK:
            raise ValueError(f"render: drone {int(sel[bad])}: invalid pose or mover offsets (status {status})")
