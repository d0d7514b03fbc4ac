"""The goal observation of the goal-conditioned "navigator" (beyond the paper).

The paper's SCAN has no goal input (§3: it sees RGB-D only and finds the H sign
it learned to expect). Every goal-conditioned peer gives the policy the target
instead: Aerial Gym's navigation task a unit vector plus distance in the vehicle
frame, NavRL the goal direction and distance. :class:`GoalConfig` switches on
the same here: the key ``goal`` is ``Box((4,), float32)`` holding the unit
vector to the current target in the body frame (FLU) and the distance to it in
metres, clipped to ``max_distance_m``.

The target is the next point of a sparse waypoint list. By default the list is
the course route resampled every ``waypoint_spacing_m`` ending at the goal
region's centre: a coarse global plan that may cut corners through obstacles, as
a mission planner's would. A list can be given per episode instead (the env's
``reset(options={"waypoints": ...})``). The target advances when the drone comes
within ``reach_radius_m`` of it; the last waypoint stays the target.

Everything here is pure numpy on batches: the env, the vector env and the ROS
node share it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

GOAL_KEY = "goal"
"""Observation key of the goal vector."""
GOAL_DIM = 4
"""(unit_x_body, unit_y_body, unit_z_body, distance_m)."""
MAX_WAYPOINTS = 10_000
"""Longest waypoint list accepted, a guard against a runaway list."""


@dataclass(frozen=True)
class GoalConfig:
    """The goal observation (used only where ``EnvConfig.goal_obs`` is on)."""

    waypoint_spacing_m: float = 5.0
    """Spacing of the default waypoint list along the course route, metres (the last point is the goal centre)."""
    waypoint_spacing_max_m: float | None = None
    """None: every episode's default list uses ``waypoint_spacing_m``. A number (>= ``waypoint_spacing_m``): each
    episode draws its spacing uniformly in [``waypoint_spacing_m``, this], metres, from the env's goal generator,
    so that a policy trained on it follows a planner's path whether it is dense or coarse (a training option)."""
    reach_radius_m: float = 1.0
    """The target advances to the next waypoint once the drone centre is within this distance, metres."""
    max_distance_m: float | None = None
    """The distance entry is clipped to this, metres; None = the camera's ``max_range_m``."""
    direction_noise_std: float = 0.0
    """Std of Gaussian noise added to each unit-vector component before renormalising (0 = exact)."""
    distance_noise_std_m: float = 0.0
    """Std of Gaussian noise added to the distance, metres, before clipping to [0, max]."""

    def __post_init__(self) -> None:
        if not (np.isfinite(self.waypoint_spacing_m) and self.waypoint_spacing_m > 0):
            raise ValueError(f"GoalConfig.waypoint_spacing_m must be > 0, got {self.waypoint_spacing_m}")
        mx = self.waypoint_spacing_max_m
        if mx is not None and not (np.isfinite(mx) and mx >= self.waypoint_spacing_m):
            raise ValueError(f"GoalConfig.waypoint_spacing_max_m must be None or a finite number >= "
                             f"waypoint_spacing_m ({self.waypoint_spacing_m:g} m), got {mx}")
        if not (np.isfinite(self.reach_radius_m) and self.reach_radius_m > 0):
            raise ValueError(f"GoalConfig.reach_radius_m must be > 0, got {self.reach_radius_m}")
        if self.max_distance_m is not None and not (np.isfinite(self.max_distance_m) and self.max_distance_m > 0):
            raise ValueError(f"GoalConfig.max_distance_m must be > 0 or None, got {self.max_distance_m}")
        for name in ("direction_noise_std", "distance_noise_std_m"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"GoalConfig.{name} must be a finite number >= 0, got {v}")

    @property
    def randomized_spacing(self) -> bool:
        """True where each episode draws its own waypoint spacing (``waypoint_spacing_max_m`` above the minimum)."""
        return self.waypoint_spacing_max_m is not None and self.waypoint_spacing_max_m > self.waypoint_spacing_m

    def distance_limit_m(self, camera_max_range_m: float) -> float:
        """The distance clip in metres: ``max_distance_m`` or the camera range."""
        return float(self.max_distance_m if self.max_distance_m is not None else camera_max_range_m)


