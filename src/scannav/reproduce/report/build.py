"""``scannav report`` / ``make report``: regenerate REPORT.md from the shipped policies and the saved logs (issue 7).

Inputs:

- the shipped policies ``<policies>/<name>.pt`` (:mod:`scannav.policies`), flown now; the Generalisation
  section (:mod:`scannav.reproduce.report.generalisation`) flies ``general``, ``navigator`` (goal-conditioned:
  its own waypoint rows on unknown), ``static`` and ``dynamic`` from their ``.onnx`` (else ``.pt``) files and
  lists one not shipped yet;
- the training logs ``<logs>/<name>/`` (:mod:`scannav.reproduce.report.logs`);
- the ablation runs ``<logs>/ablation/<scheme>-s<seed>/``, summarised by
  :mod:`scannav.reproduce.ablation.table` and drawn by :mod:`scannav.reproduce.ablation.figure`
  (imported lazily: without them, or without runs, the section says "ablation: not run yet");
- the method notes ``reports/notes.md``, included verbatim.

Outputs: ``<out>/REPORT.md`` and ``<out>/reports/figures/*.png``, linked with
relative paths. ``reports/figures/`` belongs to the report and is replaced as
a whole, so no figure of an older report lingers. Everything is written into a
hidden temp folder inside ``<out>`` first and moved into place only when the
whole report was built (figures first, REPORT.md last), so a failure anywhere
leaves the previous REPORT.md and its figures untouched and no temp folder.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import importlib
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

from .flights import DEFAULT_ROWS, TableRow
from .generalisation import POLICIES as GENERALISATION_POLICIES

REPORT_NAME = "REPORT.md"
FIGURES = Path("reports") / "figures"
"""Figure folder, relative to the output folder (and to REPORT.md's links)."""
QUICK_EPISODES = 3
"""Episodes per Table 1 row in ``--quick`` mode (a smoke test, not a measurement)."""
SECTIONS = (
    "## 1. Success rate from the start (Table 1)",
    "## 2. Generalisation",
    "## 3. Learning curves",
    "## 4. Trajectories: untrained vs trained",
    "## 5. 3-D map of a static episode",
    "## 6. Ablation",
    "## 7. Training",
    "## 8. Changes from the paper and why",
    "## How to regenerate",
)
"""Section headers of REPORT.md, in order."""
ABLATION = "scannav.reproduce.ablation"
"""Package of the ablation modules the ablation section imports (lazily)."""


@dataclass(frozen=True)
class ReportConfig:
    """What ``scannav report`` reads, flies and writes."""

    out_dir: Path = Path(".")
    """Folder receiving REPORT.md and reports/figures/."""
    policy_dir: Path | None = None
    """Folder of the shipped ``<name>.pt`` files (None: ``src/scannav/policies``)."""
    logs_dir: Path = Path("reports/logs")
    """Folder of the training logs ``<name>/`` and ``ablation/``."""
    notes: Path = Path("reports/notes.md")
    """Method notes included verbatim as "Changes from the paper and why" (skipped if absent)."""
    episodes: int = 100
    """Episodes per Table 1 row; episode k is reset with seed k."""
    quick: bool = False
    """Smoke mode for tests and CI: smaller figures and a coarser 3-D map; the caller also passes few episodes."""
    rows: tuple[TableRow, ...] = DEFAULT_ROWS
    """Trained rows of Table 1 with their targets; an untrained row is added per course."""
    trajectory_courses: tuple[str, ...] = ("static", "dynamic")
    """Courses drawn untrained vs trained (top view and XY/XZ/YZ planes)."""
    map_course: str = "static"
    """Course of the 3-D map episode (flown by that course's first row policy)."""
    voxel_m: float = 0.1
    """Voxel size of the fused 3-D map, metres (``quick``: at least 0.25)."""
    max_steps: int | None = None
    """Episode step limit (None: each env's own limit, as in training)."""
    untrained_seed: int = 0
    """Initialisation seed of the random-init baseline."""
    time_to_target: dict[str, float] = field(default_factory=lambda: {"static": 0.9, "dynamic": 0.8})
    """Run name → success-from-start threshold whose first crossing is reported (issue 7: 90 % on static)."""
    generalisation_policies: tuple[str, ...] = GENERALISATION_POLICIES
    """Policies of the Generalisation section (each ``<name>.onnx``, else ``.pt``; one not shipped is listed as
    "not shipped yet" there, whatever ``allow_missing`` says: the general policy and the navigator are still
    training)."""
    generalisation_episodes: int | None = None
    """Episodes per Generalisation row (fixed course: seeds 0..N-1; test courses: N courses, one episode each);
    None: ``episodes``."""
    allow_missing: bool = False
    """Build a partial report from the policies that are shipped, naming the missing ones at the top
    (False: a missing policy is an error, so that a lost file cannot shrink the report unnoticed)."""

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ValueError(f"ReportConfig.episodes must be >= 1, got {self.episodes}")
        if not self.voxel_m > 0:
            raise ValueError(f"ReportConfig.voxel_m must be > 0, got {self.voxel_m}")
        if self.generalisation_episodes is not None and self.generalisation_episodes < 1:
            raise ValueError(f"ReportConfig.generalisation_episodes must be >= 1, got {self.generalisation_episodes}")
        if not self.rows:
            raise ValueError("ReportConfig.rows is empty")
        if self.map_course not in {r.course for r in self.rows}:
            raise ValueError(f"ReportConfig.map_course {self.map_course!r} is not a course of ReportConfig.rows")

    @property
    def policy_names(self) -> list[str]:
        """Shipped policies the report needs, in row order."""
        return list(dict.fromkeys(r.policy for r in self.rows))


# --------------------------------------------------------------------------- staging

@contextlib.contextmanager
def staged_report(out_dir: Path) -> Iterator[Path]:
    """Yield a temp folder inside ``out_dir`` holding ``reports/figures/``; on success install it, else delete it."""
    from ...eval.evaluate import file_mode

    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".report.tmp-", dir=out_dir))
    try:
        (tmp / FIGURES).mkdir(parents=True)
        yield tmp
        mode = file_mode()  # save_figure's temp files are 0600; the report follows the umask like any file
        for p in [tmp / REPORT_NAME, *(tmp / FIGURES).iterdir()]:
            os.chmod(p, mode)
        dest = out_dir / FIGURES
        dest.parent.mkdir(parents=True, exist_ok=True)
        old = tmp / "previous-figures"
        if dest.exists():
            os.replace(dest, old)
        try:
            os.replace(tmp / FIGURES, dest)
        except BaseException:
            if old.exists():
                os.replace(old, dest)
            raise
        # Last, so that REPORT.md never links to figures that are not there yet.
        os.replace(tmp / REPORT_NAME, out_dir / REPORT_NAME)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _img(root: Path, png: Path, alt: str) -> str:
    return f"![{alt}]({png.relative_to(root).as_posix()})"


