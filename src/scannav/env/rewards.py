"""The four reward terms of SCAN (paper §3, §5.1, §7), each a named pure function.

The paper trains with an obstacle-avoidance (collision) reward, an area
reward, a goal reward and a motivation reward, "in a multi-objective fashion"
(§7). It gives the constants -1, +1 and +5 (see the issue) but not the
motivation formula. Ours is potential-based shaping on route progress:

    motivation = scale * (phi_{t+1} - phi_t),
    phi = s - off_route_per_m * max(0, d - corridor_m)

where ``s`` is the arc length of the drone's projection on the course route
and ``d`` its distance from the route. It is proportional to the movement,
with a positive coefficient when the movement is progress along the course
and a negative one otherwise, which is what the paper describes; being a
potential difference it does not change the optimal policy (Ng et al. 1999),
so it only speeds learning.

The off-route term closes a shaping trap found in training: with ``phi = s``
alone, flying *beside* the static course's curved pipe (3.7 m off the route)
projects onto the pipe and earns the same progress as flying through it, up
to the wall the pipe pierces, a dead end. PPO learned exactly that
(deterministic runs ended at x = 30.2-31 m, 2-2.5 m beside the pipe). With
the term (0.5 m free, then 4 m of progress lost per metre), those positions
are worth less than the pipe's entrance, so the detour no longer pays.

Every term is logged by the env as ``info["reward/<name>"]``; the step reward
is their sum (:func:`compose`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TERMS = ("collision", "area", "goal", "motivation")
"""Names of the reward terms, in logging order."""


@dataclass(frozen=True)
class RewardConfig:
    """Scales of the four reward terms."""

    collision: float = -1.0
    """Reward on an onboard-detected collision (paper: -1)."""
    area: float = 1.0
    """Reward for entering each next area for the first time in the episode (paper: +1)."""
    goal: float = 5.0
    """Reward for reaching the goal region (paper: +5)."""
    motivation_per_m: float = 1.0
    """Motivation reward per metre of progress along the route (negative when regressing).

    1.0 rather than the 0.1 of the first version: at 0.1 (at most 0.06 per
    action) a policy trained on the static course learned to hover in front
    of the first window wall until the step limit, because hovering never
    risks the -1; at 1.0 a full-gas step earns 0.6, still below the area and
    goal rewards, and stalling costs real return (see REPORT.md).
    """
    corridor_m: float = 0.5
    """Distance from the route within which the motivation potential is plain arc length, metres."""
    off_route_per_m: float = 4.0
    """Potential lost per metre beyond ``corridor_m`` from the route (in metres of progress)."""


def collision_reward(collision: bool, cfg: RewardConfig) -> float:
    """``cfg.collision`` if the onboard detector flags a collision this step, else 0."""
    return cfg.collision if collision else 0.0


def area_reward(area_idx: int, best_area_idx: int, cfg: RewardConfig) -> tuple[float, int]:
    """Area reward and the updated best area index.

    ``area_idx`` is the index of the area the drone is in now (-1 if none),
    ``best_area_idx`` the furthest area already rewarded this episode (the start
    area counts as reached). Entering a later area pays ``cfg.area`` once per
    newly reached area; going back and forth pays nothing more.
    """
    if area_idx > best_area_idx:
        return cfg.area * (area_idx - best_area_idx), area_idx
    return 0.0, best_area_idx


def goal_reward(reached_goal: bool, cfg: RewardConfig) -> float:
    """``cfg.goal`` on the step the drone enters the goal region, else 0."""
    return cfg.goal if reached_goal else 0.0


def motivation_potential(s_m, d_m, cfg: RewardConfig):
    """``phi = s - off_route_per_m * max(0, d - corridor_m)`` (metres; scalars or arrays), see module doc."""
    return s_m - cfg.off_route_per_m * np.maximum(0.0, np.asarray(d_m, dtype=np.float64) - cfg.corridor_m)


def motivation_reward(progress_prev_m: float, progress_now_m: float, cfg: RewardConfig) -> float:
    """``cfg.motivation_per_m`` times the change of the potential :func:`motivation_potential` (module doc)."""
    return cfg.motivation_per_m * (progress_now_m - progress_prev_m)


def compose(terms: dict[str, float]) -> float:
    """Total step reward: the sum of the named terms."""
    missing = set(TERMS) - set(terms)
    if missing:
        raise ValueError(f"reward terms missing: {sorted(missing)}")
    return float(sum(terms[t] for t in TERMS))
