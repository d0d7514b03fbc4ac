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