# --------------------------------------------------------------------------- sections

def narrow_to_shipped(cfg: ReportConfig) -> tuple[ReportConfig, list[str]]:
    """``cfg`` with only the rows whose policy is shipped, and the names of those that are not.

    Raises FileNotFoundError naming the first missing policy unless ``cfg.allow_missing``,
    and also when nothing at all is shipped (there would be no report to write)."""
    from ...policies import shipped_policy_path

    missing = []
    for name in cfg.policy_names:
        try:
            shipped_policy_path(name, "pt", cfg.policy_dir)
        except FileNotFoundError:
            if not cfg.allow_missing:
                raise
            missing.append(name)
    if not missing:
        return cfg, []
    rows = tuple(r for r in cfg.rows if r.policy not in missing)
    if not rows:
        raise FileNotFoundError(f"no shipped policy for the report (missing: {', '.join(missing)}; "
                                f"looked in {cfg.policy_dir or 'src/scannav/policies'})")
    courses = {r.course for r in rows}
    return dataclasses.replace(
        cfg, rows=rows, trajectory_courses=tuple(c for c in cfg.trajectory_courses if c in courses),
        map_course=cfg.map_course if cfg.map_course in courses else rows[0].course), missing


def _missing_banner(missing: list[str]) -> list[str]:
    if not missing:
        return []
    names = ", ".join(f"`{m}`" for m in missing)
    return [f"> **Partial report** (`--allow-missing`): no shipped policy {names} yet, so its Table 1 rows, "
            "trajectories, learning curves and training row are absent below, and its targets are not "
            "assessed.", ""]


