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
:class:`MultiCourseTask`, which keeps one single-drone
:class:`~scannav.env.core.TaskBatch` per sub-env and swaps it for a new one
when that sub-env's next episode flies another course. The CSS table (§3.1.2)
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

from dataclasses import asdict, replace

import gymnasium as gym
import numpy as np

from ..perception.obstacles import ObstacleDetector
from ..sensors.camera import Camera
from ..world.course import Course
from ..world.route import Route
from . import rewards as R
from .config import EnvConfig
from .core import GOAL_RNG_TAG, StepOut, TaskBatch
from .goal import GOAL_KEY
from .noise import NoiseConfig, apply_noise_frames
from .procgen_stream import (STREAM_STRIDE, TEST_SEED_BASE, VALIDATION_SEED_BASE, CourseStream,  # noqa: F401
                             ProcgenEnvConfig, _spec, random_noise)
from .scan_env import ScanNavEnv, make_spaces
from .starts import CSSTable
from .vector_env import ScanNavVectorEnv

__all__ = ["STREAM_STRIDE", "TEST_SEED_BASE", "VALIDATION_SEED_BASE", "CourseStream", "MultiCourseTask",
           "ProcgenEnv", "ProcgenEnvConfig", "ProcgenVectorEnv", "random_noise"]


class _Poses:
    """``world.pos_world_m`` / ``world.yaw_rad`` of a :class:`MultiCourseTask`, gathered from its sub-tasks."""

    def __init__(self, tasks: list[TaskBatch]):
        self._tasks = tasks

    @property
    def pos_world_m(self) -> np.ndarray:
        return np.concatenate([t.world.pos_world_m for t in self._tasks])

    @property
    def yaw_rad(self) -> np.ndarray:
        return np.concatenate([t.world.yaw_rad for t in self._tasks])


