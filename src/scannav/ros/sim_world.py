"""The embedded world stepped in real time toward commanded waypoints (ROS-free core of the sim node).

Training steps the world one *action* (0.5 s) at a time. A ROS simulator must
instead advance in small real-time ticks while the drone flies toward the
latest commanded pose, like RotorS' Lee position controller does in Gazebo.
:class:`TickedWorld` does that with the world's own tracker (paper §6: a
low-level controller flies each waypoint under speed, acceleration and
yaw-rate limits; swept collision):

* the world runs with ``action_period_s = tick_s``, so one
  :meth:`~scannav.world.world.World.step` is one tick;
* its action-to-waypoint mapping is widened (any heading, any forward step,
  any climb) so that :func:`waypoint_to_action` can express the *commanded*
  waypoint exactly as a (gas, rotation, elevation) step, re-derived every tick
  from the current pose: the tracker then chases a fixed point;
* movers keep their average speed but move a little every tick instead of one
  step every ``mover_every_n_actions`` actions.

The tracker takes a position and a heading that points at that position, so
far from the waypoint the drone faces where it flies (what SCAN's waypoints do
anyway: they lie along the new heading); within :data:`ARRIVE_XY_M` of it the
drone turns to the commanded yaw. Units: metres, radians, world frame.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from scannav.config import FlightConfig, WorldConfig
from scannav.sensors.camera import Camera, Frame
from scannav.world.course import Course
from scannav.world.world import StepResult, World

from .spatial import wrap_angle

ARRIVE_XY_M = 0.05
"""Horizontal distance to the waypoint below which the commanded yaw, not the bearing, is tracked, metres."""
WIDE_STEP_M = 1000.0
"""Forward and climb step limits of the widened mapping, metres (any waypoint in a course is closer)."""


def widened_flight(cfg: FlightConfig, tick_s: float) -> FlightConfig:
    """``cfg`` with one tick per action and a mapping that can reach any waypoint in one action."""
    return replace(cfg, action_period_s=tick_s, max_forward_step_m=WIDE_STEP_M, min_forward_step_m=0.0,
                   max_yaw_step_rad=math.pi, max_climb_step_m=WIDE_STEP_M)


def waypoint_to_action(pos_world_m: np.ndarray, yaw_rad: float, wp_world_m: np.ndarray, wp_yaw_rad: float,
                       wide: FlightConfig) -> np.ndarray:
    """The (3,) action whose waypoint under the widened mapping ``wide`` is ``wp_world_m`` (see module doc).

    Far from the waypoint the action's heading is the bearing to it; within
    ``ARRIVE_XY_M`` it is ``wp_yaw_rad`` and the forward step is the (non-negative)
    along-heading distance, so the horizontal error left is below ``ARRIVE_XY_M``.
    """
    d = np.asarray(wp_world_m, dtype=np.float64) - np.asarray(pos_world_m, dtype=np.float64)
    dist = math.hypot(d[0], d[1])
    if dist > ARRIVE_XY_M:
        heading, fwd = math.atan2(d[1], d[0]), dist
    else:
        heading = float(wp_yaw_rad)
        fwd = max(0.0, d[0] * math.cos(heading) + d[1] * math.sin(heading))
    rot = wrap_angle(heading - yaw_rad) / wide.max_yaw_step_rad
    span = wide.max_forward_step_m - wide.min_forward_step_m
    gas = 2.0 * (fwd - wide.min_forward_step_m) / span - 1.0
    elev = d[2] / wide.max_climb_step_m
    return np.clip(np.array([gas, rot, elev]), -1.0, 1.0)


def ticked_course(course: Course, cfg: WorldConfig, tick_s: float) -> Course:
    """``course`` with mover steps scaled so that moving every tick keeps each mover's average speed."""
    per_step_s = cfg.mover_every_n_actions * cfg.flight.action_period_s
    movers = tuple(replace(m, step_m=m.step_m * tick_s / per_step_s) for m in course.movers)
    return replace(course, movers=movers)


class TickedWorld:
    """One drone in ``course``, advanced ``tick_s`` at a time toward the commanded waypoint."""

    def __init__(self, course: Course, cfg: WorldConfig = WorldConfig(), tick_s: float | None = None,
                 rng: np.random.Generator | None = None):
        tick = 1.0 / cfg.flight.physics_hz if tick_s is None else float(tick_s)
        if not (math.isfinite(tick) and tick > 0):
            raise ValueError(f"TickedWorld: tick_s must be > 0, got {tick_s}")
        self.tick_s = tick
        self.base_cfg = cfg
        self.wide = widened_flight(cfg.flight, tick)
        self.world_cfg = replace(cfg, flight=self.wide, mover_every_n_actions=1)
        self.course = ticked_course(course, cfg, tick)
        self.world = World(self.course, self.world_cfg)
        self.camera = Camera(course.geometry, cfg.camera)
        self.rng = rng
        self.time_s = 0.0
        """Simulated time since the last reset, seconds."""
        self.crashed = False
        """Ground-truth contact on the last tick."""
        self.reset()

    def reset(self) -> None:
        """Hover at the course start (region centre, start heading); the command becomes "stay here"."""
        start = self.course.start
        self.world.reset(start.region.center_m, start.yaw_rad, self.rng)
        self.command_pos_m = self.world.pos_world_m
        self.command_yaw_rad = self.world.yaw_rad
        self.time_s, self.crashed = 0.0, False

    def command(self, wp_world_m, wp_yaw_rad: float) -> None:
        """Fly toward ``wp_world_m`` (3,) and face ``wp_yaw_rad`` (ValueError if not finite)."""
        wp = np.asarray(wp_world_m, dtype=np.float64)
        if wp.shape != (3,) or not np.isfinite(wp).all() or not math.isfinite(wp_yaw_rad):
            raise ValueError(f"waypoint must be 3 finite numbers and a finite yaw, got {wp_world_m}, {wp_yaw_rad}")
        self.command_pos_m, self.command_yaw_rad = wp, float(wp_yaw_rad)

    def tick(self) -> StepResult:
        """Advance one tick; sets :attr:`crashed` (the tracker stops the drone at the contact point)."""
        a = waypoint_to_action(self.world.pos_world_m, self.world.yaw_rad, self.command_pos_m,
                               self.command_yaw_rad, self.wide)
        res = self.world.step(a)
        self.crashed = bool(res.crashed[0])
        self.time_s += self.tick_s
        return res

    def render(self) -> Frame:
        """RGB-D frame from the current pose (batch axis of 1)."""
        w = self.world
        offs = w.mover_offsets_m() if self.course.movers else None
        return self.camera.render_one(w.pos_world_m, w.rot_world_body, offs)