def _load_policies(cfg: ReportConfig) -> dict:
    """Every shipped policy the rows need (fails before anything is flown or written)."""
    from ...agent.inference import load_policy
    from ...policies import shipped_policy_path

    return {name: load_policy(shipped_policy_path(name, "pt", cfg.policy_dir)) for name in cfg.policy_names}


def _section_table(cfg: ReportConfig, table) -> list[str]:
    from ...eval.evaluate import failure_sites_markdown, results_markdown
    from .flights import check_no_crash_success, table_markdown, zero_shot_note

    check = check_no_crash_success(table)
    print(check)
    met = [r for r in table.rows if r.met]
    return [SECTIONS[0], "",
            f"Success = reaching the goal without ground-truth contact, every episode starting from the course "
            f"start (start mode D), {table.episodes} episodes per row (seeds 0..{table.episodes - 1}), "
            "deterministic actions (the policy mean). Onboard collisions are the RANSAC detector's (they end an "
            "episode, as in the paper); ground-truth crashes are the simulator's contacts. Time to goal is "
            "simulated time over the successful episodes.", "",
            table_markdown(table),
            f"{len(met)} of {len(table.rows)} targets met. {zero_shot_note(table)}", "", check, "",
            failure_sites_markdown([r.result for r in table.rows]),
            "<details><summary>Mean of each reward term per episode</summary>", "",
            results_markdown([r.result for r in table.rows + list(table.untrained.values())]), "</details>", ""]


def _section_generalisation(cfg: ReportConfig, flights: list, specs, tmp: Path) -> list[str]:
    from .generalisation import section_markdown

    label = str(cfg.policy_dir) if cfg.policy_dir is not None else "src/scannav/policies"
    return section_markdown(flights, specs, tmp, tmp / FIGURES, SECTIONS[1], label)


def _section_curves(cfg: ReportConfig, logs: list, tmp: Path) -> list[str]:
    from ...eval.learning_curves import plot_learning_curves, read_run
    from .logs import plot_success_from_start, time_to_target_markdown

    lines = [SECTIONS[2], "",
             "Training episodes start from RSP/CSS draws (paper §3.1), so their success rate is not Table 1's; "
             "the success from the start is measured separately per checkpoint by `scannav watch` (evals.csv, "
             "validation seeds 10000+, disjoint from the table's).", ""]
    for lg in logs:
        lines += [f"### {lg.name}", ""]
        if lg.has_episodes:
            try:
                curves = read_run(lg.folder)
            except ValueError as e:
                lines += [f"No learning curves: {e}.", ""]
            else:
                png = plot_learning_curves([curves], tmp / FIGURES / f"learning_curves_{lg.name}.png")
                lines += [f"{len(curves.global_step):,} training episodes up to step "
                          f"{curves.global_step[-1]:,.0f}: total reward, each reward term, success, length.", "",
                          _img(tmp, png, f"learning curves of {lg.name}"), ""]
        lines += [f"- {p}" for p in lg.problems] + ([""] if lg.problems else [])
    lines += ["### Success from the start during training", ""]
    png = plot_success_from_start(logs, cfg.time_to_target, tmp / FIGURES / "success_from_start.png", cfg.quick)
    lines += [_img(tmp, png, "success from the start vs env steps and wall-clock"), ""] if png else \
        ["No evals.csv rows in any run: success from the start was not watched during training.", ""]
    lines += ["Time to the target success from the start (first evaluated checkpoint reaching it; wall-clock is "
              "training time from progress.csv):", "", time_to_target_markdown(logs, cfg.time_to_target)]
    return lines


