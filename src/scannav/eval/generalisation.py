"""Generalisation: a policy flown from the course start on courses it may never have seen (issue 14).

A row is a :class:`CourseSpec`: either a fixed course (a shipped name such as
``"unknown"`` or a YAML path), flown ``episodes`` times with episode ``k`` reset
with seed ``episode_seed_base + k`` (``k`` by default, as Table 1), or a set of procedurally generated **test
courses**, one episode on each: course ``k`` is
``generate_course(seed_base + k, difficulty)`` (laid out as one hall where ``hall``:
:func:`generated_course`) with ``seed_base`` at or above
:data:`~scannav.env.procgen_env.TEST_SEED_BASE` (10**6), which the training
streams never reach (stream ``s < 10`` uses generator seeds
``s * 100_000 + k < 10**6``), and its episode is reset with seed
``episode_seed_base + k``.

Every episode starts at the course start (start mode D) and the policy acts
deterministically (the Gaussian mean). The policy flies in its own env config
(:func:`~scannav.eval.evaluate.policy_env_config`: observation mode, camera,
rewards, limits from its run config) with the camera noise replaced by the
row's noise profile: :data:`NOISE_OFF` or the Kinect-like :data:`KINECT_NOISE`
(the issue's profile: disparity quantisation for ``f b = 43.5 px m``, 5 %
depth dropout, RGB noise of 6 levels, brightness jitter 0.2).

A goal-conditioned policy (the navigator of issue 17, observation key ``goal``)
follows the env's default waypoint list: the course route resampled every
``GoalConfig.waypoint_spacing_m`` ending at the goal centre. A spec can set
that spacing (:attr:`CourseSpec.waypoint_spacing_m`, "unknown, 5 m waypoints")
or leave the goal centre as the only waypoint
(:attr:`CourseSpec.final_goal_only`); such rows need a goal input and a
goal-blind policy does not fly them. The plain "unknown" row is the goal-blind
policies' zero-shot row (:attr:`CourseSpec.goal_input` False): a goal-conditioned
policy flies the unknown course in its two waypoint rows instead, so that no
row is flown twice under two names.

:func:`fly_generalisation` flies a policy on a list of specs under each noise
profile and returns one :class:`GeneralisationRow` per (spec, profile): the
aggregate :class:`~scannav.eval.evaluate.EvalResult` with per-episode end sites
(:func:`~scannav.eval.evaluate.end_sites`; a test course's episode also records
its generator seed and course name) and optionally the first episode records
for trajectory figures.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, field
from typing import Mapping, Sequence

from ..env.noise import NoiseConfig
from ..env.procgen_env import STREAM_STRIDE, TEST_SEED_BASE
from ..world.mirror import load_mirrored
from ..world.recolor import recolor_course
from .episodes import EpisodeRecord, fly_episode
from .evaluate import EvalResult, end_sites, make_eval_env, policy_env_config, summarize

NOISE_OFF = NoiseConfig(enabled=False)
"""No camera noise."""
KINECT_NOISE = NoiseConfig(enabled=True, disparity_fb_px_m=43.5, depth_dropout_prob=0.05, rgb_noise_std=6.0,
                           rgb_brightness_jitter=0.2)
"""The Kinect-like profile of issue 14 (the other parameters are NoiseConfig's defaults)."""
NOISE_PROFILES: dict[str, NoiseConfig] = {"off": NOISE_OFF, "kinect": KINECT_NOISE}
"""Profile name -> camera noise; every row is flown under each, in this order."""
TRAINING_SEED_LIMIT = TEST_SEED_BASE
"""Every training stream's generator seeds stay below this (``ProcgenEnvConfig.seed < 10``, stride 100 000)."""
FINAL_GOAL_ONLY_SPACING_M = 1e9
"""Waypoint spacing flown for :attr:`CourseSpec.final_goal_only`, metres. ``GoalConfig`` wants a finite
spacing; one longer than any course route makes :func:`~scannav.env.goal.route_waypoints` return the goal
centre alone (and :func:`fly_spec` checks that it did)."""
ROW_WAYPOINT_SPACING_M = 5.0
"""Spacing of the default specs' "unknown, N m waypoints" row (issue 17: waypoints every 5 m of the route)."""
EXAMPLE_EPISODES_DIVISOR = 5
"""An example-course row flies ``episodes // 5`` episodes (at least 1): seven hand-written courses whose only
randomness is the movers' phase and the camera noise, so a fifth of the other rows' episodes tells them apart."""
EXAMPLE_LABEL = "example: "
"""Label prefix of the hand-written example courses' rows ("example: forest.yaml")."""


@dataclass(frozen=True)
class CourseSpec:
    """The courses of one row: a fixed course flown ``episodes`` times, or ``episodes`` generated test courses."""

    label: str
    """Row label in tables ("unknown", "procgen d=0.5", ...)."""
    course: str | None = None
    """Fixed course: a shipped course name or a YAML path (None: generated test courses)."""
    difficulty: float | None = None
    """Generated test courses: the generator difficulty in [0, 1] (None: a fixed course)."""
    episodes: int = 100
    """Episodes: on the fixed course (reset seeds ``episode_seed_base`` + 0..episodes-1), or one per
    generated course."""
    seed_base: int = TEST_SEED_BASE
    """Generator seed of the first test course; must be >= TEST_SEED_BASE (disjoint from training)."""
    waypoint_spacing_m: float | None = None
    """Goal-conditioned policies: the spacing of the default waypoint list along the route, metres, replacing
    the policy's own ``GoalConfig.waypoint_spacing_m`` (None: the policy's own). Needs a goal input."""
    final_goal_only: bool = False
    """Goal-conditioned policies: the goal centre is the only waypoint (no intermediate waypoints along the
    route). Needs a goal input; excludes ``waypoint_spacing_m``."""
    goal_input: bool | None = None
    """Which policies fly the row: None every one, True goal-conditioned ones only (implied by
    ``waypoint_spacing_m`` and ``final_goal_only``), False goal-blind ones only."""
    episode_seed_base: int = 0
    """Reset seed of episode 0 (episode ``k`` is reset with ``episode_seed_base + k``). The report and
    Table 1 fly seeds from 0; validation (:mod:`scannav.eval.validation`) flies its own range."""
    hall: bool = False
    """Generated test courses laid out as one hall (``ProcgenConfig(hall_prob=1.0)``), as the paper's static
    and dynamic courses: areas of the same elements down one hall. Needs ``difficulty``."""
    mirrored: bool = False
    """Fly the fixed course's mirror image (y -> -y, :func:`scannav.world.mirror.mirror_course`) instead:
    a course the policy has not learned by heart even when it trained on the course itself."""
    repainted: bool = False
    """Fly every episode's course repainted from a random palette (:func:`scannav.world.recolor.recolor_course`):
    a generated course with palette seed = its generator seed, the fixed course with palette seed =
    the episode's reset seed. Same geometry, so the row tells how much a policy leans on colour."""

    def __post_init__(self) -> None:
        if not isinstance(self.label, str) or not self.label.strip():
            raise ValueError(f"CourseSpec: label must be a non-empty string, got {self.label!r}")
        if (self.course is None) == (self.difficulty is None):
            raise ValueError(f"CourseSpec {self.label!r}: give exactly one of course and difficulty")
        if isinstance(self.episodes, bool) or not isinstance(self.episodes, int) or self.episodes < 1:
            raise ValueError(f"CourseSpec {self.label!r}: episodes must be an integer >= 1, got {self.episodes!r}")
        if self.difficulty is not None:
            if not 0.0 <= self.difficulty <= 1.0:
                raise ValueError(f"CourseSpec {self.label!r}: difficulty must be in [0, 1], got {self.difficulty}")
            if self.seed_base < TEST_SEED_BASE:
                raise ValueError(f"CourseSpec {self.label!r}: seed_base {self.seed_base} is below TEST_SEED_BASE "
                                 f"{TEST_SEED_BASE}, where the training streams' courses are")
        if self.waypoint_spacing_m is not None:
            w = self.waypoint_spacing_m
            if isinstance(w, bool) or not isinstance(w, (int, float)) or not math.isfinite(w) or w <= 0:
                raise ValueError(f"CourseSpec {self.label!r}: waypoint_spacing_m must be a finite number > 0 metres "
                                 f"or None, got {w!r} (for the goal alone use final_goal_only=True)")
            if self.final_goal_only:
                raise ValueError(f"CourseSpec {self.label!r}: give at most one of waypoint_spacing_m and "
                                 "final_goal_only")
        if isinstance(self.episode_seed_base, bool) or not isinstance(self.episode_seed_base, int) \
                or self.episode_seed_base < 0:
            raise ValueError(f"CourseSpec {self.label!r}: episode_seed_base must be an integer >= 0, "
                             f"got {self.episode_seed_base!r}")
        if not isinstance(self.final_goal_only, bool):
            raise ValueError(f"CourseSpec {self.label!r}: final_goal_only must be a bool, got {self.final_goal_only!r}")
        if not isinstance(self.mirrored, bool):
            raise ValueError(f"CourseSpec {self.label!r}: mirrored must be a bool, got {self.mirrored!r}")
        if not isinstance(self.repainted, bool):
            raise ValueError(f"CourseSpec {self.label!r}: repainted must be a bool, got {self.repainted!r}")
        if not isinstance(self.hall, bool) or (self.hall and self.difficulty is None):
            raise ValueError(f"CourseSpec {self.label!r}: hall must be a bool and needs difficulty (generated "
                             f"courses), got hall={self.hall!r}")
        if self.mirrored and self.course is None:
            raise ValueError(f"CourseSpec {self.label!r}: mirrored applies to a fixed course; generated courses "
                             "draw every side with equal odds already")
        if self.goal_input not in (None, True, False):
            raise ValueError(f"CourseSpec {self.label!r}: goal_input must be None, True or False, "
                             f"got {self.goal_input!r}")
        if self.goal_input is False and self.sets_waypoints:
            raise ValueError(f"CourseSpec {self.label!r}: waypoint_spacing_m / final_goal_only need a goal input, "
                             "but goal_input is False (goal-blind policies only)")

    @property
    def sets_waypoints(self) -> bool:
        """The row sets the waypoint list (a spacing or the final goal only) instead of the policy's own."""
        return self.waypoint_spacing_m is not None or self.final_goal_only

    @property
    def needs_goal(self) -> bool:
        """Only goal-conditioned policies fly the row."""
        return self.goal_input is True or self.sets_waypoints

    def flown_by(self, has_goal: bool) -> bool:
        """Whether a policy with (``has_goal``) or without a goal input flies this row."""
        if self.needs_goal:
            return has_goal
        return self.goal_input is None or not has_goal

    def spacing_m(self) -> float | None:
        """The waypoint spacing this row flies, metres (None: the policy's own)."""
        return FINAL_GOAL_ONLY_SPACING_M if self.final_goal_only else self.waypoint_spacing_m

    @property
    def procgen(self) -> bool:
        """Generated test courses (one episode each) rather than a fixed course."""
        return self.difficulty is not None

    def course_seeds(self) -> list[int]:
        """Generator seeds of the test courses, in episode order (empty for a fixed course)."""
        return [self.seed_base + k for k in range(self.episodes)] if self.procgen else []

    def with_episodes(self, episodes: int) -> "CourseSpec":
        return dataclasses.replace(self, episodes=episodes)


UNKNOWN_WAYPOINTS = f"unknown, {ROW_WAYPOINT_SPACING_M:g} m waypoints"
"""Label of the navigator's unknown row with waypoints every :data:`ROW_WAYPOINT_SPACING_M` of the route."""
UNKNOWN_FINAL_GOAL = "unknown, final goal only"
"""Label of the navigator's unknown row with the goal centre as its only waypoint."""


def default_specs(episodes: int = 100) -> tuple[CourseSpec, ...]:
    """The section's rows, in table order.

    Issue 14's: unknown (zero-shot; goal-blind policies), test courses at difficulty 0.5 and 1.0, static,
    dynamic. Issue 17's for goal-conditioned policies: unknown with waypoints every 5 m of its route, and unknown
    with the final goal only; they fly the test courses, static and dynamic with their own waypoint spacing.
    Test courses at difficulty 0.5 laid out as one hall (``ProcgenConfig.hall_prob``, the paper's layout), no
    target. Then static and dynamic mirrored (y -> -y): built from the same elements as the courses the
    specialists learned, but with every turn the other way, so they tell a learned route from learned seeing.
    Then the difficulty-0.5 test courses and static repainted from random palettes
    (:func:`~scannav.world.recolor.recolor_course`): the same geometry in other colours, as a user's course may
    be painted (the course format's ``color``), so they tell seeing obstacles from knowing their colours.
    Last, one row per hand-written example course (:func:`~scannav.world.course_yaml.example_courses`), written
    in the course format as a user would and in no training recipe, each with ``episodes //``
    :data:`EXAMPLE_EPISODES_DIVISOR` episodes (at least 1)."""
    from ..world.course_yaml import example_courses

    examples = tuple(CourseSpec(f"{EXAMPLE_LABEL}{p.name}", course=str(p),
                                episodes=max(1, episodes // EXAMPLE_EPISODES_DIVISOR)) for p in example_courses())
    return (CourseSpec("unknown", course="unknown", episodes=episodes, goal_input=False),
            CourseSpec(UNKNOWN_WAYPOINTS, course="unknown", episodes=episodes,
                       waypoint_spacing_m=ROW_WAYPOINT_SPACING_M),
            CourseSpec(UNKNOWN_FINAL_GOAL, course="unknown", episodes=episodes, final_goal_only=True),
            CourseSpec("procgen d=0.5", difficulty=0.5, episodes=episodes),
            CourseSpec("procgen d=1.0", difficulty=1.0, episodes=episodes),
            CourseSpec("procgen hall d=0.5", difficulty=0.5, episodes=episodes, hall=True),
            CourseSpec("static", course="static", episodes=episodes),
            CourseSpec("dynamic", course="dynamic", episodes=episodes),
            CourseSpec("static, mirrored", course="static", episodes=episodes, mirrored=True),
            CourseSpec("dynamic, mirrored", course="dynamic", episodes=episodes, mirrored=True),
            CourseSpec("procgen d=0.5, repainted", difficulty=0.5, episodes=episodes, repainted=True),
            CourseSpec("static, repainted", course="static", episodes=episodes, repainted=True)) + examples


def training_seed_range() -> range:
    """Every generator seed a training stream can use (streams 0..9, ``STREAM_STRIDE`` courses each)."""
    return range(0, (TEST_SEED_BASE // STREAM_STRIDE) * STREAM_STRIDE)


def training_courses(policy) -> dict:
    """What ``policy``'s run config says it trained on: ``course`` (None: unrecorded), ``mix`` (fixed courses
    mixed into a procgen run) and ``generator_seeds`` (the range of its procgen stream, None without one)."""
    rc = getattr(policy, "run_config", None) or {}
    course = rc.get("course") if isinstance(rc.get("course"), str) else None
    pg = rc.get("procgen") if isinstance(rc.get("procgen"), dict) else None
    mix = tuple(str(c) for c in (pg or {}).get("mix_courses") or ()) if pg and (pg.get("mix_prob") or 0) > 0 else ()
    seeds = None
    if course == "procgen":
        s = int((pg or {}).get("seed", 0))
        seeds = range(s * STREAM_STRIDE, (s + 1) * STREAM_STRIDE)
    return {"course": course, "mix": mix, "generator_seeds": seeds}


def seen_in_training(policy, course: str) -> bool | None:
    """Whether ``policy`` trained on fixed course ``course`` (None: its run config does not say)."""
    t = training_courses(policy)
    if t["course"] is None:
        return None
    return course == t["course"] or course in t["mix"]


@dataclass
class GeneralisationRow:
    """One flown row: a policy on a :class:`CourseSpec` under one noise profile."""

    spec: CourseSpec
    noise: str
    """Noise profile name (a key of the ``noise`` mapping flown, e.g. "off" or "kinect")."""
    noise_config: NoiseConfig
    controller: str
    """Policy name."""
    result: EvalResult
    """Aggregate; ``per_episode[k]`` has the end site, for test courses ``course_seed``/``course_name``, and
    for a goal-conditioned policy ``waypoint_count``/``waypoints_reached``."""
    records: list[EpisodeRecord] = field(default_factory=list)
    """The first ``keep_records`` episodes (for trajectory figures)."""

    @property
    def contact_successes(self) -> list[int]:
        """Episode indices counted as a success although they made ground-truth contact (must be empty)."""
        return [k for k, e in enumerate(self.result.per_episode) if e["success"] and e["crash"]]


def generalisation_env_config(policy, noise: NoiseConfig, max_steps: int | None = None,
                              spec: CourseSpec | None = None):
    """``policy``'s own env config (start mode D) with camera noise ``noise``, and the waypoint spacing of
    ``spec`` where it sets one. ValueError if ``spec`` needs a goal input that ``policy`` lacks."""
    cfg = dataclasses.replace(policy_env_config(policy, None, max_steps), noise=noise)
    if spec is not None and spec.needs_goal and not cfg.goal_obs:
        raise ValueError(f"CourseSpec {spec.label!r} is flown by goal-conditioned policies only; "
                         f"{getattr(policy, 'name', 'this policy')!r} has no goal input")
    if spec is not None and spec.sets_waypoints:
        # Only the spacing changes: the reach radius, distance clip and goal noise stay the policy's own.
        # A policy trained on randomised spacings flies the row's fixed spacing.
        cfg = dataclasses.replace(cfg, goal=dataclasses.replace(cfg.goal, waypoint_spacing_m=spec.spacing_m(),
                                                                waypoint_spacing_max_m=None))
    return cfg


def has_goal_input(policy) -> bool:
    """Whether ``policy`` is goal-conditioned (its env config has the ``goal`` observation)."""
    return bool(policy_env_config(policy).goal_obs)


def generated_course(spec: CourseSpec, seed: int):
    """The generated test course ``seed`` of row ``spec`` (its difficulty, and one hall where ``spec.hall``)."""
    from ..world.procgen import ProcgenConfig, generate_course

    course = generate_course(seed, spec.difficulty, ProcgenConfig(hall_prob=1.0) if spec.hall else None)
    return recolor_course(course, seed) if spec.repainted else course


def _fixed_base(spec: CourseSpec):
    """The fixed course of row ``spec`` in its own colours: mirrored where ``spec.mirrored``."""
    from ..world.course_yaml import load_course

    return load_mirrored(spec.course) if spec.mirrored else load_course(spec.course)


def fixed_course(spec: CourseSpec, episode: int):
    """The fixed course of row ``spec`` as episode ``episode`` flies it: mirrored where ``spec.mirrored``,
    repainted with palette seed ``spec.episode_seed_base + episode`` where ``spec.repainted``."""
    course = _fixed_base(spec)
    return recolor_course(course, spec.episode_seed_base + episode) if spec.repainted else course


def _episode_courses(spec: CourseSpec):
    """(course, what to record of it) per episode of a row with a new scene every episode: each generated test
    course (its seed and name), or the fixed course repainted with each episode's palette."""
    if spec.procgen:
        for seed in spec.course_seeds():
            course = generated_course(spec, seed)
            yield course, {"course_seed": seed, "course_name": course.name}
    else:
        base = _fixed_base(spec)  # loaded once; only its colours change per episode
        for k in range(spec.episodes):
            yield recolor_course(base, spec.episode_seed_base + k), {}


def _check_waypoints(spec: CourseSpec, env) -> None:
    """A final-goal-only row must fly the goal centre alone (a route longer than the spacing would not)."""
    if spec.final_goal_only and len(env.task.default_waypoints_m) != 1:
        raise ValueError(f"CourseSpec {spec.label!r}: course {env.course.name!r} got "
                         f"{len(env.task.default_waypoints_m)} waypoints with spacing {spec.spacing_m():g} m, "
                         "not the goal alone")


def _waypoint_ends(env) -> dict:
    """How far along its waypoint list the drone of ``env`` (after an episode) got; {} without a goal input."""
    tr = env.task.tracker
    if tr is None:
        return {}
    return {"waypoint_count": int(len(tr.waypoints[0])), "waypoints_reached": int(tr.index[0]) + int(tr.done[0])}


def fly_spec(policy, spec: CourseSpec, noise_name: str, noise: NoiseConfig, *, max_steps: int | None = None,
             keep_records: int = 0, progress=None, controller: str | None = None) -> GeneralisationRow:
    """Fly ``policy`` deterministically on the courses of ``spec`` under camera noise ``noise``.

    A spec that sets waypoints flies the env's default list with its spacing (ValueError for a goal-blind
    policy). A goal-conditioned policy's episodes also record ``waypoint_count`` (the list's length) and
    ``waypoints_reached`` (waypoints passed, the final one included). ``controller``: the label in the results
    (default: ``policy.name``)."""
    cfg = generalisation_env_config(policy, noise, max_steps, spec)
    fn = policy.policy_fn(deterministic=True)
    records, sites, extra = [], [], []
    if spec.procgen or spec.repainted:  # a new scene every episode
        for k, (course, info) in enumerate(_episode_courses(spec)):
            env = make_eval_env(course, cfg)
            try:
                if k == 0:
                    policy.check_compatible(env.observation_space)
                _check_waypoints(spec, env)
                rec = fly_episode(env, fn, seed=spec.episode_seed_base + k)
                sites += end_sites([rec], env)
                extra.append({**info, **_waypoint_ends(env)})
            finally:
                env.close()
            records.append(rec)
            if progress is not None:
                progress.update(1)
    else:
        env = make_eval_env(_fixed_base(spec), cfg)
        try:
            policy.check_compatible(env.observation_space)
            _check_waypoints(spec, env)
            for k in range(spec.episodes):
                records.append(fly_episode(env, fn, seed=spec.episode_seed_base + k))
                extra.append(_waypoint_ends(env))
                if progress is not None:
                    progress.update(1)
            sites = end_sites(records, env)
        finally:
            env.close()
    controller = controller or policy.name
    result = summarize(spec.label, controller, records, seed=spec.episode_seed_base)
    for e, site in zip(result.per_episode, sites):
        e.update(site)
    for e, x in zip(result.per_episode, extra):
        e.update(x)
    return GeneralisationRow(spec, noise_name, noise, controller, result, records[:keep_records])


def specs_for(policy, specs: Sequence[CourseSpec]) -> list[CourseSpec]:
    """The specs of ``specs`` that ``policy`` flies (:meth:`CourseSpec.flown_by` its goal input), in order."""
    goal = has_goal_input(policy)
    return [s for s in specs if s.flown_by(goal)]


def fly_generalisation(policy, specs: Sequence[CourseSpec], noise: Mapping[str, NoiseConfig] | None = None, *,
                       max_steps: int | None = None, keep_records: int = 0, progress=None,
                       controller: str | None = None) -> list[GeneralisationRow]:
    """Fly ``policy`` on every spec it flies (:func:`specs_for`) under every noise profile (default
    :data:`NOISE_PROFILES`).

    ``policy``: a :class:`~scannav.agent.inference.LoadedPolicy` or :class:`~scannav.agent.onnx_policy.OnnxPolicy`.
    Returns one row per (spec, profile), spec-major: ``[spec0/off, spec0/kinect, spec1/off, ...]``. Specs
    the policy does not fly are left out: those needing a goal input for a goal-blind policy, those for goal-blind
    policies only (``goal_input=False``) for a goal-conditioned one; ValueError if none is left.
    The fixed courses' envs are built (and checked against the policy) before anything is flown, so
    an unknown course or a misfit policy fails first. ``controller``: the label in the results
    (default: ``policy.name``). ``progress``: an optional tqdm bar, advanced per episode.
    """
    noise = dict(NOISE_PROFILES if noise is None else noise)
    if not specs or not noise:
        raise ValueError("fly_generalisation: no specs or no noise profiles")
    labels = [s.label for s in specs]
    if len(set(labels)) != len(labels):
        raise ValueError(f"fly_generalisation: spec labels must be unique (rows are keyed by them), got {labels}")
    flown = specs_for(policy, specs)
    if not flown:
        raise ValueError(f"fly_generalisation: {controller or policy.name!r} flies none of the specs {labels} "
                         f"(goal input: {has_goal_input(policy)})")
    for spec in flown:  # fail early: a missing course file or an observation the policy cannot read
        if not spec.procgen:
            env = make_eval_env(spec.course, generalisation_env_config(policy, NOISE_OFF, max_steps, spec))
            try:
                policy.check_compatible(env.observation_space)
                _check_waypoints(spec, env)
            finally:
                env.close()
    rows = []
    for spec in flown:
        for name, nz in noise.items():
            if progress is not None:
                progress.set_postfix_str(f"{controller or policy.name} / {spec.label} / noise {name}")
            rows.append(fly_spec(policy, spec, name, nz, max_steps=max_steps, keep_records=keep_records,
                                 progress=progress, controller=controller))
    return rows


_AREA_INDEX = re.compile(r"^area\d+_")


def module_of(area: str | None) -> str | None:
    """A generated course's area name without its index ("area3_pipe" -> "pipe"); other names unchanged."""
    return None if area is None else _AREA_INDEX.sub("", area)


def failure_ends(result: EvalResult, top: int = 4) -> str:
    """Where the failed episodes of ``result`` ended, most frequent first, as one line.

    Fixed course: binned arc length along the route with the area (as
    :func:`~scannav.eval.evaluate.failure_sites`). Test courses (episodes with ``course_seed``): the module
    the drone was in and the mean fraction of the route flown before failing. "" if nothing failed."""
    from .evaluate import failure_sites

    failed = [e for e in result.per_episode if not e["success"]]
    if not failed:
        return ""
    if not any("course_seed" in e for e in failed):
        sites = failure_sites(result)
        return ", ".join(f"{k}: {n}" for k, n in sites[:top])
    counts: dict[str, int] = {}
    for e in failed:
        key = module_of(e.get("end_area")) or "outside every area"
        counts[key] = counts.get(key, 0) + 1
    order = sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))
    fracs = [e["end_route_frac"] for e in failed if "end_route_frac" in e]
    mean = f"; mean {100 * sum(fracs) / len(fracs):.0f}% of the route flown" if fracs else ""
    return ", ".join(f"{k}: {n}" for k, n in order[:top]) + mean
