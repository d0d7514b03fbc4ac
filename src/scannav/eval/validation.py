"""Validation: choosing a checkpoint on courses that neither training nor the report flies.

A training run leaves many checkpoints, and single flights are chaotic, so which one to ship is a
measurement, and it must not be made on the figures it is then judged by: never Table 1's episode
seeds (0..99) and never the report's test courses. :func:`validate` flies every candidate from the
course start with deterministic actions on:

- generated **validation courses**: generator seeds from ``VALIDATION_SEED_BASE`` (2,000,000, the
  courses ``scannav watch`` flies on a procgen run), one episode each. They are at or above ``TEST_SEED_BASE`` (10**6), which no training stream reaches,
  and above the report's test courses, which start at ``TEST_SEED_BASE`` and are at most
  :data:`MAX_VALIDATION_EPISODES` long;
- generated **one-hall** validation courses ("procgen hall d=0.5", the same generator seeds laid out as one
  hall, ``ProcgenConfig.hall_prob``): courses built from the same elements as the paper's static course,
  never seen;
- the shipped fixed courses (static, dynamic, unknown, corridor, slalom and tiny by default), with episode
  reset seeds from
  :data:`VALIDATION_EPISODE_SEED_BASE` (10,000); the report and Table 1 use 0..99. A goal-conditioned
  policy flies unknown with waypoints every 5 m of its route (the report's navigator row), a goal-blind
  one without.

A second, independent draw confirms a pick without the selection's luck: ``seed_base`` and
``episode_seed_base`` (``scannav validate --seed-base --episode-seed-base``) move every row to other
generator and reset seeds, for example 2,500,000 and 30,000. Both must stay at or above the defaults, so
that no draw reaches training streams, the report's test courses or Table 1's seeds.

By default a ``.pt`` candidate is **flown from its ONNX export**, the format users and the held-out
courses fly. The reason is measured (``reports/notes.md``, navigator-s1): checkpoint 620 led on
validation flown from the ``.pt`` and reached the unknown goal on 25 of 40 episodes from its ``.onnx``,
although the two agree to 6e-7 per action; its flights sat on a knife edge that rounding tips.
"""

from __future__ import annotations

import math
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

from ..env.noise import NoiseConfig
from ..env.procgen_env import TEST_SEED_BASE, VALIDATION_SEED_BASE
from .generalisation import NOISE_OFF, ROW_WAYPOINT_SPACING_M, CourseSpec, fly_spec, has_goal_input

MAX_VALIDATION_EPISODES = VALIDATION_SEED_BASE - TEST_SEED_BASE
"""Most courses per validation row: the report's test courses (``TEST_SEED_BASE`` + 0..n-1) stay below the
validation seeds for any n up to this, and so do the validation seeds' own rows."""
VALIDATION_EPISODE_SEED_BASE = 10_000
"""Reset seed of the first validation episode (Table 1 and the report fly 0..99; ``scannav watch`` too
starts at 10,000)."""
MAX_SEED = 2**31 - 1
"""Largest generator or reset seed a validation row may reach (the int32 range every seed consumer takes)."""
DEFAULT_DIFFICULTIES = (0.5, 1.0)
"""Generator difficulties of the default validation rows (the report's two test-course rows)."""
DEFAULT_HALL_DIFFICULTIES = (0.5,)
"""Generator difficulties of the default one-hall rows ("procgen hall d=0.5"): generated courses laid out as
one hall (``ProcgenConfig.hall_prob``), as the paper's static and dynamic courses, so courses built from the
same elements as static but never seen."""
DEFAULT_FIXED_COURSES = ("static", "dynamic", "unknown", "corridor", "slalom", "tiny")
"""Fixed courses of the default validation rows: the report's three, and the three other shipped courses,
hand-built like a user's YAML course and flown by no generalist or navigator in training."""
DEFAULT_MIRRORED_COURSES = ("static", "dynamic", "slalom", "tiny")
"""Fixed courses also flown as their mirror image (y -> -y, :func:`scannav.world.mirror.mirror_course`): the
shipped general flew static at 60-70% and its mirror image at 0%, so a course a policy trained on says little
about a course built from the same elements (reports/notes.md). Corridor is its own mirror image; unknown's
rows already take the longest."""
DEFAULT_REPAINTED_COURSES = ()
"""Fixed courses also flown repainted (``--repainted``), every episode from its own random palette
(:func:`scannav.world.recolor.recolor_course`); none by default, so the default rows stay those every earlier
candidate was chosen on."""
DEFAULT_REPAINTED_DIFFICULTIES = ()
"""Difficulties of generated validation courses also flown repainted (``--repainted-difficulties``)."""
FLOWN_AS = ("onnx", "pt")
"""How a ``.pt`` candidate is flown: from its ONNX export (default) or from the checkpoint itself."""


