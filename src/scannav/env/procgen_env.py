"""Environments on generated courses: ``ScanNav-Procgen-v0`` and its vector form.

Every anchor that generalises trains on a new random layout every episode or
from a refreshed pool (Aerial Gym's navigation task, Loquercio et al. 2021,
NavRL); the paper's SCAN trains on one course and is tested in an unknown one
(§4.2, §6.1). Here each episode flies a course drawn from a seeded
:class:`CourseStream`:

* ``pool_size = 0``: a fresh course every episode;
* ``pool_size = P``: a pool of P generated courses; each episode draws one of
  them, and every ``refresh_every_episodes`` finished episodes the oldest pool
  course is replaced by a new one (generation stays off the hot path).

Optionally a share ``mix_prob`` of episodes flies one of ``mix_courses`` (e.g.
the paper's static and dynamic courses), a **difficulty curriculum** moves the
difficulty of newly generated courses by success rate (Aerial Gym style: up a
step above ``curriculum_up`` success over the last ``curriculum_window``
episodes, down a step below ``curriculum_down``), and **camera-noise domain
randomisation** (paper §6.2) draws the noise parameters per episode.

Each sub-env of :class:`ProcgenVectorEnv` flies its own course: the vector env
is :class:`~scannav.env.vector_env.ScanNavVectorEnv` over a
:class:`~scannav.env.multi_course.MultiCourseTask`, which keeps one single-drone
:class:`~scannav.env.core.TaskBatch` per sub-env (swapped when that sub-env's
next episode flies another course) but renders and scores all sub-envs in one
batched call each. The CSS table (§3.1.2)
is one table shared by all courses: its subsets are fractions of each route.

With ``EnvConfig.goal_obs`` (the goal-conditioned navigator) every sub-env gets
the ``goal`` observation of :class:`~scannav.env.scan_env.ScanNavEnv`, following
the default waypoints of the course it flies now; ``goal_anywhere_prob`` of
:class:`ProcgenEnvConfig` mixes in courses with start and goal anywhere along
the route and no H sign (``ProcgenConfig.goal_anywhere``).

Course seeds: the k-th generated course of stream ``seed`` uses generator seed
``seed * 100_000 + k`` (``k < 100_000``), so training streams with ``seed < 10``
never reach the test seeds from ``TEST_SEED_BASE`` (10**6) up.
"""

from __future__ import annotations

from dataclasses import replace

import gymnasium as gym
import numpy as np

from ..world.course import Course
from .config import EnvConfig
from .multi_course import MultiCourseTask
from .procgen_stream import (STREAM_STRIDE, TEST_SEED_BASE, VALIDATION_SEED_BASE, CourseStream,  # noqa: F401
                             ProcgenEnvConfig, random_noise)
from .scan_env import ScanNavEnv, make_spaces
from .starts import CSSTable
from .vector_env import ScanNavVectorEnv

__all__ = ["STREAM_STRIDE", "TEST_SEED_BASE", "VALIDATION_SEED_BASE", "CourseStream", "MultiCourseTask",
           "ProcgenEnv", "ProcgenEnvConfig", "ProcgenVectorEnv", "random_noise"]


class ProcgenVectorEnv(ScanNavVectorEnv):
    """N envs, each flying its own generated course (see module doc); the native vector env's contract.

    Arguments: ``num_envs``, ``config`` (:class:`EnvConfig`), ``procgen`` (:class:`ProcgenEnvConfig`),
    ``obs_mode`` (overrides the config's), ``css_table``.
    """

    def __init__(self, num_envs: int = 16, config: EnvConfig | None = None,
                 procgen: ProcgenEnvConfig | None = None, obs_mode: str | None = None,
                 css_table: CSSTable | None = None):
        cfg = config or EnvConfig()
        if obs_mode is not None:
            cfg = replace(cfg, obs_mode=obs_mode)
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        self.cfg, self.procgen, self.num_envs = cfg, procgen or ProcgenEnvConfig(), num_envs
        self.task = MultiCourseTask(cfg, self.procgen, num_envs, css_table)  # type: ignore[assignment]
        from gymnasium.vector.utils import batch_space
        self.single_observation_space, self.single_action_space = make_spaces(cfg)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._next_waypoints: dict = {}

    def set_waypoints(self, i: int, waypoints) -> None:
        """Not available here: each episode flies another course (its default waypoints follow its route)."""
        raise ValueError("ProcgenVectorEnv.set_waypoints: each episode flies a new generated course, so a fixed "
                         "waypoint list cannot apply; the default list follows each course's route")

    @property
    def difficulty(self) -> float:
        """The curriculum's current difficulty of new generated courses (logged as ``charts/difficulty``)."""
        return self.task.difficulty

    @property
    def course(self) -> Course:  # type: ignore[override]
        """Sub-env 0's current course (each sub-env has its own: ``task.courses``)."""
        return self.task.courses[0]


