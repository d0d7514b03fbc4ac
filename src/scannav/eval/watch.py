"""Success from the course start while a run trains: ``scannav watch RUN``.

Training episodes start from RSP/CSS draws (paper §3.1), so their success rate
is not the paper's metric (Table 1: "starting from the beginning of the
environment"). A watcher process evaluates each new checkpoint of a run from
the start distribution D and appends one row per checkpoint to
``<run>/evals.csv``; the report reads it for the time-to-90% figure and the
success-from-start learning curve.

The watcher uses validation seeds (default 10,000 + k), disjoint from the
report's evaluation seeds (0..99), so choosing a checkpoint by its watcher
score does not select on the test episodes. Checkpoints are pruned by the
trainer while the watcher runs; one that disappears before it is read is
skipped. Rows are appended and flushed one at a time, so an interrupted
watcher leaves a valid CSV.
"""

from __future__ import annotations

import csv
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

from .. import runs

KEPT_DIR = "kept"
"""Folder under the run where :attr:`WatchConfig.keep_above` keeps checkpoints."""
EVALS_CSV = "evals.csv"
COLUMNS = ("update", "global_step", "episodes", "seed", "success_rate", "crash_rate", "collision_rate",
           "timeout_rate", "mean_return", "mean_steps", "checkpoint", "unix_time")


@dataclass(frozen=True)
class WatchConfig:
    """How the watcher samples checkpoints."""

    episodes: int = 20
    """Episodes from the course start per evaluated checkpoint."""
    seed: int = 10_000
    """Episode k is reset with seed ``seed + k`` (disjoint from the report's 0..99)."""
    every_s: float = 120.0
    """Seconds between looks for a new checkpoint."""
    keep_above: float | None = None
    """Keep every checkpoint whose success from the start is at least this, in ``<run>/kept/``, out of
    the trainer's rotation (it keeps only its newest few), so that a good one can still be shipped
    (None: keep none). The success moves a lot between neighbouring checkpoints (reports/notes.md)."""

    procgen_difficulty: float = 0.5
    """Difficulty of the validation courses a procgen run is evaluated on (one episode per course)."""

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ValueError(f"WatchConfig.episodes must be >= 1, got {self.episodes}")
        if self.every_s < 0:
            raise ValueError(f"WatchConfig.every_s must be >= 0, got {self.every_s}")
        if not 0.0 <= self.procgen_difficulty <= 1.0:
            raise ValueError(f"WatchConfig.procgen_difficulty must be in [0, 1], got {self.procgen_difficulty}")
        if self.keep_above is not None and not 0.0 <= self.keep_above <= 1.0:
            raise ValueError(f"WatchConfig.keep_above must be in [0, 1] or None, got {self.keep_above}")


def read_evals(run_dir: str | Path) -> list[dict[str, float]]:
    """Rows of ``<run_dir>/evals.csv`` as floats (checkpoint as str); [] if there is none."""
    path = Path(run_dir) / EVALS_CSV
    if not path.is_file():
        return []
    out = []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            try:
                out.append({k: (v if k == "checkpoint" else float(v)) for k, v in row.items()})
            except (TypeError, ValueError):
                continue  # a torn last line of a killed watcher
    return out


def _evaluated_updates(run_dir: Path) -> set[int]:
    return {int(r["update"]) for r in read_evals(run_dir)}


def evaluate_checkpoint(ckpt: Path, cfg: WatchConfig) -> dict[str, object]:
    """One evals.csv row for checkpoint ``ckpt`` (raises CheckpointError if it cannot be read)."""
    from ..agent.inference import load_policy
    from ..env.scan_env import ScanNavEnv
    from .evaluate import evaluate, policy_env_config

    policy = load_policy(ckpt)
    course = (policy.run_config or {}).get("course") or "static"
    if course == "procgen":
        result = evaluate_on_generated(policy, cfg.episodes, cfg.procgen_difficulty, cfg.seed)
    else:
        env = ScanNavEnv(course, config=policy_env_config(policy, None, None))
        try:
            result, _ = evaluate(env, policy.policy_fn(), cfg.episodes, seed=cfg.seed, controller=policy.name)
        finally:
            env.close()
    return {"update": policy.counters.get("update", -1), "global_step": policy.counters.get("global_step", -1),
            "episodes": cfg.episodes, "seed": cfg.seed, "success_rate": result.success_rate,
            "crash_rate": result.crash_rate, "collision_rate": result.collision_rate,
            "timeout_rate": result.timeout_rate, "mean_return": result.mean_return,
            "mean_steps": result.mean_steps, "checkpoint": ckpt.name, "unix_time": round(time.time(), 1)}


