"""Soak test: train for an hour in-process and watch the process's memory (RSS) and open file descriptors.

A ``Trainer`` with a ``ScanNavVectorEnv`` and a real run folder (TensorBoard
scalars every update, ``episodes.csv``, a checkpoint every ``--checkpoint-every``
updates with rotation, the env state in every checkpoint) trains one update at
a time, as ``scannav train`` does. Every ``--resume-every`` updates the trainer
is closed and rebuilt with ``Trainer.resume`` from its newest checkpoint (the
envs restored from it), so a leak on resume (a writer or CSV handle left open,
a model kept alive) shows too. After a warm-up (allocator pools, numba and
torch caches fill; it starts when the first update, which compiles, is done),
RSS (``VmRSS`` from ``/proc/self/status``; psutil only without /proc) and the
number of open descriptors (``/proc/self/fd``) are sampled every ``--interval``
seconds: 60 by default (5 min warm-up); ``--quick`` runs 3 minutes and samples
every 15 s, after a 45 s warm-up, to get several samples in its short run.

``rss_growth_fraction`` = (tail - head) / head, where head and tail are the
medians of the first and last 3 samples (fewer in a short run; RSS moves by a
few percent from update to update as PyTorch and glibc return memory, so one
sample against one is noisy; the first-to-last ratio and a least-squares slope
are reported too), target < 0.02 over the run; ``fd_growth`` = last - first
descriptor count (target 0).
The last line printed is one JSON object with both, the samples and the
machine's load average (these figures are about memory, not speed).

    python benchmarks/soak.py [--quick] [--minutes 60] [--course static] [--envs 8]
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # shared 2-core machine: see README, Benchmarks

import numpy as np  # noqa: E402

from scannav import runs  # noqa: E402
from scannav.agent.config import PPOConfig, TrainConfig  # noqa: E402
from scannav.agent.trainer import Trainer  # noqa: E402
from scannav.benchinfo import cpu_model  # noqa: E402
from scannav.env.config import EnvConfig  # noqa: E402
from scannav.env.vector_env import ScanNavVectorEnv  # noqa: E402

RSS_TARGET = 0.02


def rss_bytes() -> int:
    """Resident set size of this process: VmRSS from /proc/self/status, else psutil, else ru_maxrss (a peak)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        import psutil

        return int(psutil.Process().memory_info().rss)
    except ImportError:
        import resource

        return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024


def open_fds() -> int:
    """Open file descriptors of this process (/proc/self/fd; the listing's own descriptor not counted)."""
    try:
        return len(os.listdir("/proc/self/fd")) - 1
    except OSError:
        return -1


def fd_kinds() -> dict[str, int]:
    """Open descriptors by what they point at (file suffix, socket, pipe, ...): to name a leak if there is one."""
    kinds: dict[str, int] = {}
    try:
        for fd in os.listdir("/proc/self/fd"):
            try:
                target = os.readlink(f"/proc/self/fd/{fd}")
            except OSError:
                continue
            key = target.split(":")[0] if ":" in target and not target.startswith("/") else (
                Path(target).suffix or Path(target).name if target.startswith("/") else target)
            kinds[key] = kinds.get(key, 0) + 1
    except OSError:
        pass
    return dict(sorted(kinds.items()))


def make_trainer(args, run_dir: Path, venv: ScanNavVectorEnv, resume: bool) -> Trainer:
    def save():
        return {"env_state": venv.state_dict()}

    def load(extra) -> bool:
        venv.load_state_dict(extra["env_state"])
        return True

    if resume:
        return Trainer.resume(venv, run_dir, extra_state_fn=save, load_extra_state_fn=load)
    cfg = TrainConfig(seed=args.seed, total_env_steps=10**12, torch_threads=args.threads,
                      checkpoint_every_updates=args.checkpoint_every, keep_checkpoints=3, log_every_updates=1,
                      ppo=PPOConfig(horizon_steps=args.horizon, update_epochs=2, num_minibatches=2))
    return Trainer(venv, cfg, run_dir, run_config={"course": args.course, "num_envs": args.envs, "soak": True},
                   extra_state_fn=save, load_extra_state_fn=load)


