"""Fly whole episodes and record what happened (the basis of eval, plots, play and the demo)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..env import rewards as R
from ..env.scan_env import ScanNavEnv

PolicyFn = Callable[[dict, dict], np.ndarray]
"""(observation, info) -> action (3,). Learned policies use the observation; oracles may use the pose in info."""


@dataclass
class EpisodeRecord:
    """One flown episode."""

    path_world_m: np.ndarray
    """(T+1, 3) positions, start included."""
    yaw_rad: np.ndarray
    """(T+1,) headings."""
    terms: dict[str, float]
    """Sum of each reward term over the episode."""
    ret: float
    """Episode return."""
    length: int
    """Steps flown."""
    success: bool
    """Goal reached without ground-truth contact."""
    crash: bool
    """Ended by a ground-truth contact or leaving the bounds."""
    collision: bool
    """Ended by (or saw) an onboard-detected collision."""
    truncated: bool
    """Ended by the step limit."""
    path_length_m: float
    """Distance flown."""
    time_to_goal_s: float | None
    """Simulated time to reach the goal (None if not reached)."""
    frames: list = field(default_factory=list)
    """Optional per-step (rgb, depth, info) for videos and the 3-D map."""
    rot_world_body: list = field(default_factory=list)
    """Optional per-step body attitudes (for fusing depth into a map)."""


def oracle_policy(env: ScanNavEnv) -> PolicyFn:
    """The scripted route follower, reading the pose from ``info``."""
    from .scripted import MoverAwareFollower, RouteFollower

    if env.course.movers:  # wait for moving walls and nets (privileged: reads the true mover state)
        rf = MoverAwareFollower(env.course, env.task.world, env.cfg.world.flight)
    else:
        rf = RouteFollower(env.course.route_m, env.cfg.world.flight)
    return lambda obs, info: rf.act_pose(info["pos_world_m"], info["yaw_rad"])


def fly_episode(env: ScanNavEnv, policy: PolicyFn, seed: int | None = None, options: dict | None = None,
                record_frames: bool = False) -> EpisodeRecord:
    """Run ``policy`` in ``env`` for one episode."""
    obs, info = env.reset(seed=seed, options=options)
    path, yaws = [info["pos_world_m"]], [info["yaw_rad"]]
    terms = {t: 0.0 for t in R.TERMS}
    frames, rots = [], []
    ret, n = 0.0, 0
    any_collision = False
    while True:
        if record_frames:
            frames.append((obs.get("rgb"), obs.get("depth"), dict(info)))
            rots.append(env.task.world.rot_world_body[0].copy())
        obs, r, term, trunc, info = env.step(policy(obs, info))
        ret += r
        n += 1
        for t in R.TERMS:
            terms[t] += info[f"reward/{t}"]
        any_collision |= info["collision"]
        path.append(info["pos_world_m"])
        yaws.append(info["yaw_rad"])
        if term or trunc:
            break
    if record_frames:
        frames.append((obs.get("rgb"), obs.get("depth"), dict(info)))
        rots.append(env.task.world.rot_world_body[0].copy())
    dt = env.cfg.world.flight.action_period_s
    return EpisodeRecord(
        path_world_m=np.array(path), yaw_rad=np.array(yaws), terms=terms, ret=ret, length=n,
        success=info["success"], crash=info["crash"], collision=any_collision, truncated=trunc,
        path_length_m=info["path_length_m"], time_to_goal_s=n * dt if info["success"] else None,
        frames=frames, rot_world_body=rots,
    )
