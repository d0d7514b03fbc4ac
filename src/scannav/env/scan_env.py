"""The SCAN Gymnasium environment (paper §3, §3.1, §4, §6)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..world.course import Course
from ..world.course_yaml import load_course
from ..world.world import as_real_array
from . import rewards as R
from .config import EnvConfig
from .core import StepOut, TaskBatch
from .goal import GOAL_KEY, goal_space_bounds, validate_waypoints
from .starts import CSSTable, StartState


def make_spaces(cfg: EnvConfig) -> tuple[spaces.Dict, spaces.Box]:
    """Observation and action spaces for a config (shared with the vector env). With ``frame_stack`` = k the
    image keys carry k frames, newest first: ``rgb`` 3k channels, ``depth`` k channels."""
    cam = cfg.world.camera
    h, w, k = cam.height_px, cam.width_px, cfg.frame_stack
    obs = {}
    if cfg.obs_mode in ("rgb", "rgbd"):
        obs["rgb"] = spaces.Box(0, 255, (h, w, 3 * k), np.uint8)
    if cfg.obs_mode in ("depth", "rgbd"):
        obs["depth"] = spaces.Box(0.0, np.float32(cam.max_range_m), (h, w, k), np.float32)
    if cfg.goal_obs:  # body-frame unit vector to the target + distance (m), clipped (env/goal.py)
        low, high = goal_space_bounds(cfg.goal.distance_limit_m(cam.max_range_m))
        obs[GOAL_KEY] = spaces.Box(low, high, (4,), np.float32)
    return spaces.Dict(obs), spaces.Box(-1.0, 1.0, (3,), np.float32)


def resolve_course(course: str | Course) -> Course:
    """A Course, or the name/path of one to load."""
    return course if isinstance(course, Course) else load_course(course)


def step_info(task: TaskBatch, out: StepOut, i: int) -> dict[str, Any]:
    """The per-step ``info`` dict of env ``i`` (documented in :class:`ScanNavEnv`)."""
    info: dict[str, Any] = {f"reward/{t}": float(out.terms[t][i]) for t in R.TERMS}
    info.update(
        collision=bool(out.collision[i]),
        crash=bool(out.crash[i]),
        success=bool(out.success[i]),
        obstacle_distance_m=float(out.obstacle_distance_m[i]),
    )
    info.update(reset_info(task, i))
    return info


def reset_info(task: TaskBatch, i: int) -> dict[str, Any]:
    """Pose and episode bookkeeping of env ``i``."""
    st = task.starts[i]
    return {
        "pos_world_m": task.world.pos_world_m[i].copy(),
        "yaw_rad": float(task.world.yaw_rad[i]),
        "area": int(task.best_area[i]),
        "progress_m": float(task.progress_m[i]),
        "start_kind": st.kind if st is not None else "D",
        "start_subset": st.subset if st is not None else -1,
        "episode_return": float(task.ep_return[i]),
        "episode_length": int(task.ep_len[i]),
        "path_length_m": float(task.ep_path_m[i]),
        **({} if task.tracker is None else {"waypoint_index": int(task.tracker.index[i]),
                                            "target_world_m": task.tracker.waypoints[i][task.tracker.index[i]].copy()}),
    }


class ScanNavEnv(gym.Env):
    """SCAN: fly a quadrotor through an obstacle course from onboard RGB-D images.

    ## Description
    The high-level controller of SCAN (Dooraki & Lee, "A Multi-Objective
    Reinforcement Learning Based Controller for Autonomous Navigation in
    Challenging Environments", *Machines* 2022, 10(7), 500): each action
    becomes the next waypoint for a low-level tracking controller, which flies
    there under speed, acceleration and yaw-rate limits in the embedded world
    (swept collision, moving walls and nets). The task is to reach the goal
    (a red "H" sign) at the end of the course while avoiding obstacles.

    ## Action Space
    ``Box(-1, 1, (3,), float32)``: (gas, rotation, elevation). Gas maps to a
    forward step of ``[min_forward_step_m, max_forward_step_m]`` along the new
    heading, rotation to a yaw change of ``±max_yaw_step_rad`` (positive = left),
    elevation to ``±max_climb_step_m`` (positive = up). Out-of-range values are
    clipped. Any array-like of 3 real numbers is taken: numpy arrays of
    float, int or bool dtype, and lists or tuples of numbers (as
    ``Box.sample()`` output, a policy's float32 output or ``[1.0, 0.0, 0.0]``).
    NaN/inf, another shape (no broadcasting: ``(1, 3)`` is refused), a
    complex, string or other non-real dtype, and sequences holding anything
    but real numbers raise ``ValueError`` naming the problem, before anything
    changes: the next valid step is exactly as if the bad call never happened.

    ## Observation Space
    ``Dict`` with, depending on ``obs_mode``, ``rgb``: ``Box(0, 255, (H, W, 3), uint8)``
    and/or ``depth``: ``Box(0, max_range_m, (H, W, 1), float32)`` z-depth in
    metres (no return reads ``max_range_m``). 64x64 by default (paper §3).
    With ``goal_obs`` (off by default; the goal-conditioned "navigator", beyond
    the paper) also ``goal``: ``Box([-1, -1, -1, 0], [1, 1, 1, D], (4,), float32)``,
    the unit vector from the drone to its current target in the body frame
    (x forward, y left, z up; it includes yaw and tilt) and the distance to it
    in metres, clipped to D = ``goal.max_distance_m`` (default: the camera's
    ``max_range_m``). The target is the next point of the episode's waypoint
    list: by default the course route resampled every ``goal.waypoint_spacing_m``
    (5.0 m) ending at the goal region's centre, from the first waypoint ahead of
    the start (with ``goal.waypoint_spacing_max_m`` each episode draws its
    spacing in [``waypoint_spacing_m``, ``waypoint_spacing_max_m``] from the
    goal generator, a training option; the shipped navigator's config flies
    2.5 m); it advances once the drone is within ``goal.reach_radius_m``
    (1.0 m) of it, and the last waypoint stays the target. Optional Gaussian
    noise (``goal.direction_noise_std``, ``goal.distance_noise_std_m``) is drawn
    from goal generators of its own, seeded with the env.

    With ``frame_stack`` = k > 1 (off by default, beyond the paper: its SCAN
    sees one frame) the image keys keep their names and carry the last k
    observed frames, newest first: ``rgb`` ``(H, W, 3k)`` (channels 0:3 the
    current frame, 3:6 the one an action before, ...), ``depth`` ``(H, W, k)``
    (channel 0 the current frame). A reset fills every slot with the reset
    frame; each step shifts the history by one frame. A single frame cannot tell
    which way a moving wall or net slides (0.5 m per action); k frames can.

    ## Rewards
    The sum of four named terms, each reported as ``info["reward/<term>"]``
    (see :mod:`scannav.env.rewards`): collision (-1 on an onboard-detected
    collision), area (+1 on first entering each next area), goal (+5 on
    reaching the goal region) and motivation (1.0 per metre of change of the
    route potential: progress along the course route, less 4.0 m for every
    metre beyond 0.5 m off the route; negative when regressing or drifting off).

    ## Starting State
    ``start.mode``: ``"D"`` the course start; ``"RSP"`` a random collision-free
    pose along the course; ``"CSS"`` alternating RSP and the route subset of
    minimum CSS value (paper §3.1). Movers are re-drawn along their paths.
    ``reset(options=...)`` takes ``start_pos_world_m`` (3 finite numbers inside
    the course bounds) and, with it, ``start_yaw_rad`` (default: the course
    start heading). Other keys, a non-dict, or bad values raise ``ValueError``
    before anything changes (a bad seed: Gymnasium's ``error.Error``, likewise).
    With ``goal_obs``, ``waypoints`` (a list of K >= 1 points [x, y, z] in the
    world frame, metres, finite and inside the course bounds) replaces the
    episode's default waypoint list; it combines with the start options.

    ## Episode End
    ``terminated`` on an onboard collision (obstacle distance below
    ``detector.threshold_m``, 0.45 m, from RANSAC-filtered depth points, paper
    §3), a ground-truth crash (contact or leaving the bounds) or reaching the
    goal. ``truncated`` only at the step limit ``max_steps`` (default: 2.5
    times the steps of the route at full gas, plus 50). With ``goal_obs`` too,
    success is reaching the course's goal region: the waypoints only guide, and
    reaching the last one elsewhere ends nothing.

    ## Info
    ``reward/<term>``, ``collision`` (onboard), ``crash`` (ground truth),
    ``success``, ``obstacle_distance_m``, ``pos_world_m``, ``yaw_rad``,
    ``area``, ``progress_m``, ``start_kind``, ``start_subset``,
    ``episode_return``, ``episode_length``, ``path_length_m``; with ``goal_obs``
    also ``waypoint_index`` (the current target's index in the list) and
    ``target_world_m`` (the target, world frame, metres).

    ## Arguments
    ``course``: name of a shipped course ("static", "dynamic", "unknown",
    "tiny", "corridor", "slalom"), a YAML path or a ``Course``. ``obs_mode``:
    "depth", "rgb" or "rgbd". ``config``: an :class:`EnvConfig` (``obs_mode``
    overrides its field). ``css_table``: a :class:`CSSTable` to share CSS
    statistics between envs. ``render_mode``: "rgb_array" for a top-down view.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, course: str | Course = "static", obs_mode: str | None = None,
                 config: EnvConfig | None = None, css_table: CSSTable | None = None,
                 render_mode: str | None = None):
        cfg = config or EnvConfig()
        if obs_mode is not None:
            cfg = replace(cfg, obs_mode=obs_mode)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.cfg = cfg
        self.course = resolve_course(course)
        self.task = TaskBatch(self.course, cfg, 1, css_table)
        self.observation_space, self.action_space = make_spaces(cfg)
        self.render_mode = render_mode
        self._path: list[np.ndarray] = []
        self._topview = None

    RESET_OPTIONS = ("start_pos_world_m", "start_yaw_rad", "waypoints")
    """Keys :meth:`reset` takes in ``options``."""

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        start = self._start_from_options(options)  # validated before anything changes
        waypoints = self._waypoints_from_options(options)
        super().reset(seed=seed)  # a bad seed raises gymnasium.error.Error here, still before any change
        if seed is not None:
            self.task.seed(0, seed)
        self.task.reset(0, start, waypoints)
        self.task.render()
        self._path = [self.task.world.pos_world_m[0].copy()]
        return self.task.observation(0), reset_info(self.task, 0)

    def _start_from_options(self, options) -> StartState | None:
        """The start pose asked for in reset ``options`` (None: sample one), or ValueError naming the problem."""
        if options is None:
            return None
        if not isinstance(options, Mapping):
            raise ValueError(f"reset options must be a dict or None, got {type(options).__name__}")
        unknown = [k for k in options if k not in self.RESET_OPTIONS]
        if unknown:
            raise ValueError(f"reset options: unknown keys {', '.join(sorted(map(repr, unknown)))}; "
                             f"known: {list(self.RESET_OPTIONS)}")
        if "start_pos_world_m" not in options:
            if "start_yaw_rad" in options:
                raise ValueError("reset options: start_yaw_rad needs start_pos_world_m")
            return None
        pos = as_real_array(options["start_pos_world_m"], (3,), "reset options: start_pos_world_m")
        if not self.course.bounds.contains(pos):
            raise ValueError(f"reset options: start_pos_world_m {pos.tolist()} is outside the course bounds "
                             f"{list(self.course.bounds.lo_m)}..{list(self.course.bounds.hi_m)}")
        yaw = self.course.start.yaw_rad
        if "start_yaw_rad" in options:
            yaw = as_real_array(options["start_yaw_rad"], (), "reset options: start_yaw_rad")
        return StartState(pos.copy(), float(yaw), "D", -1)

    def _waypoints_from_options(self, options) -> np.ndarray | None:
        """The episode's waypoint list from reset ``options`` (None: the default list), or ValueError."""
        if not options or "waypoints" not in options:
            return None
        if not self.cfg.goal_obs:
            raise ValueError("reset options: waypoints need EnvConfig.goal_obs = True (this env has no goal "
                             "observation)")
        b = self.course.bounds
        try:
            return validate_waypoints(options["waypoints"], b.lo_m, b.hi_m)
        except ValueError as e:
            raise ValueError(f"reset options: {e}") from None

    def set_waypoints(self, waypoints) -> dict[str, np.ndarray]:
        """Replace the current episode's waypoint list now (e.g. a new mission goal mid-flight); returns the
        new observation. ``waypoints`` as the reset option; needs goal_obs. ValueError before any change."""
        if self.task.starts[0] is None:
            raise RuntimeError("ScanNavEnv.set_waypoints before reset")
        w = self._waypoints_from_options({"waypoints": waypoints})
        self.task.set_waypoints(0, w)
        return self.task.observation(0)

    def step(self, action):
        a = as_real_array(action, (3,), "action")  # ValueError before anything changes
        out = self.task.step(a[None])
        info = step_info(self.task, out, 0)
        self._path.append(self.task.world.pos_world_m[0].copy())
        terminated, truncated = bool(out.terminated[0]), bool(out.truncated[0])
        if terminated or truncated:
            self.task.end_episode(0)
        return self.task.observation(0), float(out.reward[0]), terminated, truncated, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from ..eval.topview import TopView

        if self._topview is None:
            self._topview = TopView(self.course)
        w = self.task.world
        return self._topview.draw(np.array(self._path), w.pos_world_m[0], float(w.yaw_rad[0]), w.mover_offsets_m()[0])
