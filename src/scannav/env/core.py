"""The SCAN task over a batch of worlds: one step = fly, render, detect, reward.

This is the orchestration shared by the single Gymnasium env and the native
vector env (dm_control's Task/Physics split: :class:`~scannav.world.world.WorldBatch`
is the physics, this module is the task). Everything heavy is a batched numba
kernel: the flight sweep, the ray caster and the RANSAC detector all take the
whole batch in one call; the per-env Python work is only reward bookkeeping.

With ``EnvConfig.goal_obs`` the task also tracks each drone's waypoint list (the
goal-conditioned "navigator", beyond the paper, see :mod:`scannav.env.goal`): a
:class:`~scannav.env.goal.WaypointTracker` advanced after every step, and the
body-frame goal vector of the observation key ``goal``. Its optional noise comes
from per-env generators of its own, so that switching ``goal_obs`` off leaves
every other random stream, and so every seeded result, exactly as before.
Success stays the course's goal region (paper §3); the waypoints only guide.

With ``EnvConfig.frame_stack`` = k > 1 the image keys hold the last k observed
frames, newest first (:mod:`scannav.env.frame_stack`): reset fills the history
with the reset frame, each step shifts it by one and writes the new frame. With
k = 1 no history exists and every array, space and checkpoint is as before.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..perception.obstacles import ObstacleDetector
from ..sensors.camera import Camera
from ..world.course import Course
from ..world.route import Route
from ..world.world import WorldBatch
from . import rewards as R
from .config import EnvConfig
from .frame_stack import FrameStack, check_stack_state
from .goal import GOAL_KEY, WaypointTracker, first_waypoint_ahead, goal_observation, route_waypoints
from .noise import apply_noise
from .starts import CSSTable, StartSampler, StartState

GOAL_RNG_TAG = 0x60A1
"""Goal-noise generators are ``default_rng([seed, GOAL_RNG_TAG])``: their own streams, apart from the env's."""


@dataclass
class StepOut:
    """Batched result of :meth:`TaskBatch.step` (arrays have the batch first)."""

    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    terms: dict[str, np.ndarray]
    """Reward per term, (B,) each."""
    collision: np.ndarray
    """Onboard-detected collision (paper §3), (B,) bool."""
    crash: np.ndarray
    """Ground-truth contact or leaving the bounds, (B,) bool."""
    success: np.ndarray
    """Goal reached without ground-truth contact, (B,) bool."""
    obstacle_distance_m: np.ndarray
    """Onboard obstacle distance from the drone centre, (B,) (inf when none visible)."""


