"""Start-state samplers: the course start D, RSP and CSS (paper §3.1).

* **D** - the MDP's initial-state distribution: a uniform position in the
  course's start region and its heading plus a small uniform jitter
  (``d_yaw_jitter_rad``). The paper's "beginning of the environment" is a
  place, not a point; a fixed point would also make a 100-episode success
  rate on the static course 0% or 100% for a deterministic policy.
  ``d_fixed=True`` restores the region's centre and exact heading.
* **RSP** (Random Starting Position, §3.1.1) - a random collision-free pose
  along the course: a uniform arc length on the route, a random lateral and
  vertical offset, the route's heading plus jitter. Positions too close to
  the geometry (movers included) are re-drawn.
* **CSS** (Controlled Starting State, §3.1.2) - the route is cut into
  ``n_subsets`` equal arc-length subsets with values ``v_k = 0``. After an
  episode that started in subset k with return G, ``v_k <- (v_k + G) / 2``
  ("the mean value of the latest two accumulated rewards"). Starts alternate
  between an RSP draw and a draw inside the subset of minimum ``v``.
  Episodes started by RSP update the subset their start fell in too: the
  paper measures the value "every time we reset the UAV to any of these
  subsets".

The CSS values live in a :class:`CSSTable`. Envs in one process share the
object; envs in worker processes share a ``multiprocessing`` array created
with ``shared=True`` (pass the table to the env factory before the workers
start). Updates are read-modify-write under the table's lock, so parallel
envs never lose an update.
"""

from __future__ import annotations

import multiprocessing as mp
from dataclasses import dataclass

import numpy as np

from ..world.course import Course
from ..world.distance import signed_distance
from ..world.route import Route

MODES = ("D", "RSP", "CSS")


