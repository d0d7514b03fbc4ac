"""N single-drone SCAN tasks, each on its own course, stepped as one batch (the procgen vector env's task).

:class:`MultiCourseTask` keeps one single-drone :class:`~scannav.env.core.TaskBatch` per sub-env (its
course's flight, start sampler, route, areas, goal and waypoints, and its checkpoint format), but the
per-step work runs once for the whole batch, as in the single-course vector env:

* the sub-tasks' pose and bookkeeping arrays are row views of batch arrays owned here, so poses and
  episode statistics are read and written without gathering;
* one ray-casting kernel call renders every sub-env on its own course (:mod:`.multi_render`);
* scoring (goal region, area, route progress, the four reward terms, termination, waypoints and the
  goal vector) is vectorised over the sub-envs, on per-course data stacked per row
  (:class:`~scannav.world.route.RouteStack`, padded area boxes); each row's arithmetic is the one
  ``TaskBatch.score`` does for that sub-env alone, so every output stays bit-identical;
* a sub-task whose sub-env moved on to another course is kept, per course, and reused by the next
  sub-env that draws that course (a fresh TaskBatch/WorldBatch cost ~1 ms per reset).

Only the flight (one small kernel per course: each course has its own collision scene) and the start
sampling stay per sub-env.

With ``EnvConfig.frame_stack`` > 1 the frame history of every sub-env is one batch
:class:`~scannav.env.frame_stack.FrameStack` here, fed by the same protocol as a TaskBatch's
(restart on reset, shift per step, record after each render), so it stacks exactly as a
TaskBatch does; the sub-tasks keep none (a course change happens only at a reset, which
restarts the history anyway).
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np

from ..perception.obstacles import ObstacleDetector
from ..sensors.camera import Camera
from ..world.course import Course
from ..world.route import Route, RouteStack
from . import rewards as R
from .config import EnvConfig
from .core import GOAL_RNG_TAG, StepOut, TaskBatch
from .frame_stack import FrameStack, check_stack_state
from .goal import GOAL_KEY, goal_observation
from .multi_render import MultiCourseRenderer
from .noise import NoiseConfig, apply_noise_frames
from .procgen_stream import CourseStream, ProcgenEnvConfig, _spec, random_noise
from .starts import CSSTable

_WORLD_VIEWS = ("pos_world_m", "vel_world_mps", "acc_world_mps2", "yaw_rad", "rot_world_body", "action_count")
"""WorldBatch state arrays whose shape does not depend on the course: rows of batch arrays here."""


class _Poses:
    """``world.pos_world_m`` / ``yaw_rad`` / ``rot_world_body`` of a :class:`MultiCourseTask` (batch arrays)."""

    def __init__(self, n: int):
        self.pos_world_m = np.zeros((n, 3))
        self.vel_world_mps = np.zeros((n, 3))
        self.acc_world_mps2 = np.zeros((n, 3))
        self.yaw_rad = np.zeros(n)
        self.rot_world_body = np.zeros((n, 3, 3))
        self.action_count = np.zeros(n, dtype=np.int64)


class _Kit:
    """What a course's sub-tasks share: its camera and route, and its sub-tasks no sub-env flies now."""

    def __init__(self, course: Course, cfg: EnvConfig):
        self.camera = Camera(course.geometry, cfg.world.camera)
        self.route = Route(course.route_m)
        self.free: list[TaskBatch] = []


