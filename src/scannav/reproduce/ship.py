"""Ship a trained run with the package: ``scannav ship RUN --as NAME`` (issue 7).

Writes, all or nothing:

* ``<policies>/<NAME>.pt`` - the checkpoint's policy and value networks (with
  their normalisation), train/env config and counters; the optimiser, RNG
  and env state are dropped (they are what makes a training checkpoint
  14 MB, and only resuming the run needs them). The value network stays so
  that ``scannav ros node --learn`` can keep training after deployment.
* ``<policies>/<NAME>.onnx`` - the same policy through ``scannav export``
  (onnxruntime parity checked before writing).
* ``<logs>/<NAME>/`` - config.json, episodes.csv, evals.csv (if the run was
  watched), progress.csv (cumulative training wall-clock per update, from
  the TensorBoard scalars ``charts/rollout_s`` + ``charts/update_s``, which
  are measured inside the trainer and so exclude the gaps between resumed
  sessions) and summary.json (steps, updates, wall-clock, steps/s, machine).

Every file is written to a temp name and renamed, and the size limit (10 MB
per policy file) is checked before anything is renamed into place.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .. import runs
from ..benchinfo import cpu_model

MAX_POLICY_BYTES = 10 * 1024 * 1024
"""Issue 7: each shipped policy file is at most 10 MB."""
LOG_FILES = ("config.json", "episodes.csv", "evals.csv")


@dataclass(frozen=True)
class ShipResult:
    """What ``ship_run`` wrote."""

    pt_path: Path
    onnx_path: Path
    logs_dir: Path
    summary: dict[str, Any]


def strip_checkpoint(data: dict[str, Any], source: str) -> dict[str, Any]:
    """A checkpoint payload without optimiser, RNG, rollout and env state (still a valid checkpoint)."""
    return {"train_config": data["train_config"], "run_config": data["run_config"], "model": data["model"],
            "optimizer": {}, "kl_beta": data["kl_beta"], "counters": data["counters"], "rng": {},
            "rollout": {}, "extra": {"shipped_from": source}}


def progress_rows(run_dir: Path) -> list[dict[str, float]]:
    """Per-update cumulative training wall-clock from the run's TensorBoard events ([] if none)."""
    tb = run_dir / "tb"
    if not tb.is_dir():
        return []
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    scalars: dict[str, dict[int, float]] = {"charts/rollout_s": {}, "charts/update_s": {}, "charts/steps_per_s": {},
                                            "charts/update": {}}
    for ev_file in sorted(tb.glob("events.out.tfevents.*")):
        acc = EventAccumulator(str(ev_file), size_guidance={"scalars": 0})
        acc.Reload()
        tags = set(acc.Tags().get("scalars", []))
        for tag in scalars:
            if tag in tags:
                for e in acc.Scalars(tag):
                    scalars[tag][int(e.step)] = float(e.value)  # later files win (resume purges)
    rows, wall = [], 0.0
    for step in sorted(scalars["charts/rollout_s"]):
        wall += scalars["charts/rollout_s"][step] + scalars["charts/update_s"].get(step, 0.0)
        rows.append({"update": int(scalars["charts/update"].get(step, len(rows) + 1)), "global_step": step,
                     "train_wall_s": round(wall, 3), "steps_per_s": round(scalars["charts/steps_per_s"].get(step, 0.0), 2)})
    return rows