@dataclass(frozen=True)
class StartConfig:
    """Which start distribution the env uses and how RSP draws poses."""

    mode: str = "CSS"
    """"D" (course start), "RSP" (random along the course) or "CSS" (alternate RSP and the worst subset)."""
    n_subsets: int = 8
    """Number of CSS subsets (equal arc-length pieces of the route)."""
    lateral_m: float = 0.8
    """Maximum horizontal offset of an RSP start from the route, metres."""
    vertical_m: float = 0.3
    """Maximum vertical offset of an RSP start from the route, metres."""
    yaw_jitter_rad: float = 0.35
    """Maximum deviation of an RSP start's heading from the route heading, radians."""
    min_clearance_m: float = 0.55
    """Minimum distance from the drone centre to any geometry for an RSP start, metres."""
    max_tries: int = 32
    """RSP re-draws before falling back to the route point itself (which courses keep clear)."""
    end_margin_m: float = 1.5
    """RSP/CSS never start within this arc length of the route's end (the goal), metres."""
    d_yaw_jitter_rad: float = 0.1
    """Maximum deviation of a D start's heading from the course start heading, radians."""
    d_fixed: bool = False
    """D starts exactly at the start region's centre with its heading (no randomness)."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"StartConfig.mode must be one of {MODES}, got {self.mode!r}")
        if self.n_subsets < 1:
            raise ValueError(f"StartConfig.n_subsets must be >= 1, got {self.n_subsets}")
        if self.max_tries < 1:
            raise ValueError(f"StartConfig.max_tries must be >= 1, got {self.max_tries}")


@dataclass(frozen=True)
class StartState:
    """Where an episode starts and why."""

    pos_world_m: np.ndarray
    """Start position, world frame, metres."""
    yaw_rad: float
    """Start heading, radians."""
    kind: str
    """"D", "RSP" or "CSS"."""
    subset: int
    """CSS subset the start lies in (-1 in mode D)."""


class CSSTable:
    """The CSS values ``v_k``, shared by every env that samples starts (see module doc).

    Storage is one float64 buffer ``[v_0..v_{n-1}, count_0..count_{n-1}]``: a
    numpy array, or a lock-protected ``multiprocessing.Array`` when ``shared``.
    """

    def __init__(self, n_subsets: int, shared: bool = False):
        if n_subsets < 1:
            raise ValueError(f"n_subsets must be >= 1, got {n_subsets}")
        self.n_subsets = n_subsets
        self._shared = mp.Array("d", 2 * n_subsets, lock=True) if shared else None
        self._local = None if shared else np.zeros(2 * n_subsets)

    def _snapshot(self) -> np.ndarray:
        if self._shared is None:
            return self._local.copy()
        with self._shared.get_lock():
            return np.array(self._shared[:], dtype=np.float64)

    def values(self) -> np.ndarray:
        """A copy of the current values (n_subsets,)."""
        return self._snapshot()[: self.n_subsets]

    def counts(self) -> np.ndarray:
        """How many episodes updated each subset (n_subsets,)."""
        return self._snapshot()[self.n_subsets :].astype(np.int64)

    def update(self, subset: int, episode_return: float) -> None:
        """``v_k <- (v_k + G) / 2`` (paper §3.1.2), atomically."""
        if not 0 <= subset < self.n_subsets:
            raise ValueError(f"subset must be in [0, {self.n_subsets}), got {subset}")
        if not np.isfinite(episode_return):
            raise ValueError(f"episode_return must be finite, got {episode_return}")
        if self._shared is None:
            buf = self._local
            buf[subset] = 0.5 * (buf[subset] + episode_return)
            buf[self.n_subsets + subset] += 1
            return
        with self._shared.get_lock():
            buf = self._shared
            buf[subset] = 0.5 * (buf[subset] + episode_return)
            buf[self.n_subsets + subset] += 1

    def argmin(self) -> int:
        """Index of the subset with the minimum value (ties: the earliest along the course)."""
        return int(np.argmin(self.values()))

    def state_dict(self) -> dict[str, np.ndarray]:
        """Values and counts, for checkpoints."""
        snap = self._snapshot()
        return {"values": snap[: self.n_subsets], "counts": snap[self.n_subsets :].astype(np.int64)}

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        """Restore :meth:`state_dict` output."""
        v = np.asarray(state["values"], dtype=np.float64)
        c = np.asarray(state["counts"], dtype=np.float64)
        if v.shape != (self.n_subsets,) or c.shape != (self.n_subsets,):
            raise ValueError(f"CSS state has shape {v.shape}/{c.shape}, expected ({self.n_subsets},)")
        buf = np.concatenate([v, c])
        if self._shared is None:
            self._local[:] = buf
        else:
            with self._shared.get_lock():
                self._shared[:] = buf.tolist()


class StartSampler:
    """Draws episode starts for one env; several samplers may share one :class:`CSSTable`."""

    def __init__(self, course: Course, cfg: StartConfig, table: CSSTable | None = None, route: Route | None = None):
        """``route``: the course's :class:`Route`, if one is built already (it is immutable)."""
        self.course = course
        self.cfg = cfg
        self.route = route if route is not None else Route(course.route_m)
        if table is not None and table.n_subsets != cfg.n_subsets:
            raise ValueError(f"CSSTable has {table.n_subsets} subsets, StartConfig asks for {cfg.n_subsets}")
        self.table = table if table is not None else CSSTable(cfg.n_subsets)
        self._s_max = max(self.route.length_m - cfg.end_margin_m, 0.0)
        self._next_css = False  # CSS alternates: RSP first, then the worst subset, ...

    @property
    def next_css(self) -> bool:
        """In CSS mode: whether the next draw is from the worst subset (True) or an RSP draw (False)."""
        return self._next_css

    @next_css.setter
    def next_css(self, value: bool) -> None:
        self._next_css = bool(value)

    def restart_schedule(self) -> None:
        """Restart the RSP/CSS alternation (on a seeded reset, so equal seeds give equal starts)."""
        self._next_css = False

    def subset_of(self, s_m: float) -> int:
        """CSS subset index of route arc length ``s_m``."""
        width = max(self._s_max, 1e-9) / self.cfg.n_subsets
        return int(np.clip(s_m // width, 0, self.cfg.n_subsets - 1))

    def sample(self, rng: np.random.Generator, mover_offsets_m: np.ndarray | None = None) -> StartState:
        """Draw a start pose with movers at ``mover_offsets_m`` (M, 3)."""
        mode = self.cfg.mode
        if mode == "D":
            st = self.course.start
            if self.cfg.d_fixed:
                return StartState(np.asarray(st.region.center_m, dtype=np.float64), float(st.yaw_rad), "D", -1)
            pos = rng.uniform(np.asarray(st.region.lo_m, dtype=np.float64), np.asarray(st.region.hi_m, dtype=np.float64))
            yaw = float(st.yaw_rad) + rng.uniform(-self.cfg.d_yaw_jitter_rad, self.cfg.d_yaw_jitter_rad)
            return StartState(pos, yaw, "D", -1)
        if mode == "CSS" and self._next_css:
            self._next_css = False
            k = self.table.argmin()
            width = self._s_max / self.cfg.n_subsets
            return self._draw(rng, mover_offsets_m, k * width, (k + 1) * width, "CSS")
        if mode == "CSS":
            self._next_css = True
        return self._draw(rng, mover_offsets_m, 0.0, self._s_max, "RSP")

    def episode_done(self, start: StartState, episode_return: float) -> None:
        """Record an episode's return for the subset it started in (no-op in mode D)."""
        if start.subset >= 0:
            self.table.update(start.subset, episode_return)

    def _draw(self, rng, offsets, s_lo, s_hi, kind) -> StartState:
        cfg = self.cfg
        lo, hi = np.asarray(self.course.bounds.lo_m), np.asarray(self.course.bounds.hi_m)
        for _ in range(cfg.max_tries):
            s = rng.uniform(s_lo, s_hi)
            base = self.route.point_at(s)
            ang = rng.uniform(-np.pi, np.pi)
            r = cfg.lateral_m * np.sqrt(rng.uniform())
            pos = base + np.array([r * np.cos(ang), r * np.sin(ang), rng.uniform(-cfg.vertical_m, cfg.vertical_m)])
            if np.any(pos < lo + cfg.min_clearance_m) or np.any(pos > hi - cfg.min_clearance_m):
                continue
            d, _ = signed_distance(self.course.geometry, pos[None], offsets)
            if d[0] >= cfg.min_clearance_m:
                yaw = float(self.route.heading_at(s) + rng.uniform(-cfg.yaw_jitter_rad, cfg.yaw_jitter_rad))
                return StartState(pos, yaw, kind, self.subset_of(s))
        # Fallback: the route itself is kept clear of static geometry by course validation.
        s = rng.uniform(s_lo, s_hi)
        return StartState(self.route.point_at(s), float(self.route.heading_at(s)), kind, self.subset_of(s))
