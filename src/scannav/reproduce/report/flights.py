"""The flown parts of REPORT.md: the Table 1 equivalent, untrained-vs-trained trajectories, the 3-D map.

Table 1 of the paper is the success rate "starting from the beginning of the
environment": every episode here starts from the course start (start mode D,
:func:`scannav.eval.evaluate.eval_env_config`), episode k is reset with seed k
(k = 0..N-1) and the policy acts deterministically (the Gaussian mean). Each
policy flies in the env it was trained in, as far as its run config says
(:func:`scannav.eval.evaluate.policy_env_config`: observation mode, camera, limits),
so a depth-only policy is never fed RGB-D frames.

The targets (static >= 90 %, dynamic >= 80 %, unknown aim >= 50 %) are data
(:class:`TableRow`); whether each is met is computed from the measured rate.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

from ...eval.episodes import EpisodeRecord
from ...eval.evaluate import EvalResult

UNTRAINED_LABEL = "untrained (random init)"


@dataclass(frozen=True)
class TableRow:
    """One trained row of the Table 1 equivalent: a policy flown on a course, with its success target."""

    course: str
    """Course flown (a shipped course name or a YAML path)."""
    policy: str
    """Shipped policy name (``src/scannav/policies/<policy>.pt``)."""
    min_success: float
    """Success rate from the start the row should reach, as a fraction in [0, 1]."""
    kind: str = "target"
    """"target" (a requirement) or "aim" (a goal, e.g. zero-shot on the unknown course)."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_success <= 1.0:
            raise ValueError(f"TableRow.min_success must be in [0, 1], got {self.min_success}")
        if self.kind not in ("target", "aim"):
            raise ValueError(f"TableRow.kind must be 'target' or 'aim', got {self.kind!r}")


DEFAULT_ROWS = (
    TableRow("static", "static", 0.9),
    TableRow("dynamic", "dynamic", 0.8),
    # Zero-shot: neither policy was trained on the unknown course; both are flown there.
    TableRow("unknown", "static", 0.5, "aim"),
    TableRow("unknown", "dynamic", 0.5, "aim"),
)
"""The paper's three courses; static >= 90 %, dynamic >= 80 %, unknown aim >= 50 % (issue 7)."""


@dataclass
class RowResult:
    """A flown row: what was flown and what happened."""

    row: TableRow | None
    """The trained row (None for the untrained baseline)."""
    controller: str
    """Policy label in the table."""
    trained_on: str | None
    """Course named in the policy's run config (None: unknown or untrained)."""
    result: EvalResult
    """Aggregate of the N episodes."""
    records: list[EpisodeRecord] = field(default_factory=list)
    """Every flown episode (record k has seed k), for the trajectory figures."""

    @property
    def met(self) -> bool | None:
        """Whether the success rate reaches the row's target (None for the untrained baseline)."""
        return None if self.row is None else self.result.success_rate >= self.row.min_success


@dataclass
class Table:
    """The Table 1 equivalent: trained rows in row order, then one untrained row per course."""

    rows: list[RowResult]
    """Trained rows, in :class:`TableRow` order."""
    untrained: dict[str, RowResult]
    """Course → the random-init baseline flown there."""
    courses: dict[str, object]
    """Course → the loaded :class:`~scannav.world.course.Course` (for the figures)."""
    episodes: int
    """Episodes per row (seeds 0..episodes-1)."""


def fly_table(policies: dict, rows: Sequence[TableRow], episodes: int, max_steps: int | None = None,
              untrained_seed: int = 0, progress=None) -> Table:
    """Fly every row and one untrained baseline per course.

    ``policies`` maps policy name → :class:`~scannav.agent.inference.LoadedPolicy`. The baseline of a
    course is a fresh random init (seed ``untrained_seed``) of the first row's network, flown in that
    row's env, so it differs from the trained row only by the weights.
    """
    from ...agent.inference import random_init_policy
    from ...eval.evaluate import evaluate, make_eval_env, policy_env_config, run_course

    envs = {}
    for row in rows:  # build every env first: an unknown course or a misfit policy fails before any flight
        pol = policies[row.policy]
        env = make_eval_env(row.course, policy_env_config(pol, None, max_steps))
        pol.check_compatible(env.observation_space)
        envs[row] = env
    out, untrained, courses = [], {}, {}
    for row in rows:
        pol, env = policies[row.policy], envs[row]
        if progress is not None:
            progress.set_postfix_str(f"{row.course} / {row.policy}")
        res, recs = evaluate(env, pol.policy_fn(deterministic=True), episodes, 0, pol.name,
                             keep_records=episodes, progress=progress)
        out.append(RowResult(row, pol.name, run_course(pol), res, recs))
        courses.setdefault(row.course, env.course)
        if row.course not in untrained:
            net = pol.train_config.network if pol.train_config is not None else None
            base = random_init_policy(env.observation_space, env.action_space, seed=untrained_seed, network=net)
            if progress is not None:
                progress.set_postfix_str(f"{row.course} / untrained")
            res, recs = evaluate(env, base.policy_fn(deterministic=True), episodes, 0, UNTRAINED_LABEL,
                                 keep_records=episodes, progress=progress)
            untrained[row.course] = RowResult(None, UNTRAINED_LABEL, None, res, recs)
    for env in envs.values():
        env.close()
    return Table(out, untrained, courses, episodes)


def check_no_crash_success(table: Table) -> str:
    """Raise ValueError if any success has a ground-truth contact; else a one-line statement of the check."""
    n_success = 0
    for r in table.rows + list(table.untrained.values()):
        for e in r.result.per_episode:
            if e["success"] and e["crash"]:
                raise ValueError(f"{r.result.course} / {r.controller}: episode seed {e['seed']} counted as a "
                                 "success despite a ground-truth crash")
            n_success += bool(e["success"])
    return (f"Checked per episode: none of the {n_success} successful episodes made ground-truth contact "
            "(a success requires reaching the goal without it).")