def goal_observation(pos_world_m: np.ndarray, rot_world_body: np.ndarray, target_world_m: np.ndarray,
                     max_distance_m: float, cfg: GoalConfig | None = None,
                     rng: np.random.Generator | list[np.random.Generator] | None = None) -> np.ndarray:
    """The goal vectors (B, 4) float32 of B drones.

    ``pos_world_m`` (B, 3), ``rot_world_body`` (B, 3, 3) body-to-world rotations,
    ``target_world_m`` (B, 3). The offset is rotated into the body frame,
    ``R^T (target - pos)``, so it includes yaw and tilt. A drone on its target
    gets the zero vector and distance 0. Noise (``cfg``'s stds) needs ``rng``: one generator for the
    batch, or a list of B, one per drone (row i draws from ``rng[i]`` only, as a vector env's envs do).
    """
    pos = np.asarray(pos_world_m, dtype=np.float64).reshape(-1, 3)
    rot = np.asarray(rot_world_body, dtype=np.float64).reshape(-1, 3, 3)
    tgt = np.asarray(target_world_m, dtype=np.float64).reshape(-1, 3)
    d_body = np.einsum("bji,bj->bi", rot, tgt - pos)  # R^T d
    dist = np.linalg.norm(d_body, axis=1)
    unit = np.divide(d_body, dist[:, None], out=np.zeros_like(d_body), where=dist[:, None] > 1e-9)
    if cfg is not None and (cfg.direction_noise_std > 0 or cfg.distance_noise_std_m > 0):
        if rng is None:
            raise ValueError("goal_observation: noise is configured but no rng was given")
        if cfg.direction_noise_std > 0:
            noisy = unit + _normal(rng, cfg.direction_noise_std, unit.shape)
            n = np.linalg.norm(noisy, axis=1, keepdims=True)
            unit = np.divide(noisy, n, out=np.zeros_like(noisy), where=n > 1e-9)
        if cfg.distance_noise_std_m > 0:
            dist = dist + _normal(rng, cfg.distance_noise_std_m, dist.shape)
    out = np.empty((pos.shape[0], GOAL_DIM), dtype=np.float32)
    out[:, :3] = unit
    out[:, 3] = np.clip(dist, 0.0, max_distance_m)
    return out


def _normal(rng, std: float, shape: tuple[int, ...]) -> np.ndarray:
    """Gaussian noise of ``shape`` from one generator, or row by row from a list of ``shape[0]`` generators."""
    if isinstance(rng, np.random.Generator):
        return rng.normal(0.0, std, size=shape)
    if len(rng) != shape[0]:
        raise ValueError(f"goal_observation: {len(rng)} generators for {shape[0]} drones")
    return np.array([r.normal(0.0, std, size=shape[1:]) for r in rng]).reshape(shape)


def goal_space_bounds(max_distance_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) float32 bounds of the ``goal`` Box for a distance clip in metres."""
    low = np.array([-1.0, -1.0, -1.0, 0.0], dtype=np.float32)
    high = np.array([1.0, 1.0, 1.0, max_distance_m], dtype=np.float32)
    return low, high


def goal_box_clip_m(box: spaces.Space) -> float:
    """The distance clip D (m) of a ``goal`` Box, its ``high[3]``; ValueError for anything but a (4,) Box with a
    finite positive D (shared by the policy specs and the networks' goal normalisation)."""
    if not isinstance(box, spaces.Box) or box.shape != (GOAL_DIM,):
        raise ValueError(f"observation_space['goal'] must be a Box of shape ({GOAL_DIM},) (unit vector to the "
                         f"target in the body frame + distance, m), got {box}")
    d = float(box.high[GOAL_DIM - 1])
    if not (math.isfinite(d) and d > 0):
        raise ValueError(f"observation_space['goal'].high[3] must be the finite positive distance clip in metres, "
                         f"got {d}")
    return d


def route_arclength_m(route_m: np.ndarray) -> np.ndarray:
    """Cumulative arc length (K,) of a (K, 3) polyline, metres, starting at 0."""
    r = np.asarray(route_m, dtype=np.float64)
    seg = np.linalg.norm(np.diff(r, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)])