class TaskBatch:
    """B independent SCAN episodes stepped together."""

    def __init__(self, course: Course, cfg: EnvConfig, n: int, css_table: CSSTable | None = None, *,
                 camera: Camera | None = None, route: Route | None = None,
                 detector: ObstacleDetector | None = None, stack_frames: bool = True):
        """``camera``, ``route`` and ``detector`` may be passed in, already built for this course and config
        (they hold no per-episode state), so that tasks can share them. ``stack_frames`` False: keep no frame
        history even with ``cfg.frame_stack`` > 1 (a caller that renders and stacks the frames itself, as
        :class:`~scannav.env.multi_course.MultiCourseTask` does, and never calls :meth:`render`)."""
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        self.course, self.cfg, self.n = course, cfg, n
        self.world = WorldBatch(course, cfg.world, n)
        self.camera = camera if camera is not None else Camera(course.geometry, cfg.world.camera)
        self.detector = detector if detector is not None else ObstacleDetector(cfg.world.camera, cfg.detector, seed=0)
        self.route = route if route is not None else Route(course.route_m)
        self.css_table = css_table if css_table is not None else CSSTable(cfg.start.n_subsets)
        self.samplers = [StartSampler(course, cfg.start, self.css_table, route=self.route) for _ in range(n)]
        fl = cfg.world.flight
        self.max_steps = cfg.max_steps or int(2.5 * self.route.length_m / fl.max_forward_step_m) + 50
        self._area_lo = np.array([a.region.lo_m for a in course.areas], dtype=np.float64).reshape(-1, 3)
        self._area_hi = np.array([a.region.hi_m for a in course.areas], dtype=np.float64).reshape(-1, 3)
        self._goal_lo = np.asarray(course.goal.region.lo_m, dtype=np.float64)
        self._goal_hi = np.asarray(course.goal.region.hi_m, dtype=np.float64)
        # Per-episode bookkeeping.
        self.rngs: list[np.random.Generator] = [np.random.default_rng(i) for i in range(n)]
        self.starts: list[StartState | None] = [None] * n
        self.progress_m = np.zeros(n)
        self.best_area = np.full(n, -1, dtype=np.int64)
        self.ep_return = np.zeros(n)
        self.ep_len = np.zeros(n, dtype=np.int64)
        self.ep_terms = {t: np.zeros(n) for t in R.TERMS}
        self.ep_path_m = np.zeros(n)
        self.frame = None
        cam = cfg.world.camera
        self.frames: FrameStack | None = (FrameStack(n, cfg.frame_stack, cam.height_px, cam.width_px,
                                                     cfg.frame_stride)
                                          if cfg.frame_stack > 1 and stack_frames else None)
        """The last ``frame_stack`` observed frames (None with frame_stack = 1 or ``stack_frames`` False)."""
        # The goal observation (only with goal_obs: nothing is built or drawn otherwise).
        self.tracker: WaypointTracker | None = None
        if cfg.goal_obs:
            g = cfg.goal
            self.goal_limit_m = g.distance_limit_m(cfg.world.camera.max_range_m)
            self.route_m = np.asarray(course.route_m, dtype=np.float64)
            self.goal_center_m = np.asarray(course.goal.region.center_m, dtype=np.float64)
            self.default_waypoints_m, self.default_waypoint_s_m = route_waypoints(
                self.route_m, g.waypoint_spacing_m, self.goal_center_m)
            self.tracker = WaypointTracker(n, g.reach_radius_m)
            self.goal_rngs = [np.random.default_rng([i, GOAL_RNG_TAG]) for i in range(n)]
            self.goal_vec = np.zeros((n, 4), dtype=np.float32)

    # -- queries ---------------------------------------------------------------
    @property
    def area_boxes_m(self) -> tuple[np.ndarray, np.ndarray]:
        """The course areas' boxes, world frame, metres: (lo (A, 3), hi (A, 3)), in route order."""
        return self._area_lo, self._area_hi

    @property
    def goal_box_m(self) -> tuple[np.ndarray, np.ndarray]:
        """The goal region's box, world frame, metres: (lo (3,), hi (3,))."""
        return self._goal_lo, self._goal_hi

    def area_index(self, pos_world_m: np.ndarray) -> np.ndarray:
        """Index of the first area containing each position (B,), -1 if none."""
        if len(self._area_lo) == 0:
            return np.full(len(pos_world_m), -1, dtype=np.int64)
        inside = np.all((pos_world_m[:, None] >= self._area_lo) & (pos_world_m[:, None] <= self._area_hi), axis=2)
        return np.where(inside.any(axis=1), inside.argmax(axis=1), -1)

    def in_goal(self, pos_world_m: np.ndarray) -> np.ndarray:
        """True where the position is inside the goal region (B,)."""
        return np.all((pos_world_m >= self._goal_lo) & (pos_world_m <= self._goal_hi), axis=1)

    @property
    def waypoint_index(self) -> np.ndarray:
        """(B,) index of each drone's current target in its waypoint list (goal_obs only)."""
        return self.tracker.index.copy()

    @property
    def target_world_m(self) -> np.ndarray:
        """(B, 3) each drone's current target, world frame, metres (goal_obs only)."""
        return self.tracker.target()

    # -- episode control ---------------------------------------------------------
    def seed(self, i: int, seed: int | None) -> None:
        """Re-seed env ``i``'s generator (Gymnasium's reset(seed=...))."""
        self.rngs[i] = np.random.default_rng(seed)
        self.samplers[i].restart_schedule()
        if self.tracker is not None:
            self.goal_rngs[i] = np.random.default_rng(None if seed is None else [int(seed), GOAL_RNG_TAG])

    def reset(self, i: int, start: StartState | None = None, waypoints: np.ndarray | None = None) -> None:
        """Start a new episode in env ``i`` from ``start`` or a sampled start state.

        With goal_obs, ``waypoints`` (K, 3) (already validated) is the episode's list; None = the default list
        (the route every ``waypoint_spacing_m``), from the first waypoint ahead of the start's route position.
        """
        if waypoints is not None and self.tracker is None:
            raise ValueError("waypoints need EnvConfig.goal_obs = True")
        rng = self.rngs[i]
        # Movers are re-drawn along their path first (paper §6), so RSP checks clearance against them.
        self.world.randomize_movers(i, rng)
        if start is None:
            start = self.samplers[i].sample(rng, self.world.mover_offsets_m()[i])
        self.world.reset(i, start.pos_world_m, start.yaw_rad, rng, randomize_movers=False)
        self.starts[i] = start
        if self.frames is not None:  # the episode's first render fills the whole history
            self.frames.restart(i)
        pos = self.world.pos_world_m[i : i + 1]
        self.progress_m[i] = self._potential(pos)[0]
        self.best_area[i] = self.area_index(pos)[0]
        self.ep_return[i] = 0.0
        self.ep_len[i] = 0
        self.ep_path_m[i] = 0.0
        for t in R.TERMS:
            self.ep_terms[t][i] = 0.0
        if self.tracker is not None:
            if waypoints is None:  # RSP/CSS starts lie mid-route: skip the waypoints behind the start
                s0 = float(self.route.project(pos)[0])
                wps, wps_s = self.episode_default_waypoints(i)
                self.tracker.reset(i, wps, first_waypoint_ahead(wps_s, s0))
                self.tracker.update(self.world.pos_world_m, idx=i)
                self.update_goal_obs(np.array([i]))
            else:
                self.set_waypoints(i, waypoints)

    def episode_default_waypoints(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Env ``i``'s default list for a new episode: (waypoints (K, 3), arc length (K,)), world frame, metres.

        The course's list at ``waypoint_spacing_m``, or, with ``waypoint_spacing_max_m``, the route resampled at a
        spacing drawn from env ``i``'s goal generator (so it is reproducible per seed and restored with it)."""
        g = self.cfg.goal
        if not g.randomized_spacing:
            return self.default_waypoints_m, self.default_waypoint_s_m
        spacing_m = float(self.goal_rngs[i].uniform(g.waypoint_spacing_m, g.waypoint_spacing_max_m))
        return route_waypoints(self.route_m, spacing_m, self.goal_center_m)

    def set_waypoints(self, i: int, waypoints: np.ndarray) -> None:
        """Env ``i`` follows ``waypoints`` (K, 3) (validated) from the first on, now; its goal vector follows."""
        if self.tracker is None:
            raise ValueError("waypoints need EnvConfig.goal_obs = True")
        self.tracker.reset(i, waypoints, 0)
        self.tracker.update(self.world.pos_world_m, idx=i)
        self.update_goal_obs(np.array([i]))

    def update_goal_obs(self, idx: np.ndarray | None = None) -> None:
        """Recompute the goal vector of envs ``idx`` (default: all) from the tracker's current targets."""
        w, g = self.world, self.cfg.goal
        sel = np.arange(self.n) if idx is None else np.asarray(idx, dtype=np.int64)
        tgt = self.tracker.target()
        # Each env draws its noise (if any) from its own goal generator: deterministic per seed.
        self.goal_vec[sel] = goal_observation(w.pos_world_m[sel], w.rot_world_body[sel], tgt[sel], self.goal_limit_m,
                                              g, [self.goal_rngs[i] for i in sel])

    def end_episode(self, i: int) -> None:
        """Feed env ``i``'s finished episode return to the CSS table (paper §3.1.2)."""
        if self.starts[i] is not None:
            self.samplers[i].episode_done(self.starts[i], float(self.ep_return[i]))

    # -- checkpointing -------------------------------------------------------------
    _WORLD_ARRAYS = ("pos_world_m", "vel_world_mps", "acc_world_mps2", "yaw_rad", "rot_world_body",
                     "mover_s_m", "mover_dir", "action_count")
    _TASK_ARRAYS = ("progress_m", "best_area", "ep_return", "ep_len", "ep_path_m")

    def state_dict(self) -> dict:
        """Everything needed to continue every episode bit-identically (plain types and numpy arrays)."""
        starts = [None if st is None else {"pos": st.pos_world_m.copy(), "yaw": st.yaw_rad, "kind": st.kind,
                                           "subset": st.subset} for st in self.starts]
        return {
            "n": self.n,
            "world": {k: getattr(self.world, k).copy() for k in self._WORLD_ARRAYS},
            "task": {k: getattr(self, k).copy() for k in self._TASK_ARRAYS},
            "ep_terms": {t: v.copy() for t, v in self.ep_terms.items()},
            "rngs": [r.bit_generator.state for r in self.rngs],
            "starts": starts,
            "next_css": [sm.next_css for sm in self.samplers],
            "css": self.css_table.state_dict(),
            **({} if self.tracker is None else {"goal": {
                "tracker": self.tracker.state_dict(), "rngs": [r.bit_generator.state for r in self.goal_rngs],
                "vec": self.goal_vec.copy()}}),
            # Only with a history: a frame_stack = 1 state keeps exactly its keys.
            **({} if self.frames is None else {"frame_stack": self.frames.state_dict()}),
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict` output (same course and batch size), then re-render."""
        if int(state["n"]) != self.n:
            raise ValueError(f"env state is for {state['n']} envs, this batch has {self.n}")
        if ("goal" in state) != (self.tracker is not None):
            raise ValueError(f"env state was saved with goal_obs = {'goal' in state}, this env has goal_obs = "
                             f"{self.tracker is not None}")
        check_stack_state(state, self.frames)
        if self.tracker is not None:
            self.tracker.load_state_dict(state["goal"]["tracker"])
            for r, st in zip(self.goal_rngs, state["goal"]["rngs"]):
                r.bit_generator.state = st
            self.goal_vec[...] = np.asarray(state["goal"]["vec"], dtype=np.float32)
        for k in self._WORLD_ARRAYS:
            getattr(self.world, k)[...] = np.asarray(state["world"][k])
        for k in self._TASK_ARRAYS:
            getattr(self, k)[...] = np.asarray(state["task"][k])
        for t in R.TERMS:
            self.ep_terms[t][...] = np.asarray(state["ep_terms"][t])
        for r, st in zip(self.rngs, state["rngs"]):
            r.bit_generator.state = st
        self.starts = [None if st is None else StartState(np.asarray(st["pos"], dtype=np.float64), float(st["yaw"]),
                                                          str(st["kind"]), int(st["subset"])) for st in state["starts"]]
        for sm, flag in zip(self.samplers, state["next_css"]):
            sm.next_css = bool(flag)
        self.css_table.load_state_dict(state["css"])
        # Re-render the current frame without consuming the noise generator: the continuation must draw
        # the same noise as the uninterrupted run (the observation itself is restored by the collector).
        saved = self.rngs[0].bit_generator.state
        self.render()
        self.rngs[0].bit_generator.state = saved
        if self.frames is not None:  # after the re-render: the saved history holds the frames as observed
            self.frames.load_state_dict(state["frame_stack"])

    def _potential(self, pos_world_m: np.ndarray) -> np.ndarray:
        """Motivation potential (metres of route progress, less the off-route penalty) per position."""
        s, d = self.route.project_with_distance(pos_world_m)
        return R.motivation_potential(s, d, self.cfg.reward)

    # -- stepping ----------------------------------------------------------------
    def render(self, idx: np.ndarray | None = None, with_ids: bool = False):
        """Render the onboard cameras of envs ``idx`` (default: all) into :attr:`frame`; applies the optional noise."""
        w = self.world
        full = idx is None or self.frame is None
        sel = slice(None) if full else idx  # after resets, only those envs need a new first observation
        frame = self.camera.render(w.pos_world_m[sel], w.rot_world_body[sel], w.mover_offsets_m()[sel],
                                   with_ids=with_ids)
        if self.cfg.noise.enabled:
            frame.depth_m, frame.rgb = apply_noise(frame.depth_m, frame.rgb, self.cfg.noise, self.rngs[0],
                                                   max_range_m=self.cfg.world.camera.max_range_m)
        if full:
            self.frame = frame
        else:
            self.frame.depth_m[idx] = frame.depth_m
            self.frame.rgb[idx] = frame.rgb
        if self.frames is not None:
            self.frames.record(sel, frame.depth_m, frame.rgb)
        return self.frame

    def step(self, actions: np.ndarray) -> StepOut:
        """Advance all envs one high-level action; the caller resets finished envs."""
        res = self.world.step(actions)  # validates actions; raises before changing anything
        if self.frames is not None:  # every frame one action older; render() writes the new one
            self.frames.shift()
        frame = self.render()
        det = self.detector.detect_batch(frame.depth_m, self.world.rot_world_body, rng=self.rngs[0])
        return self.score(res, np.asarray(det.collision, dtype=bool), np.asarray(det.min_distance_m, dtype=np.float64))

    def score(self, res, collision: np.ndarray, obstacle_distance_m: np.ndarray) -> StepOut:
        """Rewards, termination and bookkeeping after the flight ``res`` (a :class:`WorldBatch.step` result)
        and the onboard detection of the new frames (``collision`` (B,) bool, ``obstacle_distance_m`` (B,))."""
        pos = self.world.pos_world_m
        crash = res.crashed | res.out_of_bounds
        goal = self.in_goal(pos) & ~(crash & self.cfg.goal_reached_requires_no_crash)
        area_now = self.area_index(pos)
        progress = self._potential(pos)
        cfg = self.cfg.reward
        terms = {t: np.zeros(self.n) for t in R.TERMS}
        for i in range(self.n):
            terms["collision"][i] = R.collision_reward(bool(collision[i]), cfg)
            terms["area"][i], self.best_area[i] = R.area_reward(int(area_now[i]), int(self.best_area[i]), cfg)
            terms["goal"][i] = R.goal_reward(bool(goal[i]), cfg)
            terms["motivation"][i] = R.motivation_reward(self.progress_m[i], progress[i], cfg)
        self.progress_m[:] = progress
        reward = sum(terms[t] for t in R.TERMS)
        self.ep_len += 1
        self.ep_return += reward
        self.ep_path_m += res.path_m
        for t in R.TERMS:
            self.ep_terms[t] += terms[t]
        terminated = crash | goal | (collision & self.cfg.terminate_on_collision)
        truncated = (self.ep_len >= self.max_steps) & ~terminated
        if self.tracker is not None:  # advance reached waypoints, then the goal vector of the new poses
            self.tracker.update(pos)
            self.update_goal_obs()
        return StepOut(reward, terminated, truncated, terms, collision, crash, goal & ~crash, obstacle_distance_m)

    def observation(self, i: int | slice | None = None) -> dict[str, np.ndarray]:
        """Observation dict from the last render, for env ``i`` (or the whole batch)."""
        f = self.frame
        sel = slice(None) if i is None else i
        out = {}
        if self.frames is not None:
            rgb, depth = self.frames.observation(sel)
        else:
            rgb, depth = f.rgb[sel], f.depth_m[sel][..., None]
        if self.cfg.obs_mode in ("rgb", "rgbd"):
            out["rgb"] = rgb
        if self.cfg.obs_mode in ("depth", "rgbd"):
            out["depth"] = depth
        if self.tracker is not None:
            out[GOAL_KEY] = self.goal_vec[sel].copy()
        return out
