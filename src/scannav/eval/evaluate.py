"""Success-rate evaluation (paper §5, Table 1) and trajectory figures (§4.3, Figures 11-16).

The paper's success rate is "reaching the goal location, starting from the
beginning of the environment": every evaluation episode starts from the
course start (start mode ``"D"``) and counts as a success only when the goal
is reached without a ground-truth contact. Onboard-detected collisions (the
RANSAC detector the reward uses, paper §3) and ground-truth crashes are
reported separately, as are the mean of each reward term, the path length and
the simulated time to goal.

Outputs are staged in a hidden temp folder next to the destination and moved
into place only when everything was written (:func:`staged_output`), so a
failed command leaves no partial files.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

from ..env import rewards as R
from ..env.config import EnvConfig
from ..env.scan_env import ScanNavEnv
from ..world.course import Course
from .episodes import EpisodeRecord, PolicyFn, fly_episode


@dataclass
class EvalResult:
    """Aggregate outcome of ``episodes`` episodes of one controller on one course."""

    course: str
    """Course name."""
    controller: str
    """Policy name (run name, "untrained", "oracle", ...)."""
    episodes: int
    """Number of episodes flown."""
    seed: int
    """Episode k was reset with seed ``seed + k``."""
    success_rate: float
    """Fraction that reached the goal without ground-truth contact."""
    crash_rate: float
    """Fraction that made ground-truth contact (or left the bounds)."""
    collision_rate: float
    """Fraction in which the onboard detector reported a collision."""
    timeout_rate: float
    """Fraction ended by the step limit."""
    mean_return: float
    """Mean undiscounted return."""
    mean_terms: dict[str, float]
    """Mean per-episode sum of each reward term."""
    mean_path_length_m: float
    """Mean distance flown, metres."""
    mean_steps: float
    """Mean episode length, actions."""
    mean_time_to_goal_s: float | None
    """Mean simulated time to the goal over the successful episodes (None: no success)."""
    per_episode: list[dict[str, Any]] = field(default_factory=list)
    """One summary dict per episode (seed, success, crash, collision, return, terms, steps, path length)."""


def summarize(course: str, controller: str, records: Sequence[EpisodeRecord], seed: int = 0) -> EvalResult:
    """Aggregate flown episodes; raises ValueError if any record claims a success with a ground-truth crash."""
    if not records:
        raise ValueError(f"summarize({course!r}): no episodes")
    for k, r in enumerate(records):
        # The env guarantees this (goal_reached_requires_no_crash); a violation would inflate Table 1.
        if r.success and r.crash:
            raise ValueError(f"course {course!r} episode {k}: counted as a success despite a ground-truth crash")
    n = len(records)
    times = [r.time_to_goal_s for r in records if r.success and r.time_to_goal_s is not None]
    per = [{"seed": seed + k, "success": bool(r.success), "crash": bool(r.crash), "collision": bool(r.collision),
            "truncated": bool(r.truncated), "return": float(r.ret), "steps": int(r.length),
            "path_length_m": float(r.path_length_m), "time_to_goal_s": r.time_to_goal_s,
            "terms": {t: float(v) for t, v in r.terms.items()}} for k, r in enumerate(records)]
    terms = sorted({t for r in records for t in r.terms}, key=lambda t: (R.TERMS + (t,)).index(t))
    return EvalResult(
        course=course, controller=controller, episodes=n, seed=seed,
        success_rate=float(np.mean([r.success for r in records])),
        crash_rate=float(np.mean([r.crash for r in records])),
        collision_rate=float(np.mean([r.collision for r in records])),
        timeout_rate=float(np.mean([r.truncated for r in records])),
        mean_return=float(np.mean([r.ret for r in records])),
        mean_terms={t: float(np.mean([r.terms.get(t, 0.0) for r in records])) for t in terms},
        mean_path_length_m=float(np.mean([r.path_length_m for r in records])),
        mean_steps=float(np.mean([r.length for r in records])),
        mean_time_to_goal_s=float(np.mean(times)) if times else None,
        per_episode=per,
    )


def eval_env_config(base: EnvConfig | None = None, obs_mode: str | None = None) -> EnvConfig:
    """``base`` (default EnvConfig) with starts from the course start (mode "D"), as Table 1 requires."""
    cfg = base or EnvConfig()
    cfg = dataclasses.replace(cfg, start=dataclasses.replace(cfg.start, mode="D"))
    return dataclasses.replace(cfg, obs_mode=obs_mode) if obs_mode else cfg


def make_eval_env(course: str | Course, config: EnvConfig | None = None, obs_mode: str | None = None,
                  render_mode: str | None = None) -> ScanNavEnv:
    """A single env that starts every episode at the course start."""
    return ScanNavEnv(course, config=eval_env_config(config, obs_mode), render_mode=render_mode)


def evaluate(env: ScanNavEnv, policy: PolicyFn, episodes: int, seed: int = 0, controller: str = "policy",
             keep_records: int = 0, progress=None) -> tuple[EvalResult, list[EpisodeRecord]]:
    """Fly ``episodes`` episodes (episode k reset with seed ``seed + k``) and summarise them.

    Returns the result and the first ``keep_records`` episode records (for trajectory figures).
    ``progress`` is an optional tqdm bar advanced once per episode.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if env.cfg.start.mode != "D":
        raise ValueError(f"evaluate: the env must start from the course start (start.mode 'D'), "
                         f"got {env.cfg.start.mode!r}")
    records = []
    for k in range(episodes):
        records.append(fly_episode(env, policy, seed=seed + k))
        if progress is not None:
            progress.update(1)
    result = summarize(env.course.name, controller, records, seed)
    _add_end_sites(result, records, env)
    return result, records[:keep_records]