def evaluate_on_generated(policy, episodes: int, difficulty: float, seed: int = 0):
    """Success from the start on ``episodes`` validation courses, one episode each (an EvalResult).

    Course k is ``generate_course(VALIDATION_SEED_BASE + k, difficulty)``: disjoint from every training
    stream and from the test courses of the report, so choosing a checkpoint on it leaves the test
    figures unbiased. Episode k is reset with seed ``seed + k``.
    """
    from ..env.procgen_env import VALIDATION_SEED_BASE
    from ..env.scan_env import ScanNavEnv
    from ..world.procgen import generate_course
    from .episodes import fly_episode
    from .evaluate import policy_env_config, summarize

    fn, records = policy.policy_fn(), []
    for k in range(episodes):
        env = ScanNavEnv(generate_course(VALIDATION_SEED_BASE + k, difficulty),
                         config=policy_env_config(policy, None, None))
        records.append(fly_episode(env, fn, seed=seed + k))
        env.close()
    return summarize(f"procgen-validation-d{difficulty:g}", policy.name, records, seed)


def append_row(run_dir: Path, row: dict[str, object]) -> None:
    """Append ``row`` to evals.csv (header on a new file), flushed to disk."""
    path = run_dir / EVALS_CSV
    new = not path.is_file() or path.stat().st_size == 0
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS, lineterminator="\n")
        if new:
            w.writeheader()
        w.writerow(row)
        f.flush()
        os.fsync(f.fileno())


def watch_once(run_dir: str | Path, cfg: WatchConfig) -> dict[str, object] | None:
    """Evaluate the newest checkpoint if it has no row yet; returns the row (None: nothing new)."""
    run_dir = Path(run_dir)
    if not (run_dir / "config.json").is_file():
        raise ValueError(f"{run_dir} is not a run folder (no config.json)")
    done = _evaluated_updates(run_dir)
    for ckpt in reversed(runs.list_checkpoints(run_dir)):
        update = int(ckpt.stem.split("_")[-1])
        if update in done:
            return None
        kept = run_dir / KEPT_DIR
        tmp = kept / f".tmp-{ckpt.name}"
        try:
            if cfg.keep_above is None:
                row = evaluate_checkpoint(ckpt, cfg)
            else:
                # Evaluate a private copy: the trainer may prune the original meanwhile, and the copy
                # is what gets kept (renamed into place only when it scored, so never half-written).
                kept.mkdir(exist_ok=True)
                shutil.copyfile(ckpt, tmp)
                row = {**evaluate_checkpoint(tmp, cfg), "checkpoint": ckpt.name}
        except (runs.CheckpointError, FileNotFoundError):
            tmp.unlink(missing_ok=True)
            continue  # pruned by the trainer while we read it: try the next newest
        try:
            if cfg.keep_above is not None and float(row["success_rate"]) >= cfg.keep_above:
                os.replace(tmp, kept / ckpt.name)
        finally:
            tmp.unlink(missing_ok=True)
        append_row(run_dir, row)
        return row
    return None


def watch(run_dir: str | Path, cfg: WatchConfig, until_step: int | None = None, log=print) -> None:
    """Evaluate new checkpoints every ``cfg.every_s`` seconds until the run reaches ``until_step``
    (None: forever; stop it with Ctrl-C)."""
    while True:
        row = watch_once(run_dir, cfg)
        if row is not None:
            log(f"{Path(run_dir).name}: update {row['update']} step {row['global_step']}: "
                f"success from start {100 * float(row['success_rate']):.0f}% "
                f"(crash {100 * float(row['crash_rate']):.0f}%, timeout {100 * float(row['timeout_rate']):.0f}%)")
            if until_step is not None and int(row["global_step"]) >= until_step:
                return
        time.sleep(cfg.every_s)
