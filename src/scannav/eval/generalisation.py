"""Generalisation: a policy flown from the course start on courses it may never have seen (issue 14).

A row is a :class:`CourseSpec`: either a fixed course (a shipped name such as
``"unknown"`` or a YAML path), flown ``episodes`` times with episode ``k`` reset
with seed ``k`` (as Table 1), or a set of procedurally generated **test
courses**, one episode on each: course ``k`` is
``generate_course(seed_base + k, difficulty)`` with ``seed_base`` at or above
:data:`~scannav.env.procgen_env.TEST_SEED_BASE` (10**6), which the training
streams never reach (stream ``s < 10`` uses generator seeds
``s * 100_000 + k < 10**6``), and its episode is reset with seed ``k``.

Every episode starts at the course start (start mode D) and the policy acts
deterministically (the Gaussian mean). The policy flies in its own env config
(:func:`~scannav.eval.evaluate.policy_env_config`: observation mode, camera,
rewards, limits from its run config) with the camera noise replaced by the
row's noise profile: :data:`NOISE_OFF` or the Kinect-like :data:`KINECT_NOISE`
(the issue's profile: disparity quantisation for ``f b = 43.5 px m``, 5 %
depth dropout, RGB noise of 6 levels, brightness jitter 0.2).

:func:`fly_generalisation` flies a policy on a list of specs under each noise
profile and returns one :class:`GeneralisationRow` per (spec, profile): the
aggregate :class:`~scannav.eval.evaluate.EvalResult` with per-episode end sites
(:func:`~scannav.eval.evaluate.end_sites`; a test course's episode also records
its generator seed and course name) and optionally the first episode records
for trajectory figures.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from typing import Mapping, Sequence

from ..env.noise import NoiseConfig
from ..env.procgen_env import STREAM_STRIDE, TEST_SEED_BASE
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
    """Episodes: on the fixed course (seeds 0..episodes-1), or one per generated course."""
    seed_base: int = TEST_SEED_BASE
    """Generator seed of the first test course; must be >= TEST_SEED_BASE (disjoint from training)."""

    def __post_init__(self) -> None:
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

    @property
    def procgen(self) -> bool:
        """Generated test courses (one episode each) rather than a fixed course."""
        return self.difficulty is not None

    def course_seeds(self) -> list[int]:
        """Generator seeds of the test courses, in episode order (empty for a fixed course)."""
        return [self.seed_base + k for k in range(self.episodes)] if self.procgen else []

    def with_episodes(self, episodes: int) -> "CourseSpec":
        return dataclasses.replace(self, episodes=episodes)


def default_specs(episodes: int = 100) -> tuple[CourseSpec, ...]:
    """Issue 14's rows: unknown (zero-shot), test courses at difficulty 0.5 and 1.0, static, dynamic."""
    return (CourseSpec("unknown", course="unknown", episodes=episodes),
            CourseSpec("procgen d=0.5", difficulty=0.5, episodes=episodes),
            CourseSpec("procgen d=1.0", difficulty=1.0, episodes=episodes),
            CourseSpec("static", course="static", episodes=episodes),
            CourseSpec("dynamic", course="dynamic", episodes=episodes))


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
    """Aggregate; ``per_episode[k]`` has the end site and, for test courses, ``course_seed``/``course_name``."""
    records: list[EpisodeRecord] = field(default_factory=list)
    """The first ``keep_records`` episodes (for trajectory figures)."""

    @property
    def contact_successes(self) -> list[int]:
        """Episode indices counted as a success although they made ground-truth contact (must be empty)."""
        return [k for k, e in enumerate(self.result.per_episode) if e["success"] and e["crash"]]


def generalisation_env_config(policy, noise: NoiseConfig, max_steps: int | None = None):
    """``policy``'s own env config (start mode D) with camera noise ``noise``."""
    return dataclasses.replace(policy_env_config(policy, None, max_steps), noise=noise)


def _generate(spec: CourseSpec, seed: int):
    from ..world.procgen import generate_course

    return generate_course(seed, spec.difficulty)


def fly_spec(policy, spec: CourseSpec, noise_name: str, noise: NoiseConfig, *, max_steps: int | None = None,
             keep_records: int = 0, progress=None, controller: str | None = None) -> GeneralisationRow:
    """Fly ``policy`` deterministically on the courses of ``spec`` under camera noise ``noise``.

    ``controller``: the label in the results (default: ``policy.name``)."""
    cfg = generalisation_env_config(policy, noise, max_steps)
    fn = policy.policy_fn(deterministic=True)
    records, sites, extra = [], [], []
    if spec.procgen:
        for k, seed in enumerate(spec.course_seeds()):
            env = make_eval_env(_generate(spec, seed), cfg)
            try:
                if k == 0:
                    policy.check_compatible(env.observation_space)
                rec = fly_episode(env, fn, seed=k)
                sites += end_sites([rec], env)
                extra.append({"course_seed": seed, "course_name": env.course.name})
            finally:
                env.close()
            records.append(rec)
            if progress is not None:
                progress.update(1)
    else:
        env = make_eval_env(spec.course, cfg)
        try:
            policy.check_compatible(env.observation_space)
            for k in range(spec.episodes):
                records.append(fly_episode(env, fn, seed=k))
                if progress is not None:
                    progress.update(1)
            sites = end_sites(records, env)
        finally:
            env.close()
    controller = controller or policy.name
    result = summarize(spec.label, controller, records)
    for e, site in zip(result.per_episode, sites):
        e.update(site)
    for e, x in zip(result.per_episode, extra):
        e.update(x)
    return GeneralisationRow(spec, noise_name, noise, controller, result, records[:keep_records])


def fly_generalisation(policy, specs: Sequence[CourseSpec], noise: Mapping[str, NoiseConfig] | None = None, *,
                       max_steps: int | None = None, keep_records: int = 0, progress=None,
                       controller: str | None = None) -> list[GeneralisationRow]:
    """Fly ``policy`` on every spec under every noise profile (default :data:`NOISE_PROFILES`).

    ``policy``: a :class:`~scannav.agent.inference.LoadedPolicy` or :class:`~scannav.agent.onnx_policy.OnnxPolicy`.
    Returns one row per (spec, profile), spec-major: ``[spec0/off, spec0/kinect, spec1/off, ...]``.
    The fixed courses' envs are built (and checked against the policy) before anything is flown, so
    an unknown course or a misfit policy fails first. ``controller``: the label in the results
    (default: ``policy.name``). ``progress``: an optional tqdm bar, advanced per episode.
    """
    noise = dict(NOISE_PROFILES if noise is None else noise)
    if not specs or not noise:
        raise ValueError("fly_generalisation: no specs or no noise profiles")
    cfg = generalisation_env_config(policy, NOISE_OFF, max_steps)
    for spec in specs:  # fail early: a missing course file or an observation the policy cannot read
        if not spec.procgen:
            env = make_eval_env(spec.course, cfg)
            try:
                policy.check_compatible(env.observation_space)
            finally:
                env.close()
    rows = []
    for spec in specs:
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
