"""Scripted reference controllers: known outcomes for tests, and the demo before a policy exists.

* :class:`RouteFollower` - pure pursuit along the course route using the
  ground-truth pose (a privileged oracle, not SCAN: it never looks at images).
* :class:`RandomPolicy` - uniform random actions from a seeded Generator.
* :class:`ConstantPolicy` - the same action every step (e.g. full gas into a wall).
"""

from __future__ import annotations

import numpy as np

from ..config import FlightConfig
from ..world.route import Route


HOLD_ACTION = np.array([-1.0, 0.0, 0.0], dtype=np.float32)
"""The action :class:`MoverAwareFollower` holds position with: gas -1 (the minimum forward step, 0 m by default),
no rotation, no climb."""


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap radians to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


class RouteFollower:
    """Pure-pursuit oracle: steer toward the route point ``lookahead_m`` ahead of the drone's projection."""

    def __init__(self, route_m: np.ndarray, flight: FlightConfig, lookahead_m: float = 1.2, gas: float = 1.0):
        self.route = Route(route_m)
        self.flight = flight
        self.lookahead_m = lookahead_m
        self.gas = gas

    def act_pose(self, pos_world_m: np.ndarray, yaw_rad: float) -> np.ndarray:
        """Action (gas, rotation, elevation) in [-1, 1]^3 for the given pose."""
        s = float(self.route.project(pos_world_m))
        target = self.route.point_at(min(s + self.lookahead_m, self.route.length_m))
        d = target - pos_world_m
        yaw_err = float(wrap_angle(np.arctan2(d[1], d[0]) - yaw_rad))
        rot = np.clip(yaw_err / self.flight.max_yaw_step_rad, -1, 1)
        elev = np.clip(d[2] / self.flight.max_climb_step_m, -1, 1)
        # Slow down while turning hard so the forward step does not cut corners into walls.
        span = self.flight.max_forward_step_m - self.flight.min_forward_step_m
        want_step = self.flight.max_forward_step_m * max(0.0, np.cos(yaw_err)) ** 4 * min(1.0, np.hypot(d[0], d[1]))
        if abs(d[2]) > 1e-6:  # a steep route (stairs): slow down so the climb keeps up with the forward step
            want_step = min(want_step, self.flight.max_climb_step_m * np.hypot(d[0], d[1]) / abs(d[2]))
        gas = np.clip(2 * (want_step - self.flight.min_forward_step_m) / span - 1, -1, self.gas)
        return np.array([gas, rot, elev], dtype=np.float32)


class RandomPolicy:
    """Uniform random actions in [-1, 1]^3."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng

    def act(self, obs=None) -> np.ndarray:
        return self.rng.uniform(-1, 1, 3).astype(np.float32)


class ConstantPolicy:
    """The same action every step."""

    def __init__(self, action):
        self.action = np.asarray(action, dtype=np.float32)

    def act(self, obs=None) -> np.ndarray:
        return self.action.copy()


class MoverAwareFollower:
    """:class:`RouteFollower` that hovers while a moving obstacle would cross its next few waypoints.

    A privileged oracle for courses with movers (paper §4.1, dynamic course): it reads the
    ground-truth mover state of ``world`` (a :class:`~scannav.world.world.WorldBatch`, drone
    ``index``), predicts the movers ``horizon`` actions ahead with their step schedule, and holds
    position (gas -1, no climb) when a waypoint of the pursuit action, repeated, would come closer
    than ``margin_m`` to a moving obstacle. Moving walls and nets move in their own plane, so waiting
    in front of that plane is safe.
    """

    def __init__(self, course, world, flight: FlightConfig, index: int = 0, horizon: int = 3,
                 margin_m: float = 0.5):
        from ..world.distance import primitive_sdf
        from ..world.motion import MoverTable, advance_movers, mover_offsets_m
        self._sdf, self._adv, self._off = primitive_sdf, advance_movers, mover_offsets_m
        self._moving = np.flatnonzero(course.geometry.mover >= 0)
        self.follower = RouteFollower(course.route_m, flight)
        self.course, self.world, self.flight, self.i = course, world, flight, index
        self.table = MoverTable.from_movers(course.movers)
        self.horizon, self.margin_m = horizon, margin_m

    def act_pose(self, pos_world_m: np.ndarray, yaw_rad: float) -> np.ndarray:
        a = self.follower.act_pose(pos_world_m, yaw_rad)
        if self.table.m == 0:
            return a
        w, f = self.world, self.flight
        s, d = w.mover_s_m[self.i].copy(), w.mover_dir[self.i].copy()
        count = int(w.action_count[self.i])
        yaw = yaw_rad + float(a[1]) * f.max_yaw_step_rad
        fwd = f.min_forward_step_m + 0.5 * (float(a[0]) + 1) * (f.max_forward_step_m - f.min_forward_step_m)
        step = np.array([fwd * np.cos(yaw), fwd * np.sin(yaw), float(a[2]) * f.max_climb_step_m])
        pts, offs = [], []
        for k in range(1, self.horizon + 1):
            s, d = self._adv(self.table, s, d, count + k - 1, w.cfg.mover_every_n_actions)
            pts.append(pos_world_m + min(k, 2) * step)
            offs.append(self._off(self.table, s))
        for p, off in zip(pts, offs):
            if self._sdf(self.course.geometry, p[None], off, self._moving).min() < self.margin_m:
                return HOLD_ACTION.copy()
        return a