def _pct(x: float) -> str:
    return f"{100 * x:.0f}%"


def _line(cells: Sequence[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def table_markdown(table: Table) -> str:
    """The Table 1 equivalent as markdown, targets and met / not met next to the measured rate."""
    head = ["Course", "Policy", "Trained on", "Success", "Target", "Met?", "Onboard collisions",
            "Ground-truth crashes", "Timeouts", "Mean return", "Mean steps", "Time to goal [s]"]
    lines = [_line(head), "|" + "---|" * len(head)]

    def cells(r: RowResult) -> list[str]:
        res = r.result
        ttg = f"{res.mean_time_to_goal_s:.1f}" if res.mean_time_to_goal_s is not None else "-"
        if r.row is None:
            target, met = "-", "-"
        else:
            target = f"{'>=' if r.row.kind == 'target' else 'aim >='} {_pct(r.row.min_success)}"
            met = "met" if r.met else "not met"
        return [res.course, r.controller, r.trained_on or "-", f"**{_pct(res.success_rate)}**", target, met,
                _pct(res.collision_rate), _pct(res.crash_rate), _pct(res.timeout_rate), f"{res.mean_return:.2f}",
                f"{res.mean_steps:.0f}", ttg]

    for course in dict.fromkeys(r.row.course for r in table.rows):
        lines += [_line(cells(r)) for r in table.rows if r.row.course == course]
        lines.append(_line(cells(table.untrained[course])))
    return "\n".join(lines) + "\n"


def zero_shot_note(table: Table) -> str:
    """Whether the unknown-course rows are really zero-shot, from the policies' run configs."""
    unknown = [r for r in table.rows if r.row.kind == "aim"]
    if not unknown:
        return ""
    seen = [r for r in unknown if r.trained_on == r.row.course]
    if seen:
        return ("**Not zero-shot:** " + ", ".join(f"{r.controller} was trained on {r.trained_on}" for r in seen)
                + ".")
    trained = dict.fromkeys(f"the {r.controller} policy was trained on {r.trained_on or 'an unrecorded course'}"
                            for r in unknown)
    return (f"Zero-shot on {', '.join(dict.fromkeys(r.row.course for r in unknown))}: per the run configs, "
            f"{', '.join(trained)}, never on it.")


# --------------------------------------------------------------------------- figures

def _pick_episode(r: RowResult) -> int:
    """Index of the first successful episode (the paper draws successful flights), else 0."""
    return next((k for k, rec in enumerate(r.records) if rec.success), 0)


def outcome(rec: EpisodeRecord) -> str:
    """"success", "crash", "collision" or "timeout"."""
    return "success" if rec.success else "crash" if rec.crash else "collision" if rec.collision else "timeout"


def write_trajectories(table: Table, courses: Sequence[str], fig_dir: Path) -> list[tuple[str, str, list[Path]]]:
    """Untrained next to trained (top view, XY/XZ/YZ planes) for each course in ``courses`` that was flown.

    Uses the first trained row of the course; both controllers are shown on the same seed (the trained
    policy's first success, else seed 0). Returns (course, caption, [png, ...]) per course.
    """
    from ...eval.evaluate import write_comparison_figures

    out = []
    for course in courses:
        row = next((r for r in table.rows if r.row.course == course), None)
        if row is None:
            continue
        k = _pick_episode(row)
        base = table.untrained[course].records[k]
        trained = row.records[k]
        pngs = write_comparison_figures(table.courses[course], base, trained, fig_dir, f"{row.controller} policy")
        caption = (f"{course}, seed {k}: untrained {outcome(base)} after {base.length} steps; "
                   f"{row.controller} policy {outcome(trained)} after {trained.length} steps")
        out.append((course, caption, pngs))
    return out


def write_map3d(policy, course: str, seed: int, voxel_m: float, out_png: Path,
                max_steps: int | None = None) -> tuple[str, Path]:
    """Fly one episode with frames recorded and draw the fused-depth map with the path (PNG only).

    The env gives RGB-D whatever the policy reads (it is fed only its own keys), so the map is coloured.
    Returns (caption, png).
    """
    from ...eval.evaluate import policy_env_config
    from ...eval.episodes import fly_episode
    from ...eval.evaluate import make_eval_env
    from ...eval.map3d import fuse_episode, write_png

    env = make_eval_env(course, policy_env_config(policy, "rgbd", max_steps))
    try:
        policy.check_compatible(env.observation_space, allow_extra_keys=True)
        rec = fly_episode(env, policy.policy_fn(deterministic=True), seed=seed, record_frames=True)
        cloud = fuse_episode(rec, env.cfg.world.camera, voxel_m)
        title = f"{env.course.name}: {policy.name} policy, seed {seed} ({outcome(rec)}, {rec.length} steps)"
        write_png(cloud, rec.path_world_m, out_png, title)
    finally:
        env.close()
    caption = (f"{env.course.name}, {policy.name} policy, seed {seed}: {outcome(rec)} after {rec.length} steps, "
               f"{rec.path_length_m:.1f} m flown; {len(cloud)} points ({voxel_m:g} m voxels) fused from "
               f"{len(rec.frames)} depth frames with ground-truth poses")
    return caption, out_png


def map3d_seed(table: Table, course: str) -> int:
    """Seed of the episode to map: the first success of the course's first trained row, else 0."""
    row = next((r for r in table.rows if r.row.course == course), None)
    return 0 if row is None else _pick_episode(row)
