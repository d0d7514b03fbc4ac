"""Learning curves over training (paper §5.1, Figures 17-18) from ``runs/<name>/episodes.csv``.

One panel per metric: the total episode reward, each reward term (collision,
area, goal, motivation), the success rate and the episode length, against the
global env step at which each episode ended. Each run is drawn raw (faint) and
smoothed (a trailing rolling mean over ``window`` episodes). With several runs
(seeds), their smoothed curves are also interpolated onto a common step grid
over the range they share and drawn as mean ± std.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .trajectory_plots import save_figure  # noqa: E402

REQUIRED_COLUMNS = ("global_step", "return", "length", "success")


@dataclass
class RunCurves:
    """The per-episode series of one run, in the order the episodes ended."""

    name: str
    """Label (run folder name)."""
    global_step: np.ndarray
    """(E,) env steps (summed over envs) when each episode ended."""
    metrics: dict[str, np.ndarray]
    """Metric name → (E,) values: "return", "reward_<term>", "success", "length"."""

    @property
    def terms(self) -> list[str]:
        """Reward term names, in file order."""
        return [k[len("reward_"):] for k in self.metrics if k.startswith("reward_")]


def read_episodes_csv(path: str | Path, name: str | None = None) -> RunCurves:
    """Read an ``episodes.csv`` written by :class:`scannav.runs.EpisodeLog` (ValueError naming the file on a problem)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such episodes file")
    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        rows = [r for r in reader if r]
    if header is None:
        raise ValueError(f"{path}: empty file (no header)")
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if missing:
        raise ValueError(f"{path}: missing column(s) {missing} (header {header})")
    if not rows:
        raise ValueError(f"{path}: no episodes logged yet")
    col = {c: i for i, c in enumerate(header)}
    numeric = ["global_step", "return"] + [c for c in header if c.startswith("reward_")] + ["success", "length"]
    data: dict[str, np.ndarray] = {}
    for c in numeric:
        try:
            data[c] = np.array([float(r[col[c]]) for r in rows])
        except (ValueError, IndexError) as e:
            raise ValueError(f"{path}: column {c!r} has a non-numeric or missing value ({e})") from None
    order = np.argsort(data["global_step"], kind="stable")
    step = data.pop("global_step")[order]
    return RunCurves(name or path.parent.name, step, {k: v[order] for k, v in data.items()})


def read_run(run_dir: str | Path) -> RunCurves:
    """The curves of a run folder (its ``episodes.csv``)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ValueError(f"no such run folder: {run_dir}")
    return read_episodes_csv(run_dir / "episodes.csv", run_dir.name)


def rolling_mean(x: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over the last ``window`` values (fewer at the start), same length as ``x``."""
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    x = np.asarray(x, dtype=np.float64)
    c = np.concatenate([[0.0], np.cumsum(x)])
    i = np.arange(1, len(x) + 1)
    lo = np.maximum(i - window, 0)
    return (c[i] - c[lo]) / (i - lo)


def default_window(n_episodes: int) -> int:
    """About 5% of the episodes, between 1 and 100."""
    return int(np.clip(n_episodes // 20, 1, 100))


def panels_for(runs: Sequence[RunCurves]) -> list[tuple[str, str]]:
    """(metric key, title) of every panel: total reward, each term, success rate, episode length."""
    terms = list(dict.fromkeys(t for r in runs for t in r.terms))
    return ([("return", "total reward (episode return)")] + [(f"reward_{t}", f"{t} reward") for t in terms]
            + [("success", "success rate"), ("length", "episode length [steps]")])


def shared_band(runs: Sequence[RunCurves], key: str, window: int, n_grid: int = 200
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(x grid, mean, std) of the runs' smoothed ``key`` over the step range all of them cover; None if none."""
    have = [r for r in runs if key in r.metrics and len(r.global_step) >= 2]
    if len(have) < 2:
        return None
    lo = max(r.global_step[0] for r in have)
    hi = min(r.global_step[-1] for r in have)
    if not hi > lo:
        return None
    grid = np.linspace(lo, hi, n_grid)
    ys = np.stack([np.interp(grid, r.global_step, rolling_mean(r.metrics[key], window)) for r in have])
    return grid, ys.mean(axis=0), ys.std(axis=0)


def learning_curves_figure(runs: Sequence[RunCurves], window: int | None = None):
    """The figure and its {metric key: axis}; each axis holds 2 lines per run (+ mean line and band for >1 run)."""
    if not runs:
        raise ValueError("learning_curves_figure: no runs")
    panels = panels_for(runs)
    ncol = 3
    nrow = -(-len(panels) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5 * ncol, 3.2 * nrow), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    out = {}
    for ax, (key, title) in zip(axes.ravel(), panels):
        w = window
        for k, r in enumerate(runs):
            if key not in r.metrics:
                continue
            wk = w or default_window(len(r.global_step))
            c = colors[k % len(colors)]
            ax.plot(r.global_step, r.metrics[key], color=c, alpha=0.2, lw=0.7)
            ax.plot(r.global_step, rolling_mean(r.metrics[key], wk), color=c, lw=1.6, label=f"{r.name}")
        band = shared_band(runs, key, w or default_window(min(len(r.global_step) for r in runs)))
        if band is not None:
            x, m, s = band
            ax.fill_between(x, m - s, m + s, color="k", alpha=0.15, lw=0)
            ax.plot(x, m, color="k", lw=2.0, label=f"mean ± std ({len(runs)} runs)")
        if key == "success":
            ax.set_ylim(-0.05, 1.05)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
        out[key] = ax
    for ax in axes.ravel()[len(panels):]:
        ax.axis("off")
    next(iter(out.values())).legend(fontsize=7)
    fig.tight_layout()
    return fig, out


def plot_learning_curves(runs: Sequence[RunCurves], out_png: str | Path, window: int | None = None) -> Path:
    """Write the learning-curve PNG atomically."""
    fig, _ = learning_curves_figure(runs, window)
    return save_figure(fig, out_png)
