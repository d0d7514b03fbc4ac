"""Moving obstacles: linear back-and-forth motion on a step schedule (paper §4.1, §6).

Each mover ``m`` slides along a fixed unit ``axis`` (world frame); its state is
a travel parameter ``s`` in ``[s_min_m, s_max_m]`` (metres) and a direction
``dir`` in ``{-1, +1}``. The primitives riding on it are offset by
``axis * s`` (see :mod:`scannav.world.geometry`).

Schedule: counting the UAV actions since the last reset from 0, action ``k``
moves the movers iff ``(k + 1) % every_n == 0``. The default ``every_n = 1``
moves them on every action, at the constant speed the paper describes ("slightly
slower than the UAV", §4.1); ``every_n = 3`` is its "for every three moves of the
UAV, dynamic obstacles move one step" (§6): actions 2, 5, 8, ... During such
an action the mover travels its ``step_m`` *continuously* over the action
period (constant speed), so the swept collision in :mod:`scannav.world.flight`
sees it moving rather than teleporting.

Limits: motion reflects at the ends (a triangle wave in ``s``), so the mover
keeps constant speed and turns around exactly at ``s_min_m`` / ``s_max_m``.
Reaching a limit exactly leaves the mover there with its direction reversed.

Re-randomisation (paper §6: "every time the UAV hits an obstacle or reaches the
goal position, obstacles will be re-positioned in a random position along the
direction of movement"): :func:`reset_movers` draws ``s`` uniformly over the
travel range and a random direction, from the passed generator only.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np

from .course import Mover

# NB: flight.py's cached kernels compile these njit helpers into themselves, and
# numba's on-disk cache does not track that dependency: after editing this file,
# delete src/scannav/world/__pycache__/flight.*.nbi/.nbc (or touch flight.py and
# clear them) or the kernels keep the old code.

# Columns of :attr:`MoverTable.packed`, the (M, 6) float64 table the kernels read.
MV_AXIS = 0  # 0..2: unit axis (world frame)
MV_SMIN = 3
MV_SMAX = 4
MV_STEP = 5


@numba.njit(cache=True, inline="always")
def reflect_travel(s_m: float, direction: float, travel_m: float,
                   s_min_m: float, s_max_m: float) -> tuple[float, float]:
    """Advance ``travel_m >= 0`` metres from ``s_m`` along ``direction``, reflecting at the limits.

    The motion is unfolded onto a circle of length ``2 w`` (``w`` the range): the
    first half runs ``s_min -> s_max`` (direction +1), the second half back.
    Returns the new ``(s_m, direction)``; after a positive travel a position
    exactly at ``s_max`` is reported with direction -1 and one exactly at
    ``s_min`` with +1. Zero travel returns the state unchanged, bit for bit.
    """
    if travel_m <= 0.0:  # exact no-op (the unfolding below would round s)
        return s_m, direction
    w = s_max_m - s_min_m
    if w <= 0.0:
        return s_min_m, direction
    if direction > 0:
        y = s_m - s_min_m
    else:
        y = 2.0 * w - (s_m - s_min_m)
    y = (y + travel_m) % (2.0 * w)
    if y < w:
        return s_min_m + y, 1.0
    return s_min_m + (2.0 * w - y), -1.0


@numba.njit(cache=True, inline="always")
def moves_this_action(action_count: int, every_n: int) -> bool:
    """True if UAV action number ``action_count`` (0-based since reset) carries a mover step."""
    return (action_count + 1) % every_n == 0


@dataclass(frozen=True)
class MoverTable:
    """Structure-of-arrays view of a course's movers, shared by every world in a batch."""

    axis: np.ndarray
    """(M, 3) float64 unit direction of motion, world frame."""
    s_min_m: np.ndarray
    """(M,) float64 lower travel limit, metres."""
    s_max_m: np.ndarray
    """(M,) float64 upper travel limit, metres."""
    step_m: np.ndarray
    """(M,) float64 distance per mover step, metres."""
    s0_m: np.ndarray
    """(M,) float64 initial travel parameter used when no generator is given, metres."""

    @staticmethod
    def from_movers(movers: Sequence[Mover]) -> "MoverTable":
        """Validate and pack ``movers`` (e.g. ``course.movers``)."""
        m = len(movers)
        axis = np.zeros((m, 3))
        lo, hi, step, s0 = (np.zeros(m) for _ in range(4))
        for j, mv in enumerate(movers):
            a = np.asarray(mv.axis, dtype=np.float64)
            vals = np.array([*a, mv.s_min_m, mv.s_max_m, mv.step_m, mv.s0_m], dtype=np.float64)
            if a.shape != (3,) or not np.all(np.isfinite(vals)):
                raise ValueError(f"mover {mv.name!r}: axis must be 3 finite numbers and limits finite")
            if abs(np.linalg.norm(a) - 1.0) > 1e-6:
                raise ValueError(f"mover {mv.name!r}: axis must be a unit vector, |axis| = {np.linalg.norm(a)}")
            if mv.s_min_m > mv.s_max_m:
                raise ValueError(f"mover {mv.name!r}: s_min_m {mv.s_min_m} > s_max_m {mv.s_max_m}")
            if mv.step_m < 0:
                raise ValueError(f"mover {mv.name!r}: step_m must be >= 0, got {mv.step_m}")
            if not mv.s_min_m <= mv.s0_m <= mv.s_max_m:
                raise ValueError(f"mover {mv.name!r}: s0_m {mv.s0_m} outside [{mv.s_min_m}, {mv.s_max_m}]")
            axis[j], lo[j], hi[j], step[j], s0[j] = a, mv.s_min_m, mv.s_max_m, mv.step_m, mv.s0_m
        table = MoverTable(axis, lo, hi, step, s0)
        for arr in (axis, lo, hi, step, s0):
            arr.setflags(write=False)
        return table

    @property
    def m(self) -> int:
        """Number of movers."""
        return len(self.s_min_m)

    @property
    def packed(self) -> np.ndarray:
        """(M, 6) float64 ``[axis_x, axis_y, axis_z, s_min, s_max, step]`` for the numba kernels."""
        return np.ascontiguousarray(
            np.column_stack([self.axis, self.s_min_m, self.s_max_m, self.step_m]).reshape(self.m, 6))


