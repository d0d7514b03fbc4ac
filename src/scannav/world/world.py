"""The embedded world: a batch of independent drones flying through one course.

:class:`WorldBatch` holds B drones as plain numpy arrays (world frame, metres,
radians) and advances all of them by one UAV action per :meth:`WorldBatch.step`
in a single numba kernel (:mod:`scannav.world.flight`): waypoint from the action
(paper §3), low-level tracking at ``physics_hz`` (paper §6), swept ground-truth
collision against static and moving primitives, and the movers' step schedule
(:mod:`scannav.world.motion`). Each drone has its own mover state, so the B
worlds are independent copies of the course. :class:`World` is the single-drone
convenience wrapper.

Ground-truth contact here is separate from the onboard collision detector of
paper §3 (perception); both are reported by the env.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from ..config import WorldConfig
from .course import Course
from .flight import (CollisionScene, attitude_batch, flight_params, fly_batch_parallel,
                     fly_batch_serial, nearest_primitive)
from .motion import MoverTable, mover_offsets_m, reset_movers

PARALLEL_MIN_BATCH = 128
"""With ``parallel=None``, batches at least this large use the multi-threaded (prange) kernel.

One drone-action costs a few microseconds, so for small batches the thread
hand-off costs more than it saves, and on shared cores it is far worse: measured
here (2 cores, load ~7, omp threading layer, dynamic course) B=16 took 0.09 ms
serial vs ~20 ms median threaded; B=256 0.8 ms serial vs 0.55 ms best-case threaded."""


_REAL_KINDS = "biuf"
"""numpy dtype kinds accepted as actions: bool, signed and unsigned integers, floats."""


def as_real_array(actions, shape: tuple[int, ...], what: str = "actions", check_finite: bool = True) -> np.ndarray:
    """``actions`` (or any ``what``) as a C-contiguous float64 array of ``shape``, or ValueError naming what is wrong.

    Accepted: any array-like of real numbers (numpy arrays of bool, int or float
    dtype, and lists/tuples of Python or numpy numbers; an object array whose
    elements are all real numbers counts as one). Rejected, before anything is
    touched: another shape (no broadcasting, no squeezing), complex, string,
    bytes, datetime or structured dtypes (even a complex array with zero
    imaginary part: numpy would drop it with a warning), objects that are not
    real numbers (None, str, dicts, nested sequences), ragged sequences, values
    beyond float64, and, with ``check_finite``, NaN or inf. Out-of-range finite
    values are valid (the world clips them to [-1, 1]).
    """
    a = actions
    if type(a) is np.ndarray and a.dtype == np.float64 and a.flags.c_contiguous:
        if a.shape != shape:
            raise ValueError(f"{what} must have shape {shape}, got {a.shape}")
    else:
        kind = "a real number" if shape == () else f"an array-like of real numbers with shape {shape}"
        if a is None or isinstance(a, (str, bytes, bytearray, dict, set, frozenset)):
            raise ValueError(f"{what} must be {kind}, got {type(a).__name__}")
        try:
            arr = np.asarray(a)
        except (TypeError, ValueError, OverflowError) as e:
            raise ValueError(f"{what} must be {kind} (rectangular): {e}") from None
        if arr.dtype.kind == "O" and arr.ndim == 0 and not isinstance(arr.item(), (numbers.Real, np.bool_)):
            raise ValueError(f"{what} must be {kind}, got {type(arr.item()).__name__}")
        if arr.dtype.kind != "O" and arr.dtype.kind not in _REAL_KINDS:
            raise ValueError(f"{what} must hold real numbers (bool, int or float), got dtype {arr.dtype}")
        if arr.shape != shape:
            raise ValueError(f"{what} must have shape {shape}, got {arr.shape}")
        if arr.dtype.kind == "O":
            for x in arr.flat:
                if not isinstance(x, (numbers.Real, np.bool_)):
                    raise ValueError(f"{what} must hold real numbers, got an element of type {type(x).__name__}")
        try:
            a = np.asarray(arr, dtype=np.float64, order="C")  # (ascontiguousarray would make 0-d 1-d)
        except (TypeError, ValueError, OverflowError) as e:
            raise ValueError(f"{what} has a value outside the float64 range: {e}") from None
    if check_finite and not np.isfinite(a).all():
        raise ValueError(f"{what} contains NaN or inf: {np.array2string(a, threshold=12)}")
    return a


@dataclass(frozen=True)
class FlightTrace:
    """Per-substep record of one action (entry 0 = state before the action); S = substeps.

    After a contact the remaining entries repeat the contact state (position,
    contact time and the movers' offsets at that time).
    """

    pos_world_m: np.ndarray
    """(B, S+1, 3) sphere centre, metres."""
    vel_world_mps: np.ndarray
    """(B, S+1, 3) velocity, m/s."""
    yaw_rad: np.ndarray
    """(B, S+1) heading, radians."""
    acc_world_mps2: np.ndarray
    """(B, S+1, 3) commanded acceleration over the substep ending at that entry, m/s^2."""
    mover_offsets_m: np.ndarray
    """(B, S+1, M, 3) mover offsets at each entry's time, metres."""
    time_frac: np.ndarray
    """(B, S+1) time of each entry as a fraction of the action period."""


@dataclass(slots=True)
class StepResult:
    """Outcome of one :meth:`WorldBatch.step`, one entry per drone."""

    crashed: np.ndarray
    """(B,) bool: ground-truth contact with geometry or the course bounds; the drone stopped there."""
    out_of_bounds: np.ndarray
    """(B,) bool: the sphere centre reached the course bounds (also sets ``crashed``)."""
    contact_prim: np.ndarray
    """(B,) int64: index of the primitive touched, -1 if none (or only the bounds)."""
    waypoint_world_m: np.ndarray
    """(B, 3) waypoint commanded by the action, metres."""
    waypoint_yaw_rad: np.ndarray
    """(B,) heading commanded by the action, radians in [-pi, pi)."""
    path_m: np.ndarray
    """(B,) distance flown during the action, metres."""
    trace: FlightTrace | None = None
    """Per-substep record when ``step(..., trace=True)``."""


class WorldBatch:
    """B independent drones in copies of one course (see module doc).

    State arrays (read them freely; change them only through the methods):
    ``pos_world_m (B, 3)``, ``vel_world_mps (B, 3)``, ``acc_world_mps2 (B, 3)``
    (last commanded acceleration), ``yaw_rad (B,)``, ``rot_world_body (B, 3, 3)``,
    ``mover_s_m (B, M)``, ``mover_dir (B, M)`` (±1), ``action_count (B,)``
    (actions since the drone's last reset; drives the mover schedule).
    Drones start at the course start centre, hovering, movers at ``s0_m``.
    """

    def __init__(self, course: Course, cfg: WorldConfig, n: int, parallel: bool | None = None) -> None:
        if int(n) != n or n < 1:
            raise ValueError(f"WorldBatch: n must be a positive integer, got {n}")
        self.course, self.cfg, self.n = course, cfg, int(n)
        self.parallel = self.n >= PARALLEL_MIN_BATCH if parallel is None else bool(parallel)
        """Whether :meth:`step` runs the multi-threaded (prange) kernel."""
        self.movers = MoverTable.from_movers(course.movers)
        self.scene = CollisionScene.build(course.geometry, self.movers)
        self._params = flight_params(cfg.flight, course.bounds.lo_m, course.bounds.hi_m, cfg.mover_every_n_actions)
        b, m = self.n, self.movers.m
        self.pos_world_m = np.zeros((b, 3))
        self.pos_world_m[:] = course.start.region.center_m
        self.vel_world_mps = np.zeros((b, 3))
        self.acc_world_mps2 = np.zeros((b, 3))
        self.yaw_rad = np.full(b, float(course.start.yaw_rad))
        self.rot_world_body = np.zeros((b, 3, 3))
        self.mover_s_m = np.zeros((b, m))
        self.mover_s_m[:] = self.movers.s0_m  # (np.tile of an empty read-only array stays read-only)
        self.mover_dir = np.ones((b, m))
        self.action_count = np.zeros(b, dtype=np.int64)
        self._cand = np.zeros((b, max(1, course.geometry.n)), dtype=np.int64)
        self._no_trace = (np.zeros((1, 1, 3)), np.zeros((1, 1, 3)), np.zeros((1, 1)), np.zeros((1, 1, 3)),
                          np.zeros((1, 1, m, 3)), np.zeros((1, 1)))
        attitude_batch(self.rot_world_body, self.yaw_rad, self.acc_world_mps2)

    def _check_index(self, i: int, what: str) -> int:
        if not 0 <= int(i) < self.n:
            raise ValueError(f"{what}: drone index {i} out of range [0, {self.n})")
        return int(i)

    def randomize_movers(self, i: int, rng: np.random.Generator | None) -> None:
        """Re-draw drone ``i``'s movers along their paths (paper §6).

        ``rng=None`` puts them at the course's ``s0_m``, direction +1.
        """
        i = self._check_index(i, "randomize_movers")
        self.mover_s_m[i], self.mover_dir[i] = reset_movers(self.movers, rng)

    def reset(self, i: int, pos_world_m, yaw_rad: float, rng: np.random.Generator | None,
              randomize_movers: bool = True) -> None:
        """Place drone ``i`` hovering at ``pos_world_m`` (3,) with heading ``yaw_rad``.

        Its movers are re-drawn with ``rng`` (paper §6: after every crash or goal)
        unless ``randomize_movers=False`` (e.g. they were drawn first with
        :meth:`randomize_movers` so a start sampler could check clearance
        against them). The mover schedule restarts (``action_count = 0``).
        """
        i = self._check_index(i, "reset")
        p = np.asarray(pos_world_m, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)) or not np.isfinite(yaw_rad):
            raise ValueError(f"reset: pos_world_m must be 3 finite numbers and yaw_rad finite, got {p}, {yaw_rad}")
        if randomize_movers:
            self.randomize_movers(i, rng)
        self.pos_world_m[i] = p
        self.vel_world_mps[i] = 0.0
        self.acc_world_mps2[i] = 0.0
        self.yaw_rad[i] = (float(yaw_rad) + np.pi) % (2 * np.pi) - np.pi
        self.action_count[i] = 0
        attitude_batch(self.rot_world_body[i:i + 1], self.yaw_rad[i:i + 1], self.acc_world_mps2[i:i + 1])

    def step(self, actions: np.ndarray, trace: bool = False, brute_force: bool = False) -> StepResult:
        """Advance every drone by one action (B, 3) = (gas, rotation, elevation), each clipped to [-1, 1].

        ``trace=True`` also records every substep (:class:`FlightTrace`);
        ``brute_force=True`` disables the broad phase and the free-space
        certificate (every primitive at every substep; a reference for tests).
        A malformed action (shape, dtype, NaN, inf; see :func:`as_real_array`) raises
        ValueError and changes nothing.
        A crashed drone stays at its contact point with zero velocity; stepping it
        again reports the contact again, so reset it (the env does) before flying on.
        """
        # Finiteness is left to the kernel, which checks every action before it touches any state.
        a = as_real_array(actions, (self.n, 3), "actions", check_finite=False)
        b, s, m = self.n, self.cfg.flight.substeps, self.movers.m
        # Plain (non-frozen, slotted) dataclass and np.empty: the kernel writes every entry,
        # and a frozen 7-field init alone cost ~5 us per step.
        res = StepResult(np.empty(b, dtype=np.bool_), np.empty(b, dtype=np.bool_), np.empty(b, dtype=np.int64),
                         np.empty((b, 3)), np.empty(b), np.empty(b),
                         FlightTrace(np.empty((b, s + 1, 3)), np.empty((b, s + 1, 3)), np.empty((b, s + 1)),
                                     np.empty((b, s + 1, 3)), np.empty((b, s + 1, m, 3)),
                                     np.empty((b, s + 1))) if trace else None)
        tr = (res.trace.pos_world_m, res.trace.vel_world_mps, res.trace.yaw_rad, res.trace.acc_world_mps2,
              res.trace.mover_offsets_m, res.trace.time_frac) if trace else self._no_trace
        kernel = fly_batch_parallel if self.parallel else fly_batch_serial
        # The kernel checks every action is finite before it touches any state.
        rc = kernel(a, self.pos_world_m, self.vel_world_mps, self.yaw_rad, self.acc_world_mps2, self.rot_world_body,
               self.mover_s_m, self.mover_dir, self.action_count,
               self.scene.prim_f, self.scene.prim_i, self.scene.mover_f, self._params, brute_force, self._cand,
               res.waypoint_world_m, res.waypoint_yaw_rad, res.crashed, res.out_of_bounds, res.contact_prim,
               res.path_m, trace, *tr)
        if rc != 0:
            rows = np.flatnonzero(~np.isfinite(a).all(axis=1)).tolist()
            raise ValueError(f"actions contains NaN or inf (rows {rows}): {np.array2string(a, threshold=12)}")
        return res

    def mover_offsets_m(self) -> np.ndarray:
        """(B, M, 3) current mover offsets, metres, world frame (for the camera and SDF queries)."""
        return mover_offsets_m(self.movers, self.mover_s_m)

    def render(self, camera, with_ids: bool = False):
        """Render all B drones' cameras at once: ``camera.render(pos, rot, offsets, with_ids)``."""
        return camera.render(self.pos_world_m, self.rot_world_body, self.mover_offsets_m(), with_ids=with_ids)

    def clearance_m(self, i: int) -> float:
        """True distance (m) from drone ``i``'s sphere surface to the nearest primitive (negative: penetrating)."""
        i = self._check_index(i, "clearance_m")
        if self.course.geometry.n == 0:
            return float("inf")
        off = mover_offsets_m(self.movers, self.mover_s_m[i]).reshape(-1, 3)
        off = off if len(off) else np.zeros((1, 3))
        d, _ = nearest_primitive(self.scene.prim_f, self.scene.prim_i, self.pos_world_m[i:i + 1], off)
        return float(d[0]) - self.cfg.flight.drone_radius_m