def validation_specs(goal_input: bool, episodes: int = 40, fixed_episodes: int = 20,
                     difficulties: Sequence[float] = DEFAULT_DIFFICULTIES,
                     courses: Sequence[str] = DEFAULT_FIXED_COURSES,
                     waypoint_spacing_m: float = ROW_WAYPOINT_SPACING_M,
                     mirrored: Sequence[str] = DEFAULT_MIRRORED_COURSES,
                     hall_difficulties: Sequence[float] = DEFAULT_HALL_DIFFICULTIES,
                     repainted: Sequence[str] = DEFAULT_REPAINTED_COURSES,
                     repainted_difficulties: Sequence[float] = DEFAULT_REPAINTED_DIFFICULTIES,
                     seed_base: int = VALIDATION_SEED_BASE,
                     episode_seed_base: int = VALIDATION_EPISODE_SEED_BASE) -> list[CourseSpec]:
    """The validation rows for a policy with (``goal_input``) or without a goal input.

    ``episodes`` generated courses per difficulty, ``fixed_episodes`` episodes per fixed course (0 leaves
    the fixed courses out), of each of ``courses`` and then of the mirror image of each of ``mirrored``
    (rows labelled "<course>, mirrored"). On ``unknown`` a goal-conditioned policy gets waypoints every
    ``waypoint_spacing_m`` of the route. ``hall_difficulties`` add rows of ``episodes`` one-hall courses
    ("procgen hall d=<d>"), on the same generator seeds. ``repainted_difficulties`` and ``repainted`` add rows
    of the same generated courses and fixed courses repainted from random palettes ("..., repainted").
    Generated course k has generator seed ``seed_base + k`` and every row's episode k reset seed
    ``episode_seed_base + k``. ValueError names a bad argument."""
    for name, n, lo in (("episodes", episodes, 1), ("fixed_episodes", fixed_episodes, 0)):
        if isinstance(n, bool) or not isinstance(n, int) or not lo <= n <= MAX_VALIDATION_EPISODES:
            raise ValueError(f"validation: {name} must be an integer in [{lo}, {MAX_VALIDATION_EPISODES}], got {n!r}")
    # Below the defaults lie the report's test courses / training streams and Table 1's reset seeds.
    for name, base, lo, n, below in (
            ("seed_base", seed_base, VALIDATION_SEED_BASE, episodes, "training and the report"),
            ("episode_seed_base", episode_seed_base, VALIDATION_EPISODE_SEED_BASE, max(episodes, fixed_episodes),
             "Table 1 and the report")):
        if isinstance(base, bool) or not isinstance(base, int) or not lo <= base <= MAX_SEED - n:
            raise ValueError(f"validation: {name} must be an integer in [{lo}, {MAX_SEED - n}] (below {lo} lie "
                             f"{below}'s seeds), got {base!r}")
    if not difficulties and not hall_difficulties and not repainted_difficulties and \
            (fixed_episodes == 0 or not (courses or mirrored or repainted)):
        raise ValueError("validation: no rows (no difficulties, and no fixed courses or fixed_episodes=0)")
    specs = []
    for d, hall, paint in ([(d, False, False) for d in difficulties] + [(d, True, False) for d in hall_difficulties]
                           + [(d, False, True) for d in repainted_difficulties]):
        if isinstance(d, bool) or not isinstance(d, (int, float)) or not math.isfinite(d) or not 0 <= d <= 1:
            raise ValueError(f"validation: difficulty must be a number in [0, 1], got {d!r}")
        specs.append(CourseSpec(f"procgen {'hall ' if hall else ''}d={float(d):.1f}" + (", repainted" if paint else ""),
                                difficulty=float(d), episodes=episodes, seed_base=seed_base,
                                episode_seed_base=episode_seed_base, hall=hall, repainted=paint))
    if fixed_episodes:
        for c, mirror, paint in ([(c, False, False) for c in courses] + [(c, True, False) for c in mirrored]
                                 + [(c, False, True) for c in repainted]):
            if not isinstance(c, str) or not c.strip():
                raise ValueError(f"validation: a fixed course must be a course name or YAML path, got {c!r}")
            waypoints = goal_input and c == "unknown"
            label = f"{c}, {waypoint_spacing_m:g} m waypoints" if waypoints else c
            specs.append(CourseSpec(label + (", mirrored" if mirror else "") + (", repainted" if paint else ""),
                                    course=c, episodes=fixed_episodes,
                                    waypoint_spacing_m=waypoint_spacing_m if waypoints else None,
                                    episode_seed_base=episode_seed_base, mirrored=mirror, repainted=paint))
    labels = [s.label for s in specs]
    if len(set(labels)) != len(labels):
        raise ValueError(f"validation: rows must be unique, got {labels}")
    return specs