FAILURE_BIN_M = 2.0
"""Width of the route arc-length bins :func:`failure_sites` counts failed episodes in, metres."""


def end_sites(records: Sequence[EpisodeRecord], env: ScanNavEnv) -> list[dict[str, Any]]:
    """Where each episode of ``records`` (flown in ``env``) ended: ``end_pos_world_m``, ``end_route_s_m``
    (arc length along the course route), ``end_route_frac`` (that over the route's length) and ``end_area``."""
    ends = np.array([r.path_world_m[-1] for r in records], dtype=np.float64).reshape(-1, 3)
    s_m = env.task.route.project(ends)
    area = env.task.area_index(ends)
    names = [a.name for a in env.course.areas]
    length = float(env.task.route.length_m)
    return [{"end_pos_world_m": [float(v) for v in end], "end_route_s_m": float(s),
             "end_route_frac": float(s) / length if length > 0 else 0.0,
             "end_area": names[a] if a >= 0 else None} for end, s, a in zip(ends, s_m, area)]


def _add_end_sites(result: EvalResult, records: Sequence[EpisodeRecord], env: ScanNavEnv) -> None:
    """Record where each episode ended (:func:`end_sites`) in ``result.per_episode``."""
    for e, site in zip(result.per_episode, end_sites(records, env)):
        e.update(site)


def failure_sites(result: EvalResult, bin_m: float = FAILURE_BIN_M) -> list[tuple[str, int]]:
    """Where the failed episodes ended, most frequent first: ``("s 30-32 m (area2)", count)``.

    ``s`` is the arc length along the course route (its start is 0 m), binned by ``bin_m``
    metres, with the area the drone was in. Episodes without end sites (results from before
    they were recorded) are skipped."""
    if not bin_m > 0:
        raise ValueError(f"bin_m must be > 0, got {bin_m}")
    counts: dict[str, int] = {}
    for e in result.per_episode:
        if e["success"] or "end_route_s_m" not in e:
            continue
        lo = bin_m * math.floor(e["end_route_s_m"] / bin_m)
        key = f"s {lo:g}-{lo + bin_m:g} m" + (f" ({e['end_area']})" if e.get("end_area") else "")
        counts[key] = counts.get(key, 0) + 1
    return sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))


def failure_sites_markdown(results: Sequence[EvalResult], top: int = 4) -> str:
    """One bullet per result with failures: its ``top`` most frequent failure sites."""
    lines = []
    for r in results:
        sites = failure_sites(r)
        if sites:
            fails = sum(n for _, n in sites)
            lines.append(f"- {r.course} / {r.controller}: {fails} failed; "
                         + ", ".join(f"{k}: {n}" for k, n in sites[:top]))
    return ("Where failed episodes ended (arc length along the route):\n\n" + "\n".join(lines) + "\n") if lines else ""


# --------------------------------------------------------------------------- tables

def _pct(x: float) -> str:
    return f"{100 * x:.0f}%"


