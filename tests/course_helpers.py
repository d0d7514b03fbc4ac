"""Test helpers shared by the course tests: a ground-truth flight of the privileged route follower."""

from __future__ import annotations

import numpy as np

from scannav.config import WorldConfig
from scannav.eval.scripted import MoverAwareFollower
from scannav.world.world import WorldBatch


def fly_oracle(course, max_steps: int) -> tuple[bool, str]:
    """Ground-truth flight of the route follower (mover-aware) from the start centre: (reached the goal without
    contact, why not)."""
    world = WorldBatch(course, WorldConfig(), 1)
    world.reset(0, course.start.region.center_m, course.start.yaw_rad, None)
    pilot = MoverAwareFollower(course, world, WorldConfig().flight)
    lo, hi = np.asarray(course.goal.region.lo_m), np.asarray(course.goal.region.hi_m)
    for _ in range(max_steps):
        res = world.step(pilot.act_pose(world.pos_world_m[0], float(world.yaw_rad[0]))[None])
        if res.crashed[0]:
            return False, f"contact at {world.pos_world_m[0].round(2)}"
        if np.all(world.pos_world_m[0] >= lo) and np.all(world.pos_world_m[0] <= hi):
            return True, ""
    return False, "time out"


def oracle_step_budget(course) -> int:
    """Actions allowed: four times the route at the full 0.6 m step, plus 200 for waiting on movers."""
    length = float(np.linalg.norm(np.diff(course.route_m, axis=0), axis=1).sum())
    return int(4 * length / 0.6) + 200
