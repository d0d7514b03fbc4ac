"""The ablation's numbers: its run folders read back, the per-scheme summary and table (``ablation.md``,
``summary.json``); see :mod:`scannav.reproduce.ablation.runs` for what the runs are."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from .runs import DONE_JSON, LABELS, RUN_RE, SCHEMES


@dataclass
class AblationRun:
    """The evaluation series (and training returns) of one run folder."""

    name: str
    """Folder name, e.g. "CSS-s0"."""
    scheme: str
    """"D", "RSP" or "CSS"."""
    seed: int
    """The run's seed."""
    finished: bool
    """Whether done.json exists."""
    global_step: np.ndarray
    """(K,) env steps at each evaluation, increasing (0 first)."""
    success: np.ndarray
    """(K,) success rate from the course start at each evaluation."""
    evals: list[dict[str, float]] = field(default_factory=list)
    """The raw evals.csv rows (all columns of scannav.eval.watch.COLUMNS)."""
    train_step: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """(E,) env steps at which training episodes ended (from episodes.csv)."""
    train_return: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """(E,) returns of the training episodes (RSP/CSS starts: not comparable across schemes)."""


def read_ablation(out_dir: str | Path) -> dict[str, list[AblationRun]]:
    """Every run folder of ``out_dir`` with at least one evaluation, grouped by scheme (in SCHEMES order),
    runs sorted by seed. ValueError if ``out_dir`` does not exist."""
    from ...eval.learning_curves import read_episodes_csv
    from ...eval.watch import read_evals

    out = Path(out_dir)
    if not out.is_dir():
        raise ValueError(f"no such ablation folder: {out}")
    found: dict[str, list[AblationRun]] = {}
    for d in sorted(out.iterdir()):
        m = RUN_RE.match(d.name)
        if not d.is_dir() or m is None:
            continue
        rows = sorted(read_evals(d), key=lambda r: r["global_step"])
        if not rows:
            continue
        run = AblationRun(d.name, m.group(1), int(m.group(2)), (d / DONE_JSON).is_file(),
                          np.array([r["global_step"] for r in rows]), np.array([r["success_rate"] for r in rows]),
                          rows)
        try:
            curves = read_episodes_csv(d / "episodes.csv", d.name)
            run.train_step, run.train_return = curves.global_step, curves.metrics["return"]
        except ValueError:
            pass  # no training episode has ended yet
        found.setdefault(run.scheme, []).append(run)
    return {s: sorted(found[s], key=lambda r: r.seed) for s in SCHEMES if s in found}


def normalized_auc(steps: np.ndarray, values: np.ndarray) -> float:
    """Trapezoidal area under ``values`` over [steps[0], steps[-1]] divided by that span: the mean
    success over training (1.0 = perfect from the first step). A single point gives its value."""
    x, y = np.asarray(steps, dtype=np.float64), np.asarray(values, dtype=np.float64)
    if len(x) == 0:
        raise ValueError("normalized_auc: no points")
    span = x[-1] - x[0]
    if len(x) == 1 or span <= 0:
        return float(y[-1])
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(x)) / span)


def steps_to_reach(steps: np.ndarray, values: np.ndarray, threshold: float = 0.9) -> int | None:
    """The first evaluated step with ``values >= threshold`` (None if never)."""
    hit = np.flatnonzero(np.asarray(values) >= threshold - 1e-12)
    return int(steps[hit[0]]) if len(hit) else None


def ablation_summary(out_dir: str | Path | Mapping[str, Sequence[AblationRun]],
                     threshold: float = 0.9) -> dict[str, dict[str, Any]]:
    """Per scheme: runs, seeds, finished runs, mean/min/max final success from start, mean area under the
    success curve (:func:`normalized_auc`), per-seed steps to first reach >= ``threshold`` (None: never),
    and the mean of those steps over the seeds that reached it. Accepts a folder or read_ablation's dict."""
    data = read_ablation(out_dir) if isinstance(out_dir, (str, Path)) else out_dir
    out: dict[str, dict[str, Any]] = {}
    for scheme, rs in data.items():
        if not rs:
            continue
        final = [float(r.success[-1]) for r in rs]
        auc = [normalized_auc(r.global_step, r.success) for r in rs]
        reach = [steps_to_reach(r.global_step, r.success, threshold) for r in rs]
        got = [s for s in reach if s is not None]
        out[scheme] = {
            "label": LABELS[scheme], "runs": len(rs), "finished": sum(r.finished for r in rs),
            "seeds": [r.seed for r in rs], "final_step": [int(r.global_step[-1]) for r in rs],
            "final_success_mean": float(np.mean(final)), "final_success_min": float(np.min(final)),
            "final_success_max": float(np.max(final)), "final_success_per_seed": final,
            "auc_success_mean": float(np.mean(auc)), "auc_success_per_seed": auc,
            "threshold": threshold, "steps_to_threshold_per_seed": reach,
            "steps_to_threshold_mean": float(np.mean(got)) if got else None,
            "reached_threshold": len(got),
        }
    return out


def ablation_markdown(summary: Mapping[str, Mapping[str, Any]]) -> str:
    """A markdown table of :func:`ablation_summary`, one row per scheme."""
    if not summary:
        return "No ablation runs with evaluations yet.\n"
    thr = next(iter(summary.values()))["threshold"]
    head = ["Start scheme", "Runs (finished)", "Final success from start, mean [min-max]",
            "Mean success over training (AUC)", f"Steps to >= {100 * thr:.0f}% per seed",
            f"Mean steps to >= {100 * thr:.0f}% (seeds that got there)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in summary.values():
        reach = ", ".join("never" if v is None else f"{v:,}" for v in s["steps_to_threshold_per_seed"])
        mean = "-" if s["steps_to_threshold_mean"] is None else \
            f"{s['steps_to_threshold_mean']:,.0f} ({s['reached_threshold']}/{s['runs']})"
        lines.append("| " + " | ".join([
            s["label"], f"{s['runs']} ({s['finished']})",
            f"{100 * s['final_success_mean']:.0f}% [{100 * s['final_success_min']:.0f}-"
            f"{100 * s['final_success_max']:.0f}%]",
            f"{100 * s['auc_success_mean']:.0f}%", reach, mean]) + " |")
    return "\n".join(lines) + "\n"