def results_markdown(results: Sequence[EvalResult]) -> str:
    """Markdown table in the style of the paper's Table 1: one row per course (and controller)."""
    for r in results:
        for e in r.per_episode:
            if e["success"] and e["crash"]:
                raise ValueError(f"{r.course}: an episode counted as a success despite a ground-truth crash")
    terms = list(dict.fromkeys(t for r in results for t in r.mean_terms))
    head = (["Course", "Controller", "Episodes", "Success rate", "Crash (ground truth)", "Collision (onboard)",
             "Timeout", "Mean return"] + [f"Mean {t}" for t in terms]
            + ["Path length [m]", "Steps", "Time to goal [s]"])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        ttg = f"{r.mean_time_to_goal_s:.1f}" if r.mean_time_to_goal_s is not None else "-"
        row = ([r.course, r.controller, str(r.episodes), _pct(r.success_rate), _pct(r.crash_rate),
                _pct(r.collision_rate), _pct(r.timeout_rate), f"{r.mean_return:.2f}"]
               + [f"{r.mean_terms.get(t, 0.0):.2f}" for t in terms]
               + [f"{r.mean_path_length_m:.1f}", f"{r.mean_steps:.0f}", ttg])
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def results_json(results: Sequence[EvalResult]) -> dict[str, Any]:
    """JSON-able dict of all results."""
    return {"results": [dataclasses.asdict(r) for r in results]}


# --------------------------------------------------------------------------- files

def file_mode() -> int:
    """Permission bits a plain ``open(..., "w")`` would give a new file under the current umask."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


@contextlib.contextmanager
def staged_output(final_dir: str | Path) -> Iterator[Path]:
    """Yield a temp folder; on success move its files into ``final_dir`` (created), on error delete it.

    Existing files of the same name in ``final_dir`` are replaced; others are kept.
    """
    final = Path(final_dir)
    parent = final.parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.tmp-", dir=parent))
    try:
        yield tmp
        final.mkdir(parents=True, exist_ok=True)
        for p in sorted(tmp.rglob("*")):
            dest = final / p.relative_to(tmp)
            if p.is_dir():
                dest.mkdir(parents=True, exist_ok=True)
            else:
                os.chmod(p, file_mode())     # mkstemp files are 0600; outputs follow the umask like any file
                os.replace(p, dest)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def write_results(results: Sequence[EvalResult], out_dir: str | Path) -> list[Path]:
    """Write ``results.md`` and ``results.json`` into an existing folder."""
    out = Path(out_dir)
    md, js = out / "results.md", out / "results.json"
    sites = failure_sites_markdown(results)
    md.write_text(results_markdown(results) + ("\n" + sites if sites else ""))
    js.write_text(json.dumps(results_json(results), indent=2) + "\n")
    return [md, js]


def write_trajectory_figures(course: Course, records: Sequence[EpisodeRecord], out_dir: str | Path,
                             label: str) -> list[Path]:
    """Per episode: top view coloured by time, by altitude, and the XY/XZ/YZ planes (paper §4.3)."""
    from .trajectory_plots import plot_planes, plot_top_view

    out, written = Path(out_dir), []
    for k, r in enumerate(records):
        outcome = "success" if r.success else "crash" if r.crash else "collision" if r.collision else "timeout"
        name = f"{label}, episode {k} ({outcome}, {r.length} steps)"
        stem = f"{course.name}_{label}_ep{k:03d}"
        written.append(plot_top_view(course, [(name, r.path_world_m)], out / f"{stem}_top_time.png", "time"))
        written.append(plot_top_view(course, [(name, r.path_world_m)], out / f"{stem}_top_altitude.png", "altitude"))
        written.append(plot_planes(course, [(name, r.path_world_m)], out / f"{stem}_planes.png"))
    return written


def write_comparison_figures(course: Course, untrained: EpisodeRecord, trained: EpisodeRecord, out_dir: str | Path,
                             trained_label: str = "trained") -> list[Path]:
    """"Untrained next to trained" (Figures 11-13 vs 14-16): top views (coloured by time) stacked, planes overlaid."""
    from .trajectory_plots import plot_planes, plot_top_view

    out = Path(out_dir)
    paths = [("untrained (random init)", untrained.path_world_m), (trained_label, trained.path_world_m)]
    return [
        plot_top_view(course, paths, out / f"{course.name}_untrained_vs_trained_top.png", "time",
                      title=f"{course.name}: untrained vs trained"),
        plot_planes(course, paths, out / f"{course.name}_untrained_vs_trained_planes.png"),
    ]


def policy_env_config(policy, obs_mode: str | None = None, max_steps: int | None = None):
    """The env ``policy`` (a :class:`~scannav.agent.inference.LoadedPolicy`) was trained in, as far as
    its run config says (rewards, detector, camera, limits, the goal observation of a goal-conditioned
    policy, the frame stack), but started from the course start D.

    ``obs_mode`` overrides the policy's observation mode (None keeps it); ``max_steps`` the step limit.
    Raises ValueError when the run config's env section does not parse."""
    from ..configio import config_from_dict
    from ..env.config import EnvConfig

    cfg = EnvConfig()
    env_dict = policy.run_config.get("env") if policy.run_config else None
    if isinstance(env_dict, dict):  # as `scannav train` saves it: configio.config_to_dict(EnvConfig)
        cfg = config_from_dict(EnvConfig, env_dict, f"{policy.source}: run_config.env")
    spec = policy.spec
    if spec.height_px is not None and not (isinstance(env_dict, dict) and "world" in env_dict):
        cam = dataclasses.replace(cfg.world.camera, height_px=spec.height_px, width_px=spec.width_px,
                                  **({"max_range_m": spec.max_range_m} if spec.max_range_m else {}))
        cfg = dataclasses.replace(cfg, world=dataclasses.replace(cfg.world, camera=cam))
    if spec.has_goal and not cfg.goal_obs:
        # A goal-conditioned policy whose run config does not say so (a weights-only checkpoint, a foreign
        # ONNX graph): switch the goal on, with its distance clip where it is known.
        goal = cfg.goal if spec.goal_max_distance_m is None else \
            dataclasses.replace(cfg.goal, max_distance_m=spec.goal_max_distance_m)
        cfg = dataclasses.replace(cfg, goal_obs=True, goal=goal)
    if spec.frame_stack != cfg.frame_stack:
        # A frame-stacking policy whose run config does not say so (a weights-only checkpoint, a foreign
        # ONNX graph): its inputs' channels fix the number of frames.
        cfg = dataclasses.replace(cfg, frame_stack=spec.frame_stack)
    if spec.frame_stride != cfg.frame_stride:
        # Likewise for the stride, which only a run config or an export's metadata records.
        cfg = dataclasses.replace(cfg, frame_stride=spec.frame_stride)
    if max_steps is not None:
        cfg = dataclasses.replace(cfg, max_steps=max_steps)
    return eval_env_config(cfg, obs_mode or spec.obs_mode)


