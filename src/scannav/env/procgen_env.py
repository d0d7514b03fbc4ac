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

Course seeds: the k-th generated course of stream ``seed`` uses generator seed
``seed * 100_000 + k`` (``k < 100_000``), so training streams with ``seed < 10``
never reach the test seeds from ``TEST_SEED_BASE`` (10**6) up.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace

import gymnasium as gym
import numpy as np

from ..world.course import Course
from ..world.course_yaml import load_course
from ..world.procgen import ProcgenConfig, generate_course
from . import rewards as R
from .config import EnvConfig
from ..perception.obstacles import ObstacleDetector
from ..sensors.camera import Camera
from ..world.route import Route
from .core import StepOut, TaskBatch
from .noise import NoiseConfig, apply_noise_frames
from .scan_env import ScanNavEnv, make_spaces
from .starts import CSSTable
from .vector_env import ScanNavVectorEnv

TEST_SEED_BASE = 1_000_000
"""Generator seeds of held-out test courses start here; training streams stay below."""
VALIDATION_SEED_BASE = 2_000_000
"""Generator seeds of the validation courses (``scannav watch`` on a procgen run) start here."""
STREAM_STRIDE = 100_000
"""Courses per training stream: stream ``s`` uses generator seeds ``s * STREAM_STRIDE + k``."""