def expand_candidates(paths: Sequence[str | Path]) -> list[Path]:
    """Candidate files: each ``.pt``/``.onnx`` file as given; a folder gives its ``ckpt_*.pt`` files, or those
    of its ``checkpoints/`` (a run folder), in name order. FileNotFoundError / ValueError name a bad path."""
    if not paths:
        raise ValueError("validation: give at least one checkpoint, .onnx file or folder of checkpoints")
    out: list[Path] = []
    for raw in paths:
        p = Path(raw)
        if p.is_dir():
            found = sorted(p.glob("ckpt_*.pt")) or sorted((p / "checkpoints").glob("ckpt_*.pt"))
            if not found:
                raise ValueError(f"validation: folder {p} has no ckpt_*.pt files (nor a checkpoints/ folder with any)")
            out += found
        elif p.is_file():
            if p.suffix not in (".pt", ".onnx"):
                raise ValueError(f"validation: {p} is neither a .pt checkpoint nor an .onnx policy")
            out.append(p)
        else:
            raise FileNotFoundError(f"validation: no such checkpoint, ONNX file or folder: {p}")
    return out


def _row_mean(rows: dict[str, float]) -> float:
    """Unweighted mean over a candidate's rows (0 for none)."""
    return sum(rows.values()) / len(rows) if rows else 0.0


@dataclass
class CandidateResult:
    """One candidate's validation: success per row, deterministic, from the course start."""

    path: str
    """The candidate as given (a ``.pt`` or ``.onnx`` file)."""
    flown_as: str
    """"onnx" (a ``.pt`` exported for the flight, or an ``.onnx`` given) or "pt"."""
    success: dict[str, float] = field(default_factory=dict)
    """Row label -> success rate in [0, 1]."""
    episodes: dict[str, int] = field(default_factory=dict)
    """Row label -> episodes flown."""
    steps: dict[str, list[int]] = field(default_factory=dict)
    """Row label -> each episode's length in actions (a fingerprint of the flights)."""
    crashes: dict[str, float] = field(default_factory=dict)
    """Row label -> share of episodes that made ground-truth contact (or left the bounds)."""
    timeouts: dict[str, float] = field(default_factory=dict)
    """Row label -> share of episodes ended by the step limit (a hover, a loop or a dead end)."""
    contact_successes: int = 0
    """Successes that made ground-truth contact, over every row (must be 0)."""
    seconds: float = 0.0
    """Wall-clock of this candidate's flights (and export), seconds."""

    @property
    def mean(self) -> float:
        """Unweighted mean of the rows' success rates: the ranking score."""
        return _row_mean(self.success)

    @property
    def mean_crash(self) -> float:
        """Unweighted mean of the rows' crash shares (reported, not ranked on)."""
        return _row_mean(self.crashes)

    @property
    def mean_timeout(self) -> float:
        """Unweighted mean of the rows' timeout shares (reported, not ranked on)."""
        return _row_mean(self.timeouts)

    def to_dict(self) -> dict:
        return {"path": self.path, "flown_as": self.flown_as, "success": dict(self.success),
                "episodes": dict(self.episodes), "steps": {k: list(v) for k, v in self.steps.items()},
                "crashes": dict(self.crashes), "timeouts": dict(self.timeouts),
                "mean": self.mean, "contact_successes": self.contact_successes, "seconds": round(self.seconds, 1)}


def _load(path: Path, flown_as: str, tmp: Path):
    """(policy, how it is flown) for one candidate; ``flown_as`` is checked by :func:`validate`."""
    from ..agent.inference import load_policy

    if path.suffix == ".onnx":
        if flown_as == "pt":
            raise ValueError(f"validation: {path} is an ONNX file and cannot be flown as a .pt checkpoint")
        return load_policy(path), "onnx"
    if flown_as == "pt":
        return load_policy(path), "pt"
    from ..agent.export import export_onnx

    onnx = export_onnx(path, tmp / f"{path.stem}.onnx")  # parity-checked; CheckpointError for a bad file
    return load_policy(onnx), "onnx"


