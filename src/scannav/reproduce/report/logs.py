"""The logged parts of REPORT.md: learning curves, success from the start over training, the training table.

Each shipped run keeps its logs in ``reports/logs/<name>/``:

- ``episodes.csv``: training episodes (RSP/CSS starts), read with
  :func:`scannav.eval.learning_curves.read_run`;
- ``evals.csv``: success from the course start per checkpoint (``scannav watch``),
  read with :func:`scannav.eval.watch.read_evals`;
- ``progress.csv``: ``update, global_step, train_wall_s, steps_per_s``, the
  cumulative training wall-clock (seconds) per update;
- ``summary.json``: steps, updates, wall-clock, machine, notes of the run.

A missing or unreadable log is reported in the text ("no evals.csv ...")
rather than failing the report: the policies are the deliverable, the logs
explain them.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

PROGRESS_COLUMNS = ("update", "global_step", "train_wall_s", "steps_per_s")


@dataclass
class RunLogs:
    """What the logs folder of one shipped run holds (None / empty where a file is missing)."""

    name: str
    """Run (= shipped policy) name."""
    folder: Path
    """``<logs>/<name>``."""
    has_episodes: bool
    """Whether ``episodes.csv`` exists (read later by the learning-curve plot)."""
    evals: list[dict[str, Any]]
    """evals.csv rows sorted by global_step ([] if none)."""
    progress_step: np.ndarray
    """(U,) env steps at each logged update (empty if no progress.csv)."""
    progress_wall_s: np.ndarray
    """(U,) cumulative training wall-clock at those updates, seconds."""
    summary: dict[str, Any] | None
    """summary.json, or None."""
    problems: list[str] = field(default_factory=list)
    """Human-readable notes on missing or unreadable files."""


def read_progress(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(global_step, train_wall_s) of a progress.csv, sorted by step; ValueError naming the file on a problem."""
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in ("global_step", "train_wall_s") if c not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(f"{path}: missing column(s) {missing} (header {reader.fieldnames})")
        rows = []
        for r in reader:
            try:
                rows.append((float(r["global_step"]), float(r["train_wall_s"])))
            except (TypeError, ValueError):
                continue  # a torn last line of a killed trainer
    a = np.array(sorted(rows), dtype=np.float64).reshape(-1, 2)
    return a[:, 0], a[:, 1]


def read_logs(logs_dir: Path, name: str) -> RunLogs:
    """Read ``<logs_dir>/<name>``; never raises for a missing or bad file (see ``problems``)."""
    from ...eval.watch import read_evals

    folder = Path(logs_dir) / name
    logs = RunLogs(name, folder, (folder / "episodes.csv").is_file(), [], np.empty(0), np.empty(0), None)
    if not folder.is_dir():
        logs.problems.append(f"no training logs for {name} ({folder} does not exist)")
        return logs
    if not logs.has_episodes:
        logs.problems.append(f"no episodes.csv in {folder}")
    logs.evals = sorted(read_evals(folder), key=lambda r: r["global_step"])
    if not logs.evals:
        logs.problems.append(f"no evals.csv rows in {folder} (success from the start was not watched)")
    if (folder / "progress.csv").is_file():
        try:
            logs.progress_step, logs.progress_wall_s = read_progress(folder / "progress.csv")
        except ValueError as e:
            logs.problems.append(str(e))
    else:
        logs.problems.append(f"no progress.csv in {folder} (no wall-clock axis)")
    if (folder / "summary.json").is_file():
        try:
            logs.summary = json.loads((folder / "summary.json").read_text())
        except json.JSONDecodeError as e:
            logs.problems.append(f"{folder / 'summary.json'}: invalid JSON ({e})")
    else:
        logs.problems.append(f"no summary.json in {folder}")
    return logs


def wall_clock_at(logs: RunLogs, global_step: float) -> float | None:
    """Training wall-clock (s) when the run reached ``global_step``, interpolated in progress.csv
    (from 0 s at step 0); None if progress.csv does not reach that step."""
    if not len(logs.progress_step) or global_step > logs.progress_step[-1]:
        return None
    return float(np.interp(global_step, np.r_[0.0, logs.progress_step], np.r_[0.0, logs.progress_wall_s]))


def first_reaching(logs: RunLogs, threshold: float) -> dict[str, Any] | None:
    """The first evals.csv row (by env step) with success from the start >= ``threshold``; None if none."""
    return next((r for r in logs.evals if r["success_rate"] >= threshold), None)


def format_duration(seconds: float | None) -> str:
    """"2 h 05 min", "3.4 min", "12 s" or "-"."""
    if seconds is None:
        return "-"
    if seconds >= 3600:
        h, m = divmod(int(round(seconds / 60)), 60)
        return f"{h} h {m:02d} min"
    if seconds >= 60:
        return f"{seconds / 60:.1f} min"
    return f"{seconds:.0f} s"