@dataclass(frozen=True)
class ProcgenEnvConfig:
    """Where the courses of a procgen env come from (see module doc)."""

    seed: int = 0
    """Course stream seed (0..9 keeps clear of the test seeds)."""
    difficulty: float = 0.5
    """Difficulty in [0, 1] of generated courses (the curriculum's starting point)."""
    difficulty_spread: float = 0.25
    """Each new course's difficulty is drawn from [difficulty - spread, difficulty] (clipped to [0, 1]), so
    easier courses stay in the mix."""
    pool_size: int = 64
    """Courses in the pool; 0 = a fresh course every episode."""
    refresh_every_episodes: int = 16
    """Finished episodes (over all sub-envs) between replacing the pool's oldest course."""
    mix_courses: tuple[str, ...] = ()
    """Fixed courses (shipped names or YAML paths) also flown, e.g. ("static", "dynamic")."""
    mix_prob: float = 0.0
    """Share of episodes that fly one of ``mix_courses``."""
    curriculum: bool = False
    """Move the difficulty of new courses by success rate."""
    curriculum_window: int = 200
    """Episodes the success rate is measured over (the difficulty changes at most once per window)."""
    curriculum_up: float = 0.7
    """Success rate above which the difficulty rises a step."""
    curriculum_down: float = 0.6
    """Success rate below which the difficulty falls a step."""
    curriculum_step: float = 0.05
    """Difficulty step."""
    noise_randomisation: bool = False
    """Draw camera-noise parameters per episode (paper §6.2); the episode's noise is off with 1 - noise_prob."""
    noise_prob: float = 0.8
    """Share of episodes with camera noise when ``noise_randomisation`` is on."""
    generator: ProcgenConfig = field(default_factory=ProcgenConfig)
    """Generator settings (its ``difficulty`` is replaced per course)."""

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> None:
            raise ValueError(f"ProcgenEnvConfig.{name} {why}, got {getattr(self, name)!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed < TEST_SEED_BASE // STREAM_STRIDE:
            bad("seed", f"must be an integer in [0, {TEST_SEED_BASE // STREAM_STRIDE})")
        for name in ("difficulty", "difficulty_spread", "mix_prob", "curriculum_up", "curriculum_down",
                     "curriculum_step", "noise_prob"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and 0 <= v <= 1):
                bad(name, "must be a number in [0, 1]")
        for name, lo in (("pool_size", 0), ("refresh_every_episodes", 1), ("curriculum_window", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                bad(name, f"must be an integer >= {lo}")
        if self.curriculum_down > self.curriculum_up:
            bad("curriculum_down", f"must be <= curriculum_up {self.curriculum_up}")
        if self.mix_prob > 0 and not self.mix_courses:
            bad("mix_prob", "needs mix_courses")
        if not isinstance(self.mix_courses, tuple):
            bad("mix_courses", "must be a tuple of course names or paths")


def random_noise(rng: np.random.Generator, prob: float) -> NoiseConfig:
    """Camera noise for one episode (paper §6.2): off with 1 - ``prob``, else parameters spanning the default
    profile to a Kinect-like one (disparity quantisation, up to 8% dropout, RGB noise up to 8 levels)."""
    if rng.random() >= prob:
        return NoiseConfig(enabled=False)
    scale = float(rng.uniform(0.5, 3.0))
    return NoiseConfig(
        enabled=True, depth_sigma_base_m=0.0012 * scale, depth_sigma_quad_per_m=0.0019 * scale,
        depth_dropout_prob=float(rng.uniform(0.0, 0.08)),
        disparity_fb_px_m=float(rng.uniform(35.0, 60.0)) if rng.random() < 0.5 else 0.0,
        rgb_noise_std=float(rng.uniform(0.0, 8.0)), rgb_brightness_jitter=float(rng.uniform(0.0, 0.25)))


class CourseStream:
    """The seeded supply of courses for one env (see module doc); state is plain data for checkpoints."""

    def __init__(self, cfg: ProcgenEnvConfig, seed: int | None = None, first_k: int = 0):
        """``seed`` is mixed into the draw generator; ``first_k`` is the stream position of the first course
        (parallel streams, e.g. Ray workers, start at different positions so that they fly different courses)."""
        self.cfg = cfg
        self.rng = np.random.default_rng([cfg.seed, 0xC0FFEE] + ([] if seed is None else [int(seed)]))
        self.next_k = int(first_k)
        self.difficulty = float(cfg.difficulty)
        self.recent: deque[bool] = deque(maxlen=cfg.curriculum_window)
        self.since_change = 0
        self.finished = 0
        self._cache: dict[tuple, Course] = {}
        self.pool: list[tuple] = [self._new_spec() for _ in range(cfg.pool_size)]
        for spec in self.pool:  # generate the pool up front, off the stepping path
            self.course(spec)

    # A spec names a course reproducibly: ("gen", generator seed, difficulty) or ("fixed", name).
    def _new_spec(self) -> tuple:
        cfg = self.cfg
        d = float(np.clip(self.difficulty - self.rng.uniform(0.0, cfg.difficulty_spread), 0.0, 1.0))
        seed = cfg.seed * STREAM_STRIDE + self.next_k % STREAM_STRIDE
        self.next_k += 1
        return ("gen", int(seed), round(d, 4))

    def course(self, spec: tuple) -> Course:
        """The course a spec names (generated or loaded once, then cached while in use)."""
        if spec not in self._cache:
            if spec[0] == "gen":
                self._cache[spec] = generate_course(spec[1], spec[2], self.cfg.generator)
            else:
                self._cache[spec] = load_course(spec[1])
        return self._cache[spec]

    def draw(self) -> tuple:
        """The spec of the next episode's course."""
        cfg = self.cfg
        if cfg.mix_courses and self.rng.random() < cfg.mix_prob:
            return ("fixed", cfg.mix_courses[int(self.rng.integers(len(cfg.mix_courses)))])
        if cfg.pool_size == 0:
            return self._new_spec()
        return self.pool[int(self.rng.integers(len(self.pool)))]

    def episode_done(self, success: bool, in_use: set) -> None:
        """Count a finished episode: the pool refresh and the curriculum; drop cached courses not in use."""
        cfg = self.cfg
        self.finished += 1
        if cfg.curriculum:
            self.recent.append(bool(success))
            self.since_change += 1
            if self.since_change >= cfg.curriculum_window and len(self.recent) == cfg.curriculum_window:
                rate = float(np.mean(self.recent))
                step = cfg.curriculum_step if rate > cfg.curriculum_up else -cfg.curriculum_step if rate < cfg.curriculum_down else 0.0
                if step:
                    self.difficulty = float(np.clip(self.difficulty + step, 0.0, 1.0))
                    self.since_change = 0
        if cfg.pool_size and self.finished % cfg.refresh_every_episodes == 0:
            self.pool.pop(0)
            self.pool.append(self._new_spec())
        keep = set(self.pool) | in_use
        for spec in [s for s in self._cache if s not in keep and s[0] == "gen"]:  # fixed courses stay loaded
            del self._cache[spec]

    def state_dict(self) -> dict:
        return {"rng": self.rng.bit_generator.state, "next_k": self.next_k, "difficulty": self.difficulty,
                "recent": [bool(x) for x in self.recent], "since_change": self.since_change,
                "finished": self.finished, "pool": [list(s) for s in self.pool]}

    def load_state_dict(self, state: dict) -> None:
        self.rng.bit_generator.state = state["rng"]
        self.next_k, self.difficulty = int(state["next_k"]), float(state["difficulty"])
        self.recent = deque((bool(x) for x in state["recent"]), maxlen=self.cfg.curriculum_window)
        self.since_change, self.finished = int(state["since_change"]), int(state["finished"])
        self.pool = [_spec(s) for s in state["pool"]]


def _spec(s) -> tuple:
    return ("gen", int(s[1]), float(s[2])) if s[0] == "gen" else ("fixed", str(s[1]))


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

    def reset(self, i: int, start=None) -> None:
        """Start env ``i``'s next episode on a course drawn from the stream (a new task if it changed)."""
        spec = self.stream.draw()
        old = self.tasks[i]
        if spec != self.specs[i]:
            new = self._task(spec)
            new.rngs[0] = old.rngs[0]  # the env's own stream of randomness goes on
            new.samplers[0]._next_css = old.samplers[0]._next_css
            self.tasks[i], self.specs[i] = new, spec
            self.world = _Poses(self.tasks)
        if self.pcfg.noise_randomisation:
            self.noise[i] = random_noise(self._noise_rng, self.pcfg.noise_prob)
        self.tasks[i].reset(0, start)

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
    from dataclasses import asdict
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
        cfg = self.cfg
        if self.procgen.noise_randomisation:
            cfg = replace(cfg, noise=random_noise(self._noise_rng, self.procgen.noise_prob))
        inner = ScanNavEnv(self.stream.course(spec), config=cfg, css_table=self.css_table)
        if rng is not None and seed is None:
            inner.task.rngs[0] = rng  # the env's randomness goes on across courses
        return inner

    def step(self, action):
        if self.inner is None:
            raise RuntimeError("ProcgenEnv.step before reset")
        obs, r, term, trunc, info = self.inner.step(action)
        if term or trunc:
            self.stream.episode_done(bool(info["success"]), {self._spec})
        return obs, r, term, trunc, info