def _copy_csv_until(src: Path, dst: Path, max_step: int) -> None:
    """Copy a run CSV with a ``global_step`` column, keeping the rows at or before ``max_step``."""
    with open(src, newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None or "global_step" not in header:
            raise ValueError(f"{src}: no global_step column in the header {header}")
        col = header.index("global_step")
        rows = [r for r in reader if r and int(float(r[col])) <= max_step]
    with open(dst, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)


def _write_csv(path: Path, rows: list[dict[str, Any]], columns: tuple[str, ...]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)


def ship_run(run_dir: str | Path, name: str, policies_dir: str | Path, logs_dir: str | Path,
             checkpoint: str | Path | None = None, machine: str | None = None, notes: str = "") -> ShipResult:
    """Ship ``run_dir``'s newest (or the given) checkpoint as policy ``name`` (see module doc)."""
    from ..agent.export import export_policy_onnx

    run_dir = Path(run_dir)
    if not name or not name.replace("-", "").replace("_", "").isalnum():
        raise ValueError(f"policy name must be letters, digits, '-' or '_', got {name!r}")
    if not (run_dir / "config.json").is_file():
        raise ValueError(f"{run_dir} is not a run folder (no config.json)")
    ckpt = Path(checkpoint) if checkpoint is not None else runs.latest_checkpoint(run_dir)
    data = runs.load_checkpoint(ckpt)
    policies_dir, logs_dir = Path(policies_dir), Path(logs_dir)
    policies_dir.mkdir(parents=True, exist_ok=True)
    logs_dir.mkdir(parents=True, exist_ok=True)
    pt_final, onnx_final, logs_final = policies_dir / f"{name}.pt", policies_dir / f"{name}.onnx", logs_dir / name
    with tempfile.TemporaryDirectory(dir=policies_dir, prefix=".ship-") as tmp_p, \
            tempfile.TemporaryDirectory(dir=logs_dir, prefix=".ship-") as tmp_l:
        pt_tmp, onnx_tmp = Path(tmp_p) / pt_final.name, Path(tmp_p) / onnx_final.name
        runs.save_checkpoint(pt_tmp, strip_checkpoint(data, f"{run_dir.name}/{ckpt.name}"))
        export_policy_onnx(pt_tmp, onnx_tmp)
        for p in (pt_tmp, onnx_tmp):
            if p.stat().st_size > MAX_POLICY_BYTES:
                raise ValueError(f"{p.name} is {p.stat().st_size / 2**20:.1f} MB, over the 10 MB limit")
        logs_tmp = Path(tmp_l) / name
        logs_tmp.mkdir()
        steps = int(data["counters"]["global_step"])
        for f in LOG_FILES:
            if (run_dir / f).is_file():
                if f.endswith(".csv"):
                    # The run may have trained on after this checkpoint: keep only the history of these weights.
                    _copy_csv_until(run_dir / f, logs_tmp / f, steps)
                else:
                    shutil.copy2(run_dir / f, logs_tmp / f)
        prog = [r for r in progress_rows(run_dir) if r["global_step"] <= steps]
        _write_csv(logs_tmp / "progress.csv", prog, ("update", "global_step", "train_wall_s", "steps_per_s"))
        cfg = json.loads((run_dir / "config.json").read_text())
        env = cfg.get("env", {})
        wall = prog[-1]["train_wall_s"] if prog else None
        summary = {"name": name, "run": run_dir.name, "checkpoint": ckpt.name, "course": cfg.get("course"),
                   "obs_mode": env.get("obs_mode"), "start_mode": env.get("start", {}).get("mode"),
                   "num_envs": cfg.get("num_envs"), "global_step": steps,
                   "updates": int(data["counters"]["update"]), "train_wall_s": wall,
                   "mean_steps_per_s": round(steps / wall, 1) if wall else None,
                   "machine": machine or f"{cpu_model()}, {os.cpu_count()} CPU cores, no GPU", "notes": notes,
                   "pt_bytes": pt_tmp.stat().st_size, "onnx_bytes": onnx_tmp.stat().st_size}
        (logs_tmp / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        # Everything exists and is within limits: move into place.
        pt_tmp.replace(pt_final)
        onnx_tmp.replace(onnx_final)
        if logs_final.exists():
            shutil.rmtree(logs_final)
        logs_tmp.rename(logs_final)
    return ShipResult(pt_final, onnx_final, logs_final, summary)


def read_summary(logs_dir: str | Path, name: str) -> dict[str, Any]:
    """``<logs_dir>/<name>/summary.json`` as a dict."""
    p = Path(logs_dir) / name / "summary.json"
    if not p.is_file():
        raise FileNotFoundError(f"no training summary {p}")
    return json.loads(p.read_text())


__all__ = ["MAX_POLICY_BYTES", "ShipResult", "ship_run", "strip_checkpoint", "progress_rows", "read_summary"]
