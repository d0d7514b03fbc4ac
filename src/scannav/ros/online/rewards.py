"""The reward terms of learning after deployment, computed on board (see :mod:`scannav.ros.online`).

The named terms of :mod:`scannav.env.rewards`; the reward of the action taken
at step t is known at step t+1: ``collision`` from the onboard detection of
frame t+1; ``motivation`` from odometry: progress along the course route when
a course is given, else the displacement along the episode's initial heading
(horizontal unit vector of the yaw at the episode's first step); ``area`` and
``goal`` (on entering the goal box) only with a course.

A navigator (a policy with a goal input) learns toward its commanded target
instead: ``motivation`` is the decrease of the path still to fly, the distance
to the current target plus the rest of the waypoint list after it (taken from
the :class:`~scannav.ros.goal_input.GoalStatus` of the decision, so both ends of
a step use the same target: potential-based, like the route potential in
training), and ``goal`` pays when the node reports the last waypoint reached.
The course's goal box is not used then: the commanded goal is the goal.
"""

from __future__ import annotations

import math

import numpy as np

from scannav.env import rewards as R
from scannav.world.route import Route

from ..safety import Pose


def path_to_fly_m(pos_world_m: np.ndarray, target) -> float:
    """Distance from ``pos_world_m`` to the target of ``target`` (a GoalStatus) plus the list after it, metres."""
    return float(np.linalg.norm(np.asarray(pos_world_m, dtype=np.float64) - target.target_world_m)) + target.remaining_m


class OnboardReward:
    """The reward terms computable from odometry + onboard detection (+ the course, if known)."""

    def __init__(self, cfg: R.RewardConfig, course=None) -> None:
        self.cfg, self.course = cfg, course
        self.route = Route(course.route_m) if course is not None else None
        self.origin_m = np.zeros(3)
        self.heading = np.array([1.0, 0.0, 0.0])
        self.best_area = -1

    def area_index(self, pos_world_m: np.ndarray) -> int:
        """Index of the first course area containing the position, -1 if none (or no course)."""
        if self.course is None:
            return -1
        return next((i for i, a in enumerate(self.course.areas) if a.region.contains(pos_world_m)), -1)

    def progress_m(self, pos_world_m: np.ndarray) -> float:
        """Motivation potential on the course route (see :mod:`scannav.env.rewards`), or displacement
        along the episode's initial heading without a course, metres."""
        if self.route is not None:
            s, d = self.route.project_with_distance(pos_world_m)
            return float(R.motivation_potential(s, d, self.cfg))
        return float(np.dot(np.asarray(pos_world_m) - self.origin_m, self.heading))

    def start_episode(self, pose: Pose) -> None:
        """A new episode begins at ``pose``: its heading and start area are the reference."""
        self.origin_m = np.array(pose.pos_world_m, dtype=np.float64)
        self.heading = np.array([math.cos(pose.yaw_rad), math.sin(pose.yaw_rad), 0.0])
        self.best_area = self.area_index(pose.pos_world_m)

    def step(self, pos_prev_m: np.ndarray, pos_now_m: np.ndarray, collision: bool, target=None,
             reached: bool = False) -> tuple[dict[str, float], bool, bool]:
        """Terms of a move from ``pos_prev_m`` to ``pos_now_m``; returns (terms, terminated, goal).

        ``target``: a navigator's :class:`~scannav.ros.goal_input.GoalStatus` at the decision (None for a
        policy without a goal input); ``reached``: the node reported its last waypoint reached after the move.
        """
        terms = {t: 0.0 for t in R.TERMS}
        terms["collision"] = R.collision_reward(bool(collision), self.cfg)
        if target is not None:  # a navigator: progress and goal toward its commanded target
            terms["motivation"] = R.motivation_reward(-path_to_fly_m(pos_prev_m, target),
                                                      -path_to_fly_m(pos_now_m, target), self.cfg)
            goal = bool(reached) and not collision
        else:
            terms["motivation"] = R.motivation_reward(self.progress_m(pos_prev_m), self.progress_m(pos_now_m),
                                                      self.cfg)
            goal = False
            if self.course is not None:
                # Entering the goal pays, staying does not: onboard, nobody resets the drone out of the goal box.
                region = self.course.goal.region
                goal = region.contains(pos_now_m) and not region.contains(pos_prev_m) and not collision
        if self.course is not None:
            terms["area"], self.best_area = R.area_reward(self.area_index(pos_now_m), self.best_area, self.cfg)
        terms["goal"] = R.goal_reward(goal, self.cfg)
        return terms, bool(collision) or goal, goal