class MultiCourseTask:
    """N single-drone tasks, each on its own course, behind :class:`~scannav.env.core.TaskBatch`'s interface.

    What :class:`~scannav.env.vector_env.ScanNavVectorEnv` reads of its task is provided here: ``step``,
    ``reset(i)``, ``end_episode(i)``, ``seed``, ``render``, ``observation``, the per-episode arrays and
    ``world.pos_world_m``/``yaw_rad``. ``reset(i)`` draws env ``i``'s next course from the stream.

    Each sub-env flies and is scored by its own task (its course's flight, route, areas and goal), while
    the parts that do not depend on the course run once for the whole batch: the camera noise (one
    vectorised call over every frame, a config per frame) and the onboard detector (one RANSAC call).
    Camera and route of a course are built once and shared by every sub-env on that course.
    """

    def __init__(self, cfg: EnvConfig, pcfg: ProcgenEnvConfig, n: int, css_table: CSSTable | None = None):
        self.cfg, self.pcfg, self.n = cfg, pcfg, n
        self.css_table = css_table if css_table is not None else CSSTable(cfg.start.n_subsets)
        self.stream = CourseStream(pcfg)
        self._kits: dict[tuple, tuple[Camera, Route]] = {}
        self.detector = ObstacleDetector(cfg.world.camera, cfg.detector, seed=0)
        self.specs = [self.stream.draw() for _ in range(n)]
        self.tasks = [self._task(s) for s in self.specs]
        for i, t in enumerate(self.tasks):
            t.rngs[0] = np.random.default_rng(i)
            if t.tracker is not None:
                t.goal_rngs[0] = np.random.default_rng([i, GOAL_RNG_TAG])
        self.noise = [cfg.noise] * n
        """Camera noise of each sub-env's current episode."""
        self.world = _Poses(self.tasks)
        self._det_rng = np.random.default_rng([pcfg.seed, 0xDE7EC7])
        self._pix_rng = np.random.default_rng([pcfg.seed, 0x9015E])
        self._noise_rng = np.random.default_rng([pcfg.seed, 0x401CE])
        self._last_success = np.zeros(n, dtype=bool)
        cam = cfg.world.camera
        self.depth_m = np.full((n, cam.height_px, cam.width_px), cam.max_range_m, np.float32)
        self.rgb = np.zeros((n, cam.height_px, cam.width_px, 3), np.uint8)

    def _task(self, spec: tuple) -> TaskBatch:
        course = self.stream.course(spec)
        if spec not in self._kits:
            self._kits[spec] = (Camera(course.geometry, self.cfg.world.camera), Route(course.route_m))
        camera, route = self._kits[spec]
        return TaskBatch(course, self.cfg, 1, self.css_table, camera=camera, route=route, detector=self.detector)

    # -- per-episode arrays (read-only views gathered from the sub-tasks) ---------------------------------
    def _cat(self, name: str) -> np.ndarray:
        return np.concatenate([getattr(t, name) for t in self.tasks])

    ep_return = property(lambda self: self._cat("ep_return"))
    ep_len = property(lambda self: self._cat("ep_len"))
    ep_path_m = property(lambda self: self._cat("ep_path_m"))
    best_area = property(lambda self: self._cat("best_area"))
    progress_m = property(lambda self: self._cat("progress_m"))
    starts = property(lambda self: [t.starts[0] for t in self.tasks])
    ep_terms = property(lambda self: {k: np.concatenate([t.ep_terms[k] for t in self.tasks]) for k in R.TERMS})
    waypoint_index = property(lambda self: self._cat("waypoint_index"))
    target_world_m = property(lambda self: self._cat("target_world_m"))

    @property
    def courses(self) -> list[Course]:
        """The course each sub-env is flying now."""
        return [t.course for t in self.tasks]

    @property
    def difficulty(self) -> float:
        """The curriculum's current difficulty of new courses."""
        return self.stream.difficulty

    # -- episode control ----------------------------------------------------------------------------------
    def seed(self, i: int, seed: int | None) -> None:
        self.tasks[i].seed(0, seed)

    def end_episode(self, i: int) -> None:
        self.tasks[i].end_episode(0)
        self.stream.episode_done(bool(self._last_success[i]), set(self.specs))
        for spec in [k for k in self._kits if k not in self.stream._cache]:
            del self._kits[spec]

    def reset(self, i: int, start=None, waypoints=None) -> None:
        """Start env ``i``'s next episode on a course drawn from the stream (a new task if it changed)."""
        spec = self.stream.draw()
        old = self.tasks[i]
        if spec != self.specs[i]:
            new = self._task(spec)
            new.rngs[0] = old.rngs[0]  # the env's own stream of randomness goes on
            new.samplers[0]._next_css = old.samplers[0]._next_css
            if new.tracker is not None:
                new.goal_rngs[0] = old.goal_rngs[0]
            self.tasks[i], self.specs[i] = new, spec
            self.world = _Poses(self.tasks)
        if self.pcfg.noise_randomisation:
            self.noise[i] = random_noise(self._noise_rng, self.pcfg.noise_prob)
        self.tasks[i].reset(0, start, waypoints)

    # -- stepping -----------------------------------------------------------------------------------------
    def render(self, idx: np.ndarray | None = None, with_ids: bool = False) -> None:
        """Render the frames of envs ``idx`` (default: all), then their noise in one call."""
        sel = np.arange(self.n) if idx is None else np.asarray(idx, dtype=np.int64)
        if len(sel) == 0:
            return
        for i in sel:
            w = self.tasks[i].world
            f = self.tasks[i].camera.render(w.pos_world_m, w.rot_world_body, w.mover_offsets_m(), with_ids=with_ids)
            self.depth_m[i], self.rgb[i] = f.depth_m[0], f.rgb[0]
        cfgs = [self.noise[i] for i in sel]
        if any(c.enabled for c in cfgs):
            d, c = apply_noise_frames(self.depth_m[sel], self.rgb[sel], cfgs, self._pix_rng,
                                      max_range_m=self.cfg.world.camera.max_range_m)
            self.depth_m[sel], self.rgb[sel] = d, c

    def step(self, actions: np.ndarray) -> StepOut:
        res = [t.world.step(actions[i:i + 1]) for i, t in enumerate(self.tasks)]
        self.render()
        rot = np.concatenate([t.world.rot_world_body for t in self.tasks])
        det = self.detector.detect_batch(self.depth_m, rot, rng=self._det_rng)
        coll = np.asarray(det.collision, dtype=bool)
        dist = np.asarray(det.min_distance_m, dtype=np.float64)
        outs = [t.score(r, coll[i:i + 1], dist[i:i + 1]) for i, (t, r) in enumerate(zip(self.tasks, res))]
        cat = lambda name: np.concatenate([getattr(o, name) for o in outs])  # noqa: E731
        out = StepOut(cat("reward"), cat("terminated"), cat("truncated"),
                      {k: np.concatenate([o.terms[k] for o in outs]) for k in R.TERMS},
                      coll, cat("crash"), cat("success"), dist)
        self._last_success = out.success.copy()
        return out

    def observation(self, i: int | slice | None = None) -> dict[str, np.ndarray]:
        sel = slice(None) if i is None else i
        out = {}
        if self.cfg.obs_mode in ("rgb", "rgbd"):
            out["rgb"] = self.rgb[sel]
        if self.cfg.obs_mode in ("depth", "rgbd"):
            out["depth"] = self.depth_m[sel][..., None]
        if self.cfg.goal_obs:  # each sub-task's own waypoints on its own course
            out[GOAL_KEY] = np.concatenate([t.goal_vec for t in self.tasks])[sel]
        return out

    # -- checkpointing --------------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {"n": self.n, "stream": self.stream.state_dict(), "specs": [list(s) for s in self.specs],
                "tasks": [t.state_dict() for t in self.tasks], "noise": [_noise_dict(c) for c in self.noise],
                "rngs": {k: getattr(self, k).bit_generator.state for k in ("_det_rng", "_pix_rng", "_noise_rng")},
                "frames": {"depth_m": self.depth_m.copy(), "rgb": self.rgb.copy()},
                "last_success": self._last_success.copy()}

    def load_state_dict(self, state: dict) -> None:
        if int(state["n"]) != self.n:
            raise ValueError(f"env state is for {state['n']} envs, this batch has {self.n}")
        self.stream.load_state_dict(state["stream"])
        self.specs = [_spec(s) for s in state["specs"]]
        self.tasks = [self._task(s) for s in self.specs]
        for t, st in zip(self.tasks, state["tasks"]):
            t.load_state_dict(st)
        self.noise = [NoiseConfig(**nz) for nz in state["noise"]]
        self.world = _Poses(self.tasks)
        for k, st in state["rngs"].items():
            getattr(self, k).bit_generator.state = st
        self.depth_m[...] = np.asarray(state["frames"]["depth_m"])
        self.rgb[...] = np.asarray(state["frames"]["rgb"])
        self._last_success = np.asarray(state["last_success"], dtype=bool).copy()


def _noise_dict(n: NoiseConfig) -> dict:
    return asdict(n)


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
            self.stream.episode_done(bool(info["success"]), {self._spec})
        return obs, r, term, trunc, info