def _section_trajectories(cfg: ReportConfig, table, tmp: Path) -> list[str]:
    from .flights import write_trajectories

    lines = [SECTIONS[3], "",
             "The same seed flown by a random-init network and by the trained policy (paper Figures 11-16): top "
             "view coloured by time, and the XY, XZ and YZ planes. Green dot: start; red cross: end.", ""]
    drawn = write_trajectories(table, cfg.trajectory_courses, tmp / FIGURES)
    for course, caption, pngs in drawn:
        lines += [f"### {course}", "", caption + ".", ""] + [_img(tmp, p, f"{course} {p.stem}") + "\n" for p in pngs]
    if not drawn:
        lines += ["No course of the table matches ReportConfig.trajectory_courses.", ""]
    return lines


def _section_map(cfg: ReportConfig, policies: dict, table, tmp: Path) -> list[str]:
    from .flights import map3d_seed, write_map3d

    row = next(r for r in cfg.rows if r.course == cfg.map_course)
    seed = map3d_seed(table, cfg.map_course)
    voxel = max(cfg.voxel_m, 0.25) if cfg.quick else cfg.voxel_m
    caption, png = write_map3d(policies[row.policy], cfg.map_course, seed, voxel,
                               tmp / FIGURES / f"map3d_{cfg.map_course}.png", cfg.max_steps)
    return [SECTIONS[4], "",
            "Depth frames back-projected with the simulator's poses and voxel-fused (the paper uses RTAB-Map; "
            "visualisation only, never used for control). `scannav play POLICY --map3d` also writes the PLY and an "
            "interactive HTML.", "", caption + ".", "", _img(tmp, png, "fused 3-D map with the flown path"), ""]


def _section_ablation(cfg: ReportConfig, tmp: Path) -> list[str]:
    folder = cfg.logs_dir / "ablation"
    lines = [SECTIONS[5], ""]
    if not folder.is_dir() or not any(p.is_dir() for p in folder.iterdir()):
        return lines + [f"ablation: not run yet (no runs in {folder}).", ""]
    try:
        table, figure = (importlib.import_module(f"{ABLATION}.{m}") for m in ("table", "figure"))
    except ModuleNotFoundError as e:
        if e.name not in (ABLATION, f"{ABLATION}.table", f"{ABLATION}.figure"):
            raise
        return lines + [f"ablation: not run yet (the {e.name} module is not installed).", ""]
    summary = table.ablation_summary(folder)
    if not summary:  # run folders exist, but no checkpoint of theirs has been evaluated from the start yet
        return lines + [f"ablation: not run yet (no run in {folder} has an evaluation yet).", ""]
    png = tmp / FIGURES / "ablation.png"
    figure.plot_ablation(folder, png)
    lines += [_ablation_setup(folder), "", table.ablation_markdown(summary).rstrip("\n"), ""]
    if png.is_file():
        lines += [_img(tmp, png, "ablation"), ""]
    return lines


def _ablation_setup(folder: Path) -> str:
    """One sentence on what the ablation ran, read from its runs' config.json (not assumed)."""
    import json

    setups = []
    for cfg_path in sorted(folder.glob("*/config.json")):
        try:
            a = json.loads(cfg_path.read_text()).get("ablation") or {}
        except (OSError, ValueError):
            continue
        setups.append((a.get("course"), a.get("obs_mode"), a.get("total_env_steps"), a.get("num_envs"),
                       a.get("eval_episodes"), a.get("eval_every_updates")))
    if not setups:
        return "Setup: unknown (no readable config.json in the ablation runs)."
    kinds = sorted(set(setups), key=str)
    if len(kinds) > 1:
        return f"Setup: the runs differ ({len(kinds)} different setups); compare with care."
    course, obs, steps, envs, eps, every = kinds[0]
    return (f"Setup: course `{course}`, {obs} observations, {len(setups)} runs, {steps:,} env steps each "
            f"({envs} envs), success from the course start over {eps} episodes every {every} updates on "
            "validation seeds. Every scheme gets the same budget; the table's numbers are what was measured, "
            "including when they do not support the paper's claim.")