class ProcgenEnv(gym.Env):
    """``ScanNav-Procgen-v0``: :class:`~scannav.env.scan_env.ScanNavEnv` on a new generated course each episode.

    Same spaces, rewards, episode end and info as ScanNavEnv (whose env card applies), plus
    ``info["course"]`` (the course's name) at reset. ``reset(seed=s)`` restarts the course stream from
    ``s`` too, so equal seeds give equal courses and equal episodes. Arguments: ``config``
    (:class:`EnvConfig`), ``procgen`` (:class:`ProcgenEnvConfig`), ``obs_mode``.
    """

    metadata = {"render_modes": [], "render_fps": 4}

    def __init__(self, config: EnvConfig | None = None, procgen: ProcgenEnvConfig | None = None,
                 obs_mode: str | None = None):
        cfg = config or EnvConfig()
        if obs_mode is not None:
            cfg = replace(cfg, obs_mode=obs_mode)
        self.cfg, self.procgen = cfg, procgen or ProcgenEnvConfig()
        self.observation_space, self.action_space = make_spaces(cfg)
        self.stream = CourseStream(self.procgen)
        self.css_table = CSSTable(cfg.start.n_subsets)
        self.inner: ScanNavEnv | None = None
        self._spec: tuple | None = None
        self._noise_rng = np.random.default_rng([self.procgen.seed, 0x401CE])

    @property
    def course(self) -> Course | None:
        """The course of the current episode."""
        return None if self.inner is None else self.inner.course

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            super().reset(seed=seed)  # a bad seed raises here, before anything changes
            self.stream = CourseStream(self.procgen, seed=seed)
            self._noise_rng = np.random.default_rng([self.procgen.seed, 0x401CE, int(seed)])
        saved = self.stream.state_dict()
        try:
            spec = self.stream.draw()
            inner = self._inner_for(spec, seed)
            obs, info = inner.reset(seed=seed, options=options)  # bad options raise here
        except Exception:
            self.stream.load_state_dict(saved)  # nothing changes on a bad call
            raise
        self.inner, self._spec = inner, spec
        return obs, {**info, "course": inner.course.name}

    def _inner_for(self, spec: tuple, seed: int | None) -> ScanNavEnv:
        rng = None if self.inner is None else self.inner.task.rngs[0]
        goal_rng = None if self.inner is None or self.inner.task.tracker is None else self.inner.task.goal_rngs[0]
        cfg = self.cfg
        if self.procgen.noise_randomisation:
            cfg = replace(cfg, noise=random_noise(self._noise_rng, self.procgen.noise_prob))
        inner = ScanNavEnv(self.stream.course(spec), config=cfg, css_table=self.css_table)
        if rng is not None and seed is None:
            inner.task.rngs[0] = rng  # the env's randomness goes on across courses
            if goal_rng is not None:
                inner.task.goal_rngs[0] = goal_rng
        return inner

    def step(self, action):
        if self.inner is None:
            raise RuntimeError("ProcgenEnv.step before reset")
        obs, r, term, trunc, info = self.inner.step(action)
        if term or trunc:
            self.stream.episode_done(bool(info["success"]), {self._spec}, self._spec)
        return obs, r, term, trunc, info
