"""A native Gymnasium vector env: N SCAN episodes in one process, one batched kernel call per step.

Gymnasium's Sync/Async vector envs step N copies of a single env; with 2
cores, process-level parallelism only adds IPC. Here the N worlds are one
:class:`~scannav.env.core.TaskBatch`, so the flight sweep, the ray caster and
the detector each run once per step for all N (and numba spreads them over
the cores).

Autoreset follows ``AutoresetMode.SAME_STEP``: when env i ends, the returned
observation is already the first observation of its next episode, and the
final observation and info are in ``info["final_obs"]`` / ``info["final_info"]``
(masked by ``info["_final_obs"]``). The CSS table is shared by all N envs.

With ``EnvConfig.goal_obs`` the observation has the key ``goal`` (N, 4) and the
info ``waypoint_index`` (N,) and ``target_world_m`` (N, 3), as in
:class:`~scannav.env.scan_env.ScanNavEnv`; each env follows its course's
default waypoint list (:meth:`ScanNavVectorEnv.set_waypoints` gives one env its
own list from its next episode on).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..world.course import Course
from ..world.world import as_real_array
from . import rewards as R
from .config import EnvConfig
from .core import TaskBatch
from .goal import validate_waypoints
from .scan_env import make_spaces, resolve_course
from .starts import CSSTable


class ScanNavVectorEnv(VectorEnv):
    """N SCAN envs stepped as one batch (see module doc). Arguments as :class:`ScanNavEnv` plus ``num_envs``."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, course: str | Course = "static", num_envs: int = 16, obs_mode: str | None = None,
                 config: EnvConfig | None = None, css_table: CSSTable | None = None):
        cfg = config or EnvConfig()
        if obs_mode is not None:
            cfg = replace(cfg, obs_mode=obs_mode)
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.cfg = cfg
        self.course = resolve_course(course)
        self.num_envs = num_envs
        self.task = TaskBatch(self.course, cfg, num_envs, css_table)
        self.single_observation_space, self.single_action_space = make_spaces(cfg)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._next_waypoints: dict[int, np.ndarray] = {}

    @property
    def css_table(self) -> CSSTable:
        """The CSS statistics shared by the N envs."""
        return self.task.css_table

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        """Reset all N envs; ``seed`` an int (env i gets ``seed + i``) or a list of N ints/None.

        Bad seeds or any options raise ValueError before any env is touched.
        """
        if options is not None and not isinstance(options, Mapping):
            raise ValueError(f"ScanNavVectorEnv.reset: options must be a dict or None, got {type(options).__name__}")
        if options:
            raise ValueError(f"ScanNavVectorEnv.reset takes no options, got {', '.join(sorted(map(repr, options)))}")
        if seed is not None:
            seeds = self._check_seeds(seed)
            for i, s in enumerate(seeds):
                self.task.seed(i, s)
        for i in range(self.num_envs):
            self.task.reset(i, None, self._next_waypoints.get(i))
        self.task.render()
        return self._obs(), self._pose_info()

    def _check_seeds(self, seed) -> list[int | None]:
        def ok(s) -> bool:
            return isinstance(s, (int, np.integer)) and not isinstance(s, (bool, np.bool_)) and s >= 0

        if ok(seed):
            return [int(seed) + i for i in range(self.num_envs)]
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
            raise ValueError(f"reset: seed must be non-negative, got {seed}")
        if not isinstance(seed, (list, tuple, np.ndarray)):
            raise ValueError(f"reset: seed must be a non-negative int or a list of {self.num_envs} of them "
                             f"(or None), got {type(seed).__name__}")
        seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"reset: expected {self.num_envs} seeds, got {len(seeds)}")
        bad = [(i, s) for i, s in enumerate(seeds) if s is not None and not ok(s)]
        if bad:
            raise ValueError(f"reset: seeds must be non-negative ints or None, got {bad[0][1]!r} for env {bad[0][0]}")
        return [None if s is None else int(s) for s in seeds]

    def step(self, actions):
        a = as_real_array(actions, (self.num_envs, 3), "actions")  # ValueError before anything changes
        out = self.task.step(a)
        info: dict[str, Any] = {f"reward/{t}": out.terms[t].copy() for t in R.TERMS}
        info.update(collision=out.collision.copy(), crash=out.crash.copy(), success=out.success.copy(),
                    obstacle_distance_m=out.obstacle_distance_m.copy())
        done = out.terminated | out.truncated
        if done.any():
            obs_before = self._obs()
            ep_info = self._episode_info()
            final_obs = {k: v.copy() for k, v in obs_before.items()}
            final_info = {k: v.copy() for k, v in ep_info.items()}
            final_info.update({k: v for k, v in info.items()})
            done_idx = np.flatnonzero(done)
            for i in done_idx:
                self.task.end_episode(i)
                self.task.reset(i, None, self._next_waypoints.get(int(i)))
            self.task.render(done_idx)
            info["final_obs"] = final_obs
            info["final_info"] = final_info
            info["_final_obs"] = done.copy()
            info["_final_info"] = done.copy()
        info.update(self._pose_info())
        return self._obs(), out.reward.astype(np.float64), out.terminated.copy(), out.truncated.copy(), info

    def set_waypoints(self, i: int, waypoints) -> None:
        """Env ``i`` follows ``waypoints`` (K >= 1 points [x, y, z], world frame, metres, inside its course's
        bounds) in every episode from its next reset on; None goes back to the course's default list.
        Needs goal_obs; ValueError naming the problem before anything changes."""
        if not self.cfg.goal_obs:
            raise ValueError("set_waypoints: waypoints need EnvConfig.goal_obs = True")
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < self.num_envs:
            raise ValueError(f"set_waypoints: env index must be an int in [0, {self.num_envs}), got {i!r}")
        if waypoints is None:
            self._next_waypoints.pop(int(i), None)
            return
        b = self.course.bounds
        self._next_waypoints[int(i)] = validate_waypoints(waypoints, b.lo_m, b.hi_m)

    def state_dict(self) -> dict:
        """The full state of all N episodes and the CSS table (for bit-identical resume)."""
        return self.task.state_dict()

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict` output."""
        self.task.load_state_dict(state)

    def _obs(self) -> dict[str, np.ndarray]:
        return {k: np.ascontiguousarray(v) for k, v in self.task.observation().items()}

    def _episode_info(self) -> dict[str, np.ndarray]:
        t = self.task
        info = {
            "episode_return": t.ep_return.copy(),
            "episode_length": t.ep_len.copy(),
            "path_length_m": t.ep_path_m.copy(),
            "start_kind": np.array([s.kind if s else "D" for s in t.starts]),
            "start_subset": np.array([s.subset if s else -1 for s in t.starts]),
        }
        for term in R.TERMS:
            info[f"episode_reward/{term}"] = t.ep_terms[term].copy()
        return info

    def _pose_info(self) -> dict[str, np.ndarray]:
        t = self.task
        info = {"pos_world_m": t.world.pos_world_m.copy(), "yaw_rad": t.world.yaw_rad.copy(),
                "area": t.best_area.copy(), "progress_m": t.progress_m.copy()}
        if self.cfg.goal_obs:
            info.update(waypoint_index=t.waypoint_index, target_world_m=t.target_world_m)
        return info