def _section_training(logs: list, policies: dict) -> list[str]:
    from ...policies import FORMATS
    from .logs import training_markdown

    counters = {name: p.counters for name, p in policies.items()}
    lines = [SECTIONS[6], "",
             "From each run's summary.json; \"Shipped checkpoint step\" is the step counter stored in the shipped "
             "`.pt` itself (it should match the run's env steps).", "",
             training_markdown(logs, counters), "Shipped files:", ""]
    for name, p in policies.items():
        files = [Path(p.source).with_suffix(f".{f}") for f in FORMATS]
        have = ", ".join(f"`{f.name}` ({f.stat().st_size / 1e6:.1f} MB)" if f.is_file() else f"`{f.name}` missing"
                         for f in files)
        lines.append(f"- {name}: {have}; observation {p.spec.describe()}")
    return lines + [""]


def _section_notes(cfg: ReportConfig) -> list[str]:
    lines = [SECTIONS[7], ""]
    if cfg.notes.is_file():
        return lines + [cfg.notes.read_text().rstrip("\n"), ""]
    return lines + [f"_{cfg.notes} is not written yet._", ""]


def _header(cfg: ReportConfig) -> list[str]:
    from ... import __version__

    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = ["# SCAN reproduction report", "",
             f"Generated by `scannav report` (scannav {__version__}) on {now} from the shipped policies and the "
             f"training logs in `{cfg.logs_dir}`. Do not edit by hand: see [How to regenerate](#how-to-regenerate).",
             ""]
    if cfg.quick:
        lines += [f"> **Quick mode** (`--quick`): {cfg.episodes} episodes per row, reduced figures. A smoke test of "
                  "the report, not a measurement.", ""]
    return lines


# --------------------------------------------------------------------------- entry point

def build_report(cfg: ReportConfig, progress: bool = True) -> Path:
    """Fly, plot and write ``<out>/REPORT.md`` and ``<out>/reports/figures/``; returns the REPORT.md path."""
    from tqdm import tqdm

    from ...eval.generalisation import default_specs
    from .flights import fly_table
    from .generalisation import episodes_to_fly, fly_section, load_section_policies
    from .logs import read_logs

    cfg, missing = narrow_to_shipped(cfg)
    policies = _load_policies(cfg)
    gen_policies = load_section_policies(cfg.policy_dir, cfg.generalisation_policies)
    specs = default_specs(cfg.generalisation_episodes or cfg.episodes)
    logs = [read_logs(cfg.logs_dir, name) for name in cfg.policy_names]
    n_courses = len({r.course for r in cfg.rows})
    with staged_report(Path(cfg.out_dir)) as tmp:
        with tqdm(total=cfg.episodes * (len(cfg.rows) + n_courses), desc="table 1", unit="ep",
                  dynamic_ncols=True, disable=not progress) as bar:
            table = fly_table(policies, cfg.rows, cfg.episodes, cfg.max_steps, cfg.untrained_seed, bar)
        with tqdm(total=episodes_to_fly(gen_policies, specs), desc="generalisation", unit="ep",
                  dynamic_ncols=True, disable=not progress) as bar:
            flights = fly_section(gen_policies, specs, cfg.max_steps, bar)
        md = (_header(cfg) + _missing_banner(missing) + _section_table(cfg, table)
              + _section_generalisation(cfg, flights, specs, tmp) + _section_curves(cfg, logs, tmp)
              + _section_trajectories(cfg, table, tmp) + _section_map(cfg, policies, table, tmp)
              + _section_ablation(cfg, tmp) + _section_training(logs, policies) + _section_notes(cfg)
              + [SECTIONS[8], "",
                 "`make report` (= `python -m scannav report`) rebuilds this file and `reports/figures/` from "
                 "`src/scannav/policies/*.pt` (the Generalisation section flies the `.onnx` files), `reports/logs/` "
                 "and `reports/notes.md`; `scannav report --quick` is the fast smoke version used by the tests. "
                 "Nothing is cached: every row is flown again."])
        (tmp / REPORT_NAME).write_text("\n".join(md) + "\n")
    return Path(cfg.out_dir) / REPORT_NAME