def time_to_target_markdown(runs: Sequence[RunLogs], thresholds: dict[str, float]) -> str:
    """Per run with a threshold: the first checkpoint whose success from the start reaches it."""
    lines = ["| Run | Threshold | Env steps | Training wall-clock | Checkpoint success | Evaluated checkpoints |",
             "|---|---|---|---|---|---|"]
    for logs in runs:
        th = thresholds.get(logs.name)
        if th is None:
            continue
        if not logs.evals:
            lines.append(f"| {logs.name} | {100 * th:.0f}% | no evals.csv | - | - | 0 |")
            continue
        hit = first_reaching(logs, th)
        if hit is None:
            best = max(r["success_rate"] for r in logs.evals)
            lines.append(f"| {logs.name} | {100 * th:.0f}% | not reached | not reached | best {100 * best:.0f}% "
                         f"| {len(logs.evals)} |")
            continue
        step = hit["global_step"]
        wall = wall_clock_at(logs, step)
        lines.append(f"| {logs.name} | {100 * th:.0f}% | {step:,.0f} | "
                     f"{format_duration(wall) if wall is not None else 'not in progress.csv'} | "
                     f"{100 * hit['success_rate']:.0f}% ({hit['episodes']:.0f} episodes) | {len(logs.evals)} |")
    return "\n".join(lines) + "\n"


def plot_success_from_start(runs: Sequence[RunLogs], thresholds: dict[str, float], out_png: Path,
                            small: bool = False) -> Path | None:
    """Success from the start per checkpoint vs env steps and vs training wall-clock (hours); None if no run
    has evals.csv rows."""
    have = [r for r in runs if r.evals]
    if not have:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ...eval.trajectory_plots import save_figure

    fig, (ax_s, ax_t) = plt.subplots(1, 2, figsize=(8, 3) if small else (12, 4))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, logs in enumerate(have):
        c = colors[k % len(colors)]
        step = np.array([r["global_step"] for r in logs.evals])
        succ = np.array([r["success_rate"] for r in logs.evals])
        ax_s.plot(step, succ, "o-", color=c, ms=3, label=logs.name)
        wall = [wall_clock_at(logs, s) for s in step]
        keep = [i for i, w in enumerate(wall) if w is not None]
        if keep:
            ax_t.plot([wall[i] / 3600 for i in keep], succ[keep], "o-", color=c, ms=3, label=logs.name)
        th = thresholds.get(logs.name)
        if th is not None:
            for ax in (ax_s, ax_t):
                ax.axhline(th, color=c, ls="--", lw=0.8, alpha=0.7)
    for ax, xlabel in ((ax_s, "env steps"), (ax_t, "training wall-clock [h]")):
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("success from the start")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    ax_s.set_title("success from the start per checkpoint", fontsize=10)
    ax_t.set_title("vs training wall-clock (dashed: target)", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, out_png, dpi=80 if small else 120)


def _machine(m: Any) -> str:
    if isinstance(m, dict):
        return "; ".join(f"{k}: {v}" for k, v in m.items())
    return "-" if m in (None, "") else str(m)


def _cell(x: Any) -> str:
    # Markdown table cells cannot hold a "|" or a newline.
    return str(x).replace("|", "/").replace("\n", " ")


def training_markdown(runs: Sequence[RunLogs], counters: dict[str, dict[str, int]]) -> str:
    """One row per run from summary.json, next to the shipped checkpoint's own step counter."""
    head = ["Run", "Course", "Observation", "Starts", "Env steps", "Updates", "Wall-clock", "Mean steps/s",
            "Machine", "Shipped checkpoint step", "Notes"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for logs in runs:
        s = logs.summary or {}
        shipped = counters.get(logs.name, {}).get("global_step")

        def num(key: str, fmt: str = "{:,.0f}") -> str:
            v = s.get(key)
            return fmt.format(v) if isinstance(v, (int, float)) else "-"

        wall = s.get("train_wall_s")
        row = [logs.name, s.get("course", "-"), s.get("obs_mode", "-"), s.get("start_mode", "-"), num("global_step"),
               num("updates"), format_duration(wall) if isinstance(wall, (int, float)) else "-",
               num("mean_steps_per_s", "{:,.1f}"), _machine(s.get("machine")),
               f"{shipped:,}" if shipped is not None else "-", s.get("notes") or ("no summary.json"
                                                                                  if logs.summary is None else "-")]
        lines.append("| " + " | ".join(_cell(c) for c in row) + " |")
    return "\n".join(lines) + "\n"