def route_waypoints(route_m: np.ndarray, spacing_m: float, goal_world_m: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The default waypoint list: the route resampled every ``spacing_m`` metres of arc length.

    Returns ``(waypoints (K, 3), arclength_m (K,))``. The start point itself is
    not a waypoint; the route's end is always the last one, replaced by
    ``goal_world_m`` (the goal region's centre) when given, at the route's length.
    """
    r = np.asarray(route_m, dtype=np.float64)
    if r.ndim != 2 or r.shape[1] != 3 or len(r) < 2:
        raise ValueError(f"route_waypoints: route_m must be (K>=2, 3), got shape {r.shape}")
    if not spacing_m > 0:
        raise ValueError(f"route_waypoints: spacing_m must be > 0, got {spacing_m}")
    s = route_arclength_m(r)
    total = float(s[-1])
    n_inner = int(np.floor(total / spacing_m - 1e-9))
    s_pts = spacing_m * np.arange(1, n_inner + 1, dtype=np.float64)
    s_pts = s_pts[total - s_pts > 0.25 * spacing_m]  # no waypoint crowding the end
    pts = np.stack([np.interp(s_pts, s, r[:, k]) for k in range(3)], axis=1) if len(s_pts) else np.zeros((0, 3))
    end = r[-1] if goal_world_m is None else np.asarray(goal_world_m, dtype=np.float64).reshape(3)
    return np.vstack([pts, end[None]]), np.concatenate([s_pts, [total]])


def validate_waypoints(waypoints, lo_m=None, hi_m=None) -> np.ndarray:
    """A user's waypoint list as a (K, 3) float64 array, or ``ValueError`` naming what is wrong.

    ``waypoints``: a sequence of K >= 1 points (x, y, z) in the world frame,
    metres, finite, and inside the box ``[lo_m, hi_m]`` where given.
    """
    try:
        w = np.asarray(waypoints, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"waypoints must be a list of (x, y, z) numbers in metres: {e}") from None
    if w.ndim == 1 and w.shape == (3,):
        w = w[None]
    if w.ndim != 2 or w.shape[1] != 3 or len(w) < 1:
        raise ValueError(f"waypoints must be a list of K >= 1 points (x, y, z), got shape {w.shape}")
    if len(w) > MAX_WAYPOINTS:
        raise ValueError(f"waypoints: at most {MAX_WAYPOINTS} points, got {len(w)}")
    bad = ~np.all(np.isfinite(w), axis=1)
    if bad.any():
        raise ValueError(f"waypoints: point {int(np.argmax(bad))} is not finite: {w[np.argmax(bad)].tolist()}")
    if lo_m is not None and hi_m is not None:
        out = ~np.all((w >= np.asarray(lo_m)) & (w <= np.asarray(hi_m)), axis=1)
        if out.any():
            k = int(np.argmax(out))
            raise ValueError(f"waypoints: point {k} {w[k].tolist()} lies outside the course bounds "
                             f"{list(lo_m)}..{list(hi_m)}")
    return w


class WaypointTracker:
    """The current target of B drones, each following its own waypoint list.

    ``reset(i, waypoints, start_index)`` gives drone ``i`` a list; ``update(pos)``
    advances every drone whose target is within ``reach_radius_m`` (several in
    one call if it passed more than one); the last waypoint stays the target
    and ``done[i]`` turns True once it is reached.
    """

    def __init__(self, n: int, reach_radius_m: float) -> None:
        self.n = int(n)
        self.reach_radius_m = float(reach_radius_m)
        self.waypoints: list[np.ndarray] = [np.zeros((1, 3)) for _ in range(self.n)]
        self.index = np.zeros(self.n, dtype=np.int64)
        self.done = np.zeros(self.n, dtype=bool)

    def reset(self, i: int, waypoints: np.ndarray, start_index: int = 0) -> None:
        """Drone ``i`` follows ``waypoints`` (K, 3) from ``start_index`` on."""
        w = np.asarray(waypoints, dtype=np.float64).reshape(-1, 3)
        self.waypoints[i] = w.copy()
        self.index[i] = int(np.clip(start_index, 0, len(w) - 1))
        self.done[i] = False

    def target(self) -> np.ndarray:
        """(B, 3) current targets, world frame, metres."""
        return np.stack([w[k] for w, k in zip(self.waypoints, self.index)])

    def update(self, pos_world_m: np.ndarray, idx=None) -> np.ndarray:
        """Advance past reached waypoints; returns (B,) how many each drone passed this call.

        ``pos_world_m`` (B, 3); ``idx`` (optional) limits the update to those drones (the others' counts are 0).
        """
        pos = np.asarray(pos_world_m, dtype=np.float64).reshape(self.n, 3)
        passed = np.zeros(self.n, dtype=np.int64)
        for i in (range(self.n) if idx is None else np.atleast_1d(idx)):
            w = self.waypoints[i]
            while np.linalg.norm(w[self.index[i]] - pos[i]) <= self.reach_radius_m:
                if self.index[i] == len(w) - 1:
                    self.done[i] = True
                    break
                self.index[i] += 1
                passed[i] += 1
        return passed

    def state_dict(self) -> dict:
        """Everything needed to continue bit-identically."""
        return {"waypoints": [w.copy() for w in self.waypoints], "index": self.index.copy(), "done": self.done.copy()}

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`."""
        if len(state["waypoints"]) != self.n:
            raise ValueError(f"WaypointTracker state holds {len(state['waypoints'])} drones, this tracker {self.n}")
        self.waypoints = [np.asarray(w, dtype=np.float64).copy() for w in state["waypoints"]]
        self.index = np.asarray(state["index"], dtype=np.int64).copy()
        self.done = np.asarray(state["done"], dtype=bool).copy()


def first_waypoint_ahead(arclength_m: np.ndarray, s_start_m: float) -> int:
    """Index of the first default waypoint beyond arc length ``s_start_m`` (an RSP start mid-route)."""
    k = int(np.searchsorted(np.asarray(arclength_m), s_start_m + 1e-6, side="right"))
    return min(k, len(arclength_m) - 1)