class MultiCourseTask:
    """N single-drone tasks, each on its own course, behind :class:`~scannav.env.core.TaskBatch`'s interface.

    What :class:`~scannav.env.vector_env.ScanNavVectorEnv` reads of its task is provided here: ``step``,
    ``reset(i)``, ``end_episode(i)``, ``seed``, ``render``, ``observation``, the per-episode arrays and
    ``world.pos_world_m``/``yaw_rad``. ``reset(i)`` draws env ``i``'s next course from the stream;
    ``tasks[i]`` is sub-env i's single-drone task. See the module doc for what runs batched.
    """

    def __init__(self, cfg: EnvConfig, pcfg: ProcgenEnvConfig, n: int, css_table: CSSTable | None = None):
        self.cfg, self.pcfg, self.n = cfg, pcfg, n
        self.css_table = css_table if css_table is not None else CSSTable(cfg.start.n_subsets)
        self.stream = CourseStream(pcfg)
        self._kits: dict[tuple, _Kit] = {}
        self.detector = ObstacleDetector(cfg.world.camera, cfg.detector, seed=0)
        cam = cfg.world.camera
        # Batch arrays; each sub-task's arrays are row views of these (see _install).
        self.world = _Poses(n)
        self.progress_m = np.zeros(n)
        self.best_area = np.full(n, -1, dtype=np.int64)
        self.ep_return_ = np.zeros(n)
        self.ep_len_ = np.zeros(n, dtype=np.int64)
        self.ep_path_m_ = np.zeros(n)
        self.ep_terms_ = {t: np.zeros(n) for t in R.TERMS}
        self.goal_vec = np.zeros((n, 4), dtype=np.float32)
        self.max_steps = np.zeros(n, dtype=np.int64)
        self._routes = RouteStack(n)
        self._renderer = MultiCourseRenderer(n)
        self._area_cap = -1
        self._movers = np.zeros(n, dtype=np.int64)  # movers of each sub-env's course
        self.depth_m = np.full((n, cam.height_px, cam.width_px), cam.max_range_m, np.float32)
        self.rgb = np.zeros((n, cam.height_px, cam.width_px, 3), np.uint8)
        self.frames: FrameStack | None = (FrameStack(n, cfg.frame_stack, cam.height_px, cam.width_px,
                                                     cfg.frame_stride)
                                          if cfg.frame_stack > 1 else None)
        """Every sub-env's last ``frame_stack`` observed frames (None with frame_stack = 1)."""
        self.specs = [self.stream.draw() for _ in range(n)]
        self.tasks: list[TaskBatch] = [None] * n  # type: ignore[list-item]
        for i, s in enumerate(self.specs):
            t = self._new_task(s)
            t.rngs[0] = np.random.default_rng(i)
            if t.tracker is not None:
                t.goal_rngs[0] = np.random.default_rng([i, GOAL_RNG_TAG])
            self._install(i, t)
        self.noise = [cfg.noise] * n
        """Camera noise of each sub-env's current episode."""
        self._det_rng = np.random.default_rng([pcfg.seed, 0xDE7EC7])
        self._pix_rng = np.random.default_rng([pcfg.seed, 0x9015E])
        self._noise_rng = np.random.default_rng([pcfg.seed, 0x401CE])
        self._last_success = np.zeros(n, dtype=bool)

    # -- sub-tasks ------------------------------------------------------------------------------------------
    def _kit(self, spec: tuple) -> _Kit:
        if spec not in self._kits:
            self._kits[spec] = _Kit(self.stream.course(spec), self.cfg)
        return self._kits[spec]

    def _new_task(self, spec: tuple) -> TaskBatch:
        kit = self._kit(spec)
        # The frames are rendered and stacked here, for the whole batch: the sub-task keeps no history.
        return TaskBatch(self.stream.course(spec), self.cfg, 1, self.css_table, camera=kit.camera,
                         route=kit.route, detector=self.detector, stack_frames=False)

    def _take_task(self, spec: tuple) -> TaskBatch:
        """A sub-task for ``spec``: one left by a sub-env that moved on, else a new one. A reused one is
        as good as new: ``reset`` overwrites every per-episode state, and the caller hands over the env's
        generators and CSS alternation, exactly what a new one would get."""
        kit = self._kit(spec)
        return kit.free.pop() if kit.free else self._new_task(spec)

    def _install(self, i: int, t: TaskBatch) -> None:
        """Make ``t`` sub-env i's task: its arrays become row i of the batch arrays (holding its values)."""
        w, row = t.world, slice(i, i + 1)
        for name in _WORLD_VIEWS:
            batch = getattr(self.world, name)
            batch[row] = getattr(w, name)
            setattr(w, name, batch[row])
        for name, batch in (("progress_m", self.progress_m), ("best_area", self.best_area),
                            ("ep_return", self.ep_return_), ("ep_len", self.ep_len_), ("ep_path_m", self.ep_path_m_)):
            batch[row] = getattr(t, name)
            setattr(t, name, batch[row])
        for k in R.TERMS:
            self.ep_terms_[k][row] = t.ep_terms[k]
        t.ep_terms = {k: self.ep_terms_[k][row] for k in R.TERMS}
        if t.tracker is not None:
            self.goal_vec[row] = t.goal_vec
            t.goal_vec = self.goal_vec[row]
        self.tasks[i] = t
        self.max_steps[i] = t.max_steps
        self._routes.set(i, t.route)
        self._renderer.set(i, t.camera)
        self._set_areas(i)
        self._movers[i] = t.world.movers.m

    def _set_areas(self, i: int) -> None:
        """Row i of the stacked area and goal boxes; empty rows (lo = +inf, hi = -inf) pad the area list."""
        if len(self.tasks[i].area_boxes_m[0]) > self._area_cap:
            self._area_cap = len(self.tasks[i].area_boxes_m[0])
            self._area_lo = np.full((self.n, self._area_cap, 3), np.inf)
            self._area_hi = np.full((self.n, self._area_cap, 3), -np.inf)
            self._goal_lo, self._goal_hi = np.zeros((self.n, 3)), np.zeros((self.n, 3))
            rows = [j for j, t in enumerate(self.tasks) if t is not None]
        else:
            rows = [i]
        for j in rows:
            lo, hi = self.tasks[j].area_boxes_m
            k = len(lo)
            self._area_lo[j, :k], self._area_lo[j, k:] = lo, np.inf
            self._area_hi[j, :k], self._area_hi[j, k:] = hi, -np.inf
            self._goal_lo[j], self._goal_hi[j] = self.tasks[j].goal_box_m

    # -- per-episode arrays (copies) --------------------------------------------------------------------------
    ep_return = property(lambda self: self.ep_return_.copy())
    ep_len = property(lambda self: self.ep_len_.copy())
    ep_path_m = property(lambda self: self.ep_path_m_.copy())
    starts = property(lambda self: [t.starts[0] for t in self.tasks])
    ep_terms = property(lambda self: {k: v.copy() for k, v in self.ep_terms_.items()})
    waypoint_index = property(lambda self: np.concatenate([t.waypoint_index for t in self.tasks]))
    target_world_m = property(lambda self: np.concatenate([t.target_world_m for t in self.tasks]))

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
        self.stream.episode_done(bool(self._last_success[i]), set(self.specs), self.specs[i])
        for spec in [k for k in self._kits if not self.stream.is_cached(k)]:
            del self._kits[spec]

    def reset(self, i: int, start=None, waypoints=None) -> None:
        """Start env ``i``'s next episode on a course drawn from the stream (another task if it changed)."""
        spec = self.stream.draw()
        old = self.tasks[i]
        if spec != self.specs[i]:
            new = self._take_task(spec)
            new.rngs[0] = old.rngs[0]  # the env's own stream of randomness goes on
            new.samplers[0].next_css = old.samplers[0].next_css
            if new.tracker is not None:
                new.goal_rngs[0] = old.goal_rngs[0]
            if self.specs[i] in self._kits:
                self._kits[self.specs[i]].free.append(old)
            self._install(i, new)
            self.specs[i] = spec
        if self.pcfg.noise_randomisation:
            self.noise[i] = random_noise(self._noise_rng, self.pcfg.noise_prob)
        self.tasks[i].reset(0, start, waypoints)
        if self.frames is not None:  # the episode's first render fills the whole history
            self.frames.restart(i)

    # -- stepping -----------------------------------------------------------------------------------------
    def _mover_offsets(self, sel: np.ndarray) -> np.ndarray:
        """(K, M, 3) mover offsets of envs ``sel``, each row in its course's mover order (zeros past it)."""
        m = self._movers[sel]
        offs = np.zeros((len(sel), max(1, int(m.max(initial=0))), 3))
        for r in np.flatnonzero(m):
            offs[r, :m[r]] = self.tasks[sel[r]].world.mover_offsets_m()[0]
        return offs

    def render(self, idx: np.ndarray | None = None, with_ids: bool = False) -> None:
        """Render the frames of envs ``idx`` (default: all) (:meth:`render_frames`), then add them to the frame
        history (with frame_stack > 1). (``with_ids`` is accepted for TaskBatch's interface; primitive ids are
        not kept here.)"""
        sel = np.arange(self.n) if idx is None else np.asarray(idx, dtype=np.int64)
        if len(sel) == 0:
            return
        self.render_frames(idx)
        if self.frames is not None:
            self.frames.record(sel, self.depth_m[sel], self.rgb[sel])

    def render_frames(self, idx: np.ndarray | None = None) -> None:
        """Render the frames of envs ``idx`` (default: all) into :attr:`depth_m` / :attr:`rgb` in one kernel
        call, then their noise in one call."""
        sel = np.arange(self.n) if idx is None else np.asarray(idx, dtype=np.int64)
        if len(sel) == 0:
            return
        w, offs = self.world, self._mover_offsets(sel)
        if idx is None:
            self._renderer.render(sel, w.pos_world_m, w.rot_world_body, offs, self.depth_m, self.rgb)
        else:
            cam = self.cfg.world.camera
            depth = np.empty((len(sel), cam.height_px, cam.width_px), np.float32)
            rgb = np.empty((len(sel), cam.height_px, cam.width_px, 3), np.uint8)
            self._renderer.render(sel, w.pos_world_m[sel], w.rot_world_body[sel], offs, depth, rgb)
            self.depth_m[sel], self.rgb[sel] = depth, rgb
        cfgs = [self.noise[i] for i in sel]
        if any(c.enabled for c in cfgs):
            d, c = apply_noise_frames(self.depth_m[sel], self.rgb[sel], cfgs, self._pix_rng,
                                      max_range_m=self.cfg.world.camera.max_range_m)
            self.depth_m[sel], self.rgb[sel] = d, c

    def step(self, actions: np.ndarray) -> StepOut:
        res = [t.world.step(actions[i:i + 1]) for i, t in enumerate(self.tasks)]
        if self.frames is not None:  # every frame one action older; render() writes the new one
            self.frames.shift()
        self.render()
        det = self.detector.detect_batch(self.depth_m, self.world.rot_world_body.copy(), rng=self._det_rng)
        coll = np.asarray(det.collision, dtype=bool)
        dist = np.asarray(det.min_distance_m, dtype=np.float64)
        out = self._score(res, coll, dist)
        self._last_success = out.success.copy()
        return out

    def _score(self, res: list, collision: np.ndarray, obstacle_distance_m: np.ndarray) -> StepOut:
        """``TaskBatch.score`` of every sub-env at once: the same arithmetic per row (module doc)."""
        pos, cfg = self.world.pos_world_m, self.cfg
        crash = np.concatenate([r.crashed for r in res]) | np.concatenate([r.out_of_bounds for r in res])
        goal = np.all((pos >= self._goal_lo) & (pos <= self._goal_hi), axis=1) & \
            ~(crash & cfg.goal_reached_requires_no_crash)
        inside = np.all((pos[:, None] >= self._area_lo) & (pos[:, None] <= self._area_hi), axis=2)
        area_now = np.where(inside.any(axis=1), inside.argmax(axis=1), -1)
        s, d = self._routes.project_with_distance(pos)
        progress = R.motivation_potential(s, d, cfg.reward)
        rc = cfg.reward
        up = area_now > self.best_area
        terms = {"collision": np.where(collision, rc.collision, 0.0),
                 "area": np.where(up, rc.area * (area_now - self.best_area), 0.0),
                 "goal": np.where(goal, rc.goal, 0.0),
                 "motivation": rc.motivation_per_m * (progress - self.progress_m)}
        self.best_area[up] = area_now[up]
        self.progress_m[:] = progress
        reward = sum(terms[t] for t in R.TERMS)
        self.ep_len_ += 1
        self.ep_return_ += reward
        self.ep_path_m_ += np.concatenate([r.path_m for r in res])
        for t in R.TERMS:
            self.ep_terms_[t] += terms[t]
        terminated = crash | goal | (collision & cfg.terminate_on_collision)
        truncated = (self.ep_len_ >= self.max_steps) & ~terminated
        if cfg.goal_obs:
            self._update_goals()
        return StepOut(reward, terminated, truncated, terms, collision, crash, goal & ~crash, obstacle_distance_m)

    def _update_goals(self) -> None:
        """Advance reached waypoints, then every goal vector from the new poses (as each sub-task would)."""
        w, g = self.world, self.cfg.goal
        trackers = [t.tracker for t in self.tasks]
        tgt = np.stack([tr.waypoints[0][tr.index[0]] for tr in trackers])
        # A cheap batched distance picks the envs that may have reached their target; the tracker's own
        # test decides for them (the margin covers the two norms' last-bit differences).
        near = np.linalg.norm(tgt - w.pos_world_m, axis=1) <= trackers[0].reach_radius_m * (1 + 1e-6) + 1e-9
        for i in np.flatnonzero(near):
            trackers[i].update(self.tasks[i].world.pos_world_m)
            tgt[i] = trackers[i].target()[0]
        self.goal_vec[:] = goal_observation(w.pos_world_m, w.rot_world_body, tgt, self.tasks[0].goal_limit_m, g,
                                            [t.goal_rngs[0] for t in self.tasks])

    def observation(self, i: int | slice | None = None) -> dict[str, np.ndarray]:
        sel = slice(None) if i is None else i
        out = {}
        if self.frames is not None:
            rgb, depth = self.frames.observation(sel)
        else:
            rgb, depth = self.rgb[sel], self.depth_m[sel][..., None]
        if self.cfg.obs_mode in ("rgb", "rgbd"):
            out["rgb"] = rgb
        if self.cfg.obs_mode in ("depth", "rgbd"):
            out["depth"] = depth
        if self.cfg.goal_obs:  # each sub-task's own waypoints on its own course
            out[GOAL_KEY] = self.goal_vec[sel].copy()
        return out

    # -- checkpointing (the format of the per-env implementation: a TaskBatch state per sub-env) -------------
    def state_dict(self) -> dict:
        return {"n": self.n, "stream": self.stream.state_dict(), "specs": [list(s) for s in self.specs],
                "tasks": [t.state_dict() for t in self.tasks], "noise": [asdict(c) for c in self.noise],
                "rngs": {k: getattr(self, k).bit_generator.state for k in ("_det_rng", "_pix_rng", "_noise_rng")},
                "frames": {"depth_m": self.depth_m.copy(), "rgb": self.rgb.copy()},
                "last_success": self._last_success.copy(),
                **({} if self.frames is None else {"frame_stack": self.frames.state_dict()})}

    def load_state_dict(self, state: dict) -> None:
        if int(state["n"]) != self.n:
            raise ValueError(f"env state is for {state['n']} envs, this batch has {self.n}")
        check_stack_state(state, self.frames)
        self.stream.load_state_dict(state["stream"])
        self.specs = [_spec(s) for s in state["specs"]]
        for kit in self._kits.values():
            kit.free.clear()
        for i, s in enumerate(self.specs):  # new sub-tasks: their generators are overwritten in place below
            self._install(i, self._new_task(s))
        for t, st in zip(self.tasks, state["tasks"]):
            t.load_state_dict(st)
        self.noise = [NoiseConfig(**nz) for nz in state["noise"]]
        for k, st in state["rngs"].items():
            getattr(self, k).bit_generator.state = st
        self.depth_m[...] = np.asarray(state["frames"]["depth_m"])
        self.rgb[...] = np.asarray(state["frames"]["rgb"])
        self._last_success = np.asarray(state["last_success"], dtype=bool).copy()
        if self.frames is not None:
            self.frames.load_state_dict(state["frame_stack"])