class World:
    """Single-drone wrapper around :class:`WorldBatch` (B = 1)."""

    def __init__(self, course: Course, cfg: WorldConfig) -> None:
        self.batch = WorldBatch(course, cfg, 1)

    def reset(self, pos_world_m, yaw_rad: float, rng: np.random.Generator | None) -> None:
        """Hover at ``pos_world_m`` (3,) with heading ``yaw_rad``; re-draw the movers with ``rng``."""
        self.batch.reset(0, pos_world_m, yaw_rad, rng)

    def step(self, action: np.ndarray, trace: bool = False) -> StepResult:
        """One action (3,) = (gas, rotation, elevation); the result arrays keep their batch axis of 1."""
        a = as_real_array(action, (3,), "action")
        return self.batch.step(a.reshape(1, 3), trace=trace)

    @property
    def pos_world_m(self) -> np.ndarray:
        """(3,) sphere centre, metres."""
        return self.batch.pos_world_m[0].copy()

    @property
    def vel_world_mps(self) -> np.ndarray:
        """(3,) velocity, m/s."""
        return self.batch.vel_world_mps[0].copy()

    @property
    def yaw_rad(self) -> float:
        """Heading, radians, counter-clockwise from +x."""
        return float(self.batch.yaw_rad[0])

    @property
    def rot_world_body(self) -> np.ndarray:
        """(3, 3) body-to-world rotation."""
        return self.batch.rot_world_body[0].copy()

    def mover_offsets_m(self) -> np.ndarray:
        """(M, 3) current mover offsets, metres."""
        return self.batch.mover_offsets_m()[0]

    def clearance_m(self) -> float:
        """Distance (m) from the sphere surface to the nearest primitive."""
        return self.batch.clearance_m(0)
