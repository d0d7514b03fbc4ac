"""The ablation's figure, ``ablation.png``: success from the course start and training return vs env steps,
mean over seeds with a min-max band, per start scheme."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from .runs import LABELS
from .table import read_ablation


def band(xs: Sequence[np.ndarray], ys: Sequence[np.ndarray], n_grid: int | None = None
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """(grid, mean, min, max) of the series interpolated onto the step range all of them cover;
    the grid is the union of their x values there (or ``n_grid`` even points). None if there is no range."""
    have = [(np.asarray(x, float), np.asarray(y, float)) for x, y in zip(xs, ys) if len(x)]
    if not have:
        return None
    lo, hi = max(x[0] for x, _ in have), min(x[-1] for x, _ in have)
    if hi < lo:
        return None
    if n_grid is not None and hi > lo:
        grid = np.linspace(lo, hi, n_grid)
    else:
        grid = np.unique(np.concatenate([x[(x >= lo) & (x <= hi)] for x, _ in have]))
    stack = np.stack([np.interp(grid, x, y) for x, y in have])
    return grid, stack.mean(axis=0), stack.min(axis=0), stack.max(axis=0)


def plot_ablation(out_dir: str | Path, out_png: str | Path | None = None) -> Path:
    """Success from the start vs env steps (mean over seeds, min-max band) and the training return
    (rolling mean per run, then the same band) per scheme; written atomically (default out_dir/ablation.png)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ...eval.learning_curves import default_window, rolling_mean
    from ...eval.trajectory_plots import save_figure

    data = read_ablation(out_dir)
    if not data:
        raise ValueError(f"{out_dir}: no ablation run has an evaluation yet")
    out_png = Path(out_png) if out_png is not None else Path(out_dir) / "ablation.png"
    fig, (ax_s, ax_r) = plt.subplots(1, 2, figsize=(12, 4.2))
    colors = {"D": "tab:gray", "RSP": "tab:blue", "CSS": "tab:red"}
    for scheme, rs in data.items():
        c, label = colors[scheme], f"{LABELS[scheme]} ({len(rs)} seed{'s' if len(rs) != 1 else ''})"
        for r in rs:
            ax_s.plot(r.global_step, r.success, color=c, alpha=0.25, lw=0.8)
        b = band([r.global_step for r in rs], [r.success for r in rs])
        if b is not None:
            x, m, lo, hi = b
            ax_s.fill_between(x, lo, hi, color=c, alpha=0.15, lw=0)
            ax_s.plot(x, m, color=c, lw=2.0, marker="o", ms=3, label=label)
        tr = [r for r in rs if len(r.train_step) >= 2]
        if tr:
            w = default_window(min(len(r.train_step) for r in tr))
            b = band([r.train_step for r in tr], [rolling_mean(r.train_return, w) for r in tr], n_grid=200)
            if b is not None:
                x, m, lo, hi = b
                ax_r.fill_between(x, lo, hi, color=c, alpha=0.15, lw=0)
                ax_r.plot(x, m, color=c, lw=2.0, label=label)
    ax_s.set_ylim(-0.05, 1.05)
    ax_s.set_title("success from the course start (mean over seeds, min-max band)", fontsize=10)
    ax_r.set_title("training episode return (own starts: not comparable across schemes)", fontsize=10)
    for ax in (ax_s, ax_r):
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
        else:
            ax.text(0.5, 0.5, "no training episodes logged yet", ha="center", va="center", transform=ax.transAxes)
    fig.tight_layout()
    return save_figure(fig, out_png)