def growth_slope(ts: list[float], ys: list[float]) -> float:
    """Least-squares slope of ys over ts (per second); 0 with fewer than 2 samples."""
    if len(ts) < 2:
        return 0.0
    return float(np.polyfit(np.asarray(ts), np.asarray(ys), 1)[0])


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="3 minutes, a sample every 15 s after a 45 s warm-up")
    p.add_argument("--minutes", type=float, default=None, help="training time (default 60; --quick 3)")
    p.add_argument("--warmup", type=float, default=None, help="warm-up seconds (default 300; --quick 45)")
    p.add_argument("--interval", type=float, default=None, help="seconds between samples (default 60; --quick 15)")
    p.add_argument("--course", default="static")
    p.add_argument("--envs", type=int, default=8)
    p.add_argument("--horizon", type=int, default=32, help="PPO horizon per env per update (small: many updates)")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--checkpoint-every", type=int, default=2, help="updates between checkpoints")
    p.add_argument("--resume-every", type=int, default=25, help="updates between close + Trainer.resume (0: never)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--run-dir", default=None, help="run folder (default: a temporary one, removed at the end)")
    args = p.parse_args(argv)
    minutes = args.minutes if args.minutes is not None else (3.0 if args.quick else 60.0)
    warmup = args.warmup if args.warmup is not None else (45.0 if args.quick else 300.0)
    interval = args.interval if args.interval is not None else (15.0 if args.quick else 60.0)
    if warmup >= minutes * 60:
        raise SystemExit(f"--warmup {warmup} s leaves no time to sample in {minutes} min")

    tmp = None
    if args.run_dir is None:
        tmp = Path(tempfile.mkdtemp(prefix="scannav-soak-"))
        run_dir = tmp / "run"
    else:
        run_dir = Path(args.run_dir)
    venv = ScanNavVectorEnv(args.course, num_envs=args.envs, config=EnvConfig())
    trainer = make_trainer(args, run_dir, venv, resume=False)
    load_start = os.getloadavg()
    samples: list[dict] = []
    resumes, checkpoints_seen = 0, set()
    t0 = time.monotonic()
    next_sample = None  # set after the first update: the warm-up starts once numba and torch have compiled
    end = t0 + minutes * 60
    print(f"soak: {minutes:g} min on {args.course}, {args.envs} envs x {args.horizon} steps per update, "
          f"checkpoint every {args.checkpoint_every} updates, resume every {args.resume_every}; "
          f"warm-up {warmup:g} s, then a sample every {interval:g} s; run folder {run_dir}")
    try:
        while True:
            trainer.train(num_updates=1, final_checkpoint=False)
            checkpoints_seen.update(c.name for c in runs.list_checkpoints(run_dir))
            if args.resume_every and trainer.update % args.resume_every == 0:
                trainer.save_checkpoint()
                trainer.close()
                trainer = make_trainer(args, run_dir, venv, resume=True)
                resumes += 1
            now = time.monotonic()
            if next_sample is None:
                next_sample = now + warmup
                print(f"  first update done at t={now - t0:.1f} s (compiles, imports); warm-up until "
                      f"t={next_sample - t0:.1f} s", flush=True)
                if next_sample >= end:
                    raise SystemExit(f"the first update took {now - t0:.0f} s: no time left to sample; "
                                     "give more --minutes or less --warmup")
            if now >= next_sample or now >= end:
                gc.collect()
                s = {"t_s": round(now - t0, 1), "rss_mb": round(rss_bytes() / 2**20, 2), "fds": open_fds(),
                     "update": trainer.update, "env_steps": trainer.global_step,
                     "gc_objects": len(gc.get_objects()), "load_1min": round(os.getloadavg()[0], 2)}
                samples.append(s)
                print(f"  t={s['t_s']:7.1f} s  update {s['update']:5d}  {s['env_steps']:8d} steps  "
                      f"RSS {s['rss_mb']:8.1f} MB  fds {s['fds']:3d}  objects {s['gc_objects']:7d}  "
                      f"load {s['load_1min']}", flush=True)
                next_sample = max(next_sample + interval, now + 1e-3)
                if now >= end:
                    break
    finally:
        kinds = fd_kinds()
        trainer.close()
        csv_rows = 0
        if (run_dir / "episodes.csv").exists():
            csv_rows = sum(1 for _ in open(run_dir / "episodes.csv")) - 1
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)

    first, last = samples[0], samples[-1]
    k = min(3, max(1, len(samples) // 3))
    rss_head = float(np.median([s["rss_mb"] for s in samples[:k]]))
    rss_tail = float(np.median([s["rss_mb"] for s in samples[-k:]]))
    rss_growth = (rss_tail - rss_head) / rss_head
    ts = [s["t_s"] for s in samples]
    slope_mb_per_h = growth_slope(ts, [s["rss_mb"] for s in samples]) * 3600
    res = {
        "rss_growth_fraction": round(rss_growth, 5), "fd_growth": last["fds"] - first["fds"],
        "rss_growth_fraction_first_last": round((last["rss_mb"] - first["rss_mb"]) / first["rss_mb"], 5),
        "rss_median_samples": k,
        "rss_target": RSS_TARGET, "target_met": bool(rss_growth < RSS_TARGET and last["fds"] <= first["fds"]),
        "rss_first_mb": first["rss_mb"], "rss_last_mb": last["rss_mb"],
        "rss_max_mb": max(s["rss_mb"] for s in samples), "rss_slope_mb_per_h": round(slope_mb_per_h, 2),
        "fds_first": first["fds"], "fds_last": last["fds"], "fds_at_end_by_kind": kinds,
        "gc_objects_growth": last["gc_objects"] - first["gc_objects"],
        "minutes": minutes, "warmup_s": warmup, "interval_s": interval, "n_samples": len(samples),
        "updates": trainer.update, "env_steps": trainer.global_step, "resumes": resumes,
        "checkpoints_written": len(checkpoints_seen), "episodes_csv_rows": csv_rows,
        "env_steps_per_s": round(trainer.global_step / (time.monotonic() - t0), 1),
        "course": args.course, "num_envs": args.envs, "horizon": args.horizon, "torch_threads": args.threads,
        "numba_threads": int(os.environ.get("NUMBA_NUM_THREADS", "0")),
        "load_avg_start": [round(x, 2) for x in load_start], "load_avg_end": [round(x, 2) for x in os.getloadavg()],
        "cpu_count": os.cpu_count(), "machine": cpu_model(), "samples": samples,
    }
    print(f"RSS {rss_head:.1f} -> {rss_tail:.1f} MB (medians of the first and last {k} samples) over "
          f"{ts[-1] - ts[0]:.0f} s: growth {100 * rss_growth:+.2f}% (target < {100 * RSS_TARGET:.0f}%; first to last "
          f"sample {100 * res['rss_growth_fraction_first_last']:+.2f}%), slope {slope_mb_per_h:+.1f} MB/h; "
          f"fds {first['fds']} -> {last['fds']} ({res['fd_growth']:+d}); {trainer.update} updates, "
          f"{res['checkpoints_written']} checkpoints, {resumes} resumes")
    print(json.dumps(res))
    return res


if __name__ == "__main__":
    main()