def validate(paths: Sequence[str | Path], *, episodes: int = 40, fixed_episodes: int = 20,
             difficulties: Sequence[float] = DEFAULT_DIFFICULTIES, courses: Sequence[str] = DEFAULT_FIXED_COURSES,
             mirrored: Sequence[str] = DEFAULT_MIRRORED_COURSES,
             hall_difficulties: Sequence[float] = DEFAULT_HALL_DIFFICULTIES,
             repainted: Sequence[str] = DEFAULT_REPAINTED_COURSES,
             repainted_difficulties: Sequence[float] = DEFAULT_REPAINTED_DIFFICULTIES,
             seed_base: int = VALIDATION_SEED_BASE, episode_seed_base: int = VALIDATION_EPISODE_SEED_BASE,
             flown_as: str = "onnx",
             noise: NoiseConfig = NOISE_OFF, noise_name: str = "off",
             max_steps: int | None = None, progress=None, on_result=None) -> list[CandidateResult]:
    """Fly every candidate of ``paths`` (:func:`expand_candidates`) on its :func:`validation_specs`
    (``seed_base`` and ``episode_seed_base`` as there).

    Every candidate is loaded (and a ``.pt`` exported when ``flown_as`` is "onnx") before the first
    flight, so a bad file fails before minutes are spent. ``on_result(result)`` is called after each
    candidate. Returns the results in candidate order; :func:`best` picks one."""
    if flown_as not in FLOWN_AS:
        raise ValueError(f"validation: flown_as must be one of {FLOWN_AS}, got {flown_as!r}")
    # Both kinds' rows, built before any candidate is loaded, so that bad rows fail first.
    specs_of = {goal: validation_specs(goal, episodes, fixed_episodes, difficulties, courses, mirrored=mirrored,
                                       hall_difficulties=hall_difficulties, repainted=repainted,
                                       repainted_difficulties=repainted_difficulties, seed_base=seed_base,
                                       episode_seed_base=episode_seed_base)
                for goal in (False, True)}
    files = expand_candidates(paths)
    out = []
    with tempfile.TemporaryDirectory(prefix="scannav-validate-") as td:
        loaded = []
        for p in files:
            t0 = time.perf_counter()
            policy, how = _load(p, flown_as, Path(td))
            specs = specs_of[has_goal_input(policy)]
            loaded.append((p, policy, how, specs, time.perf_counter() - t0))
        for p, policy, how, specs, t_load in loaded:
            t0 = time.perf_counter()
            res = CandidateResult(str(p), how)
            for spec in specs:
                row = fly_spec(policy, spec, noise_name, noise, max_steps=max_steps, progress=progress,
                               controller=p.name)
                res.success[spec.label] = row.result.success_rate
                res.episodes[spec.label] = row.result.episodes
                res.steps[spec.label] = [e["steps"] for e in row.result.per_episode]
                res.crashes[spec.label] = row.result.crash_rate
                res.timeouts[spec.label] = row.result.timeout_rate
                res.contact_successes += len(row.contact_successes)
            res.seconds = t_load + time.perf_counter() - t0
            out.append(res)
            if on_result is not None:
                on_result(res)
    return out


def best(results: Sequence[CandidateResult]) -> CandidateResult:
    """The candidate with the highest mean success (the first of equals). ValueError for none, or for
    candidates flown on different rows (a goal-blind and a goal-conditioned one): their means do not compare."""
    if not results:
        raise ValueError("validation: no results to choose from")
    rows = {tuple(r.success) for r in results}
    if len(rows) > 1:
        raise ValueError(f"validation: the candidates were flown on different rows {sorted(rows)}; "
                         "choose among those of one kind (best_by_rows)")
    return max(results, key=lambda r: r.mean)  # max keeps the first of equal keys


def best_by_rows(results: Sequence[CandidateResult]) -> list[CandidateResult]:
    """:func:`best` of each group of candidates flown on the same rows, in order of each group's first member
    (one group unless goal-blind and goal-conditioned candidates are mixed)."""
    groups: dict[tuple[str, ...], list[CandidateResult]] = {}
    for r in results:
        groups.setdefault(tuple(r.success), []).append(r)
    return [best(g) for g in groups.values()]