def run_course(policy) -> str | None:
    """The course ``policy`` was trained on, from its run config (None if it does not say)."""
    rc = policy.run_config or {}
    c = rc.get("course", (rc.get("env") or {}).get("course") if isinstance(rc.get("env"), dict) else None)
    return c if isinstance(c, str) else None


def policy_fn_for(policy, stochastic: bool, seed: int) -> PolicyFn:
    """``policy``'s (obs, info) -> action: the mean, or (``stochastic``) samples drawn with a Generator seeded ``seed``."""
    return policy.policy_fn(deterministic=not stochastic,
                            rng=np.random.default_rng(seed) if stochastic else None)


# --------------------------------------------------------------------------- scannav eval

def policy_envs(policy, courses: Sequence[str], config: EnvConfig) -> list[ScanNavEnv]:
    """One eval env per distinct course, each checked against ``policy``'s observations; every env is built
    before anything flies, so an unknown course or a misfit policy fails first."""
    envs = []
    for c in dict.fromkeys(courses):
        env = make_eval_env(c, config)
        policy.check_compatible(env.observation_space)
        envs.append(env)
    return envs


def evaluate_to_folder(policy, envs: Sequence[ScanNavEnv], episodes: int, seed: int, out: str | Path, *,
                       untrained=None, stochastic: bool = False, trajectories: int = 0) -> list[EvalResult]:
    """What ``scannav eval`` writes: fly ``policy`` (and the ``untrained`` baseline, if given) ``episodes``
    times on every env, with a progress bar; write results.md / results.json, the top-view and plane figures
    of the first ``trajectories`` episodes per controller and env, and with a baseline the untrained-vs-trained
    figures of episode 0, into ``out`` (staged: all or nothing)."""
    from tqdm import tqdm

    controllers = [(policy.name, policy)] + ([("untrained", untrained)] if untrained is not None else [])
    keep = max(trajectories, 1 if len(controllers) > 1 else 0)
    results = []
    with staged_output(out) as tmp, tqdm(total=episodes * len(envs) * len(controllers), desc="eval",
                                         unit="ep", dynamic_ncols=True) as bar:
        for env in envs:
            recs = {}
            for name, pol in controllers:
                bar.set_postfix_str(f"{env.course.name} / {name}")
                res, recs[name] = evaluate(env, policy_fn_for(pol, stochastic, seed), episodes, seed, name,
                                           keep_records=keep, progress=bar)
                results.append(res)
            if trajectories:
                for name, _ in controllers:
                    write_trajectory_figures(env.course, recs[name][:trajectories], tmp, name)
            if len(controllers) > 1:
                write_comparison_figures(env.course, recs["untrained"][0], recs[policy.name][0], tmp, policy.name)
        write_results(results, tmp)
    return results