def reset_movers(table: MoverTable, rng: np.random.Generator | None) -> tuple[np.ndarray, np.ndarray]:
    """Re-draw every mover's state: ``s ~ U[s_min, s_max]`` and direction ``±1`` with equal odds.

    With ``rng=None`` the course's ``s0_m`` and direction +1 are used (the
    deterministic layout written in the course file). Returns ``(s_m (M,), dir (M,))``.
    """
    if rng is None:
        return table.s0_m.copy(), np.ones(table.m)
    s = rng.uniform(table.s_min_m, table.s_max_m)
    direction = np.where(rng.random(table.m) < 0.5, -1.0, 1.0)
    return np.asarray(s, dtype=np.float64).reshape(table.m), direction


def advance_movers(table: MoverTable, s_m: np.ndarray, direction: np.ndarray,
                   action_count: int, every_n: int, fraction: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """State of the movers a ``fraction`` in [0, 1] through UAV action ``action_count``.

    ``s_m``/``direction`` (M,) are the state at the start of that action. If the
    action carries no mover step the state is returned unchanged.
    """
    s_out, d_out = np.array(s_m, dtype=np.float64), np.array(direction, dtype=np.float64)
    if not moves_this_action(int(action_count), int(every_n)):
        return s_out, d_out
    for j in range(table.m):
        s_out[j], d_out[j] = reflect_travel(s_out[j], d_out[j], table.step_m[j] * fraction,
                                            table.s_min_m[j], table.s_max_m[j])
    return s_out, d_out


def mover_offsets_m(table: MoverTable, s_m: np.ndarray) -> np.ndarray:
    """Offsets ``axis * s`` for states ``s_m`` of shape (..., M); returns (..., M, 3), metres, world frame."""
    s = np.asarray(s_m, dtype=np.float64)
    if s.shape[-1:] != (table.m,):
        raise ValueError(f"mover_offsets_m: s_m has shape {s.shape}, last axis must be M = {table.m}")
    return s[..., None] * table.axis
