"""kill -9-safe training: ``scannav train`` is SIGKILLed at random moments, and while it writes a checkpoint.

One run (A) on the tiny course is started as a subprocess, killed four or more times and continued
with ``--resume`` after each kill (or started afresh when the kill came before its first checkpoint):

* kill 0 lands inside the first checkpoint's write, so the run has episodes.csv rows but no checkpoint;
* kill 1 at a random moment (seeded Generator) of the third update; the run folder is then copied to B,
  and a torn row (the start of a row without its newline, as a kill inside the CSV append leaves) is
  added to A's episodes.csv;
* kill 2 at a random moment from the process start (import, resume, truncation or training);
* kill 3 inside a checkpoint write again, after a random number of checkpoints.

"Inside a checkpoint write": the test polls checkpoints/ for the temp file that
``runs.atomic_write_bytes`` writes before ``os.replace`` and kills the moment it appears; it counts only
if the temp file is still there once the process is dead (so the rename had not happened), and retries
otherwise. After every kill: every checkpoint file loads; the newest one seen before the kill is still
there, and at most one checkpoint interval (one update) of work is lost; episodes.csv has its header,
full-width rows, no duplicate (global_step, env_index) and non-decreasing steps, and for every checkpoint
exactly as many rows up to its step as it counted episodes.

At the end A runs to a fixed total, and B, copied at kill 1, runs there uninterrupted (alongside A):
their final checkpoints (weights, optimiser, RNGs, env state: every entry) and their episodes.csv files
must be bit-identical, TensorBoard must hold one value per step, and no killed writer's temp file may
remain. Before the fixes in runs.py/trainer.py this test failed on duplicated episodes (kill 0, then a
fresh start), on the torn row, on duplicated TensorBoard steps, and on leftover temp files.

Run time (measured on the 2-core AMD EPYC dev machine, OMP/NUMBA threads 1): 50-70 s wall, for
34-37 s of CPU (user+sys over all six processes), with two or three other busy jobs sharing the cores
(load average 4-5). Each process spends ~4.5 s of CPU importing torch (and torch._dynamo, which
torch.optim pulls in); A's five processes run one after another and B alongside, so on 2 free cores
expect about 30 s (an estimate: the cores were never free while this was written).
"""

from __future__ import annotations

import csv
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from scannav import runs

ENVS, HORIZON = 2, 8
STEPS_PER_UPDATE = ENVS * HORIZON  # one checkpoint interval (--checkpoint-every 1)
TOTAL_UPDATES = 20  # the kills come by update ~8 (~17 with every retry below)
TOTAL = TOTAL_UPDATES * STEPS_PER_UPDATE
FRESH = ["--course", "tiny", "--obs", "depth", "--envs", str(ENVS), "--horizon", str(HORIZON), "--epochs", "1",
         "--minibatches", "1", "--threads", "1", "--seed", "3", "--max-steps", "24", "--checkpoint-every", "1"]
COMMON = ["--total-steps", str(TOTAL), "--name", "r", "--no-progress"]
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
_TEMP_RE = re.compile(r"^\.ckpt_(\d{6,})\.pt\.tmp-(\d+)$")
TIMEOUT = 120  # per segment; a healthy one takes seconds


class Segment:
    """One ``scannav train`` process of a run, with its output in a log file."""

    def __init__(self, runs_dir: Path, log: Path) -> None:
        run = runs_dir / "r"
        resume = bool(runs.list_checkpoints(run))
        cmd = [sys.executable, "-m", "scannav", "train", *(["--resume"] if resume else FRESH), *COMMON,
               "--runs-dir", str(runs_dir)]
        self.resume, self.run, self.ckdir, self.log = resume, run, run / "checkpoints", log
        self._out = open(log, "w")
        self.proc = subprocess.Popen(cmd, stdout=self._out, stderr=subprocess.STDOUT, env=ENV)
        self.t0 = time.monotonic()
        self.seen = 0  # newest checkpoint update seen while it ran (polled, and once more just before the kill)

    def elapsed(self) -> float:
        return time.monotonic() - self.t0

    def listing(self) -> list[str]:
        try:
            names = os.listdir(self.ckdir)
        except FileNotFoundError:
            return []
        ups = [int(m.group(1)) for n in names if (m := re.match(r"^ckpt_(\d{6,})\.pt$", n))]
        self.seen = max([self.seen, *ups])
        return names

    def alive(self) -> bool:
        if self.proc.poll() is None:
            return True
        self._out.close()
        pytest.fail(f"train exited ({self.proc.returncode}) before the kill:\n{self.log.read_text()[-3000:]}")

    def kill(self) -> None:
        self.listing()  # the newest checkpoint just before the kill
        os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait(timeout=30)
        self._out.close()
        assert self.proc.returncode == -signal.SIGKILL

    def kill_after(self, seconds_after_start: float) -> None:
        while self.alive() and self.elapsed() < seconds_after_start:
            self.listing()
            time.sleep(0.01)
        self.kill()

    def wait_new_checkpoint(self, after: int) -> float:
        """Seconds from start until a checkpoint newer than update ``after`` appears."""
        while self.alive() and self.seen <= after:
            assert self.elapsed() < TIMEOUT
            self.listing()
            time.sleep(0.01)
        return self.elapsed()

    def kill_in_checkpoint_write(self, skip: int) -> int | None:
        """Kill as soon as the temp file of a checkpoint write appears (after ``skip`` writes seen).

        Returns the update of the checkpoint whose write was cut, or None if the rename won the race.
        """
        pid, writes, last = str(self.proc.pid), 0, None
        # Poll gently until this process has logged its first update (its TensorBoard file appears just
        # before the first checkpoint is written), then as fast as we can: a write lasts some 10 ms.
        tb = self.run / "tb"
        n_tb = len(os.listdir(tb)) if tb.is_dir() else 0
        while self.alive() and not (tb.is_dir() and len(os.listdir(tb)) > n_tb):
            assert self.elapsed() < TIMEOUT
            time.sleep(0.01)
        while True:
            assert self.elapsed() < TIMEOUT
            temps = [m for n in self.listing() if (m := _TEMP_RE.match(n)) and m.group(2) == pid]
            if temps:
                if temps[0].group(0) != last:
                    last = temps[0].group(0)
                    writes += 1
                if writes > skip:
                    break
            elif self.proc.poll() is not None:
                self.alive()  # fails: exited
            else:
                time.sleep(0.0002)
        self.kill()
        return int(temps[0].group(1)) if (self.ckdir / temps[0].group(0)).exists() else None


def _episode_rows(run: Path, header: list[str], allow_torn_tail: bool) -> list[list[str]]:
    text = (run / "episodes.csv").read_text()
    lines = text.split("\n")
    tail = lines.pop()
    assert allow_torn_tail or tail == "", f"episodes.csv ends in a torn line {tail!r}"
    rows = list(csv.reader(lines))
    assert rows[0] == header, rows[0]
    for i, r in enumerate(rows[1:], 2):
        assert len(r) == len(header), f"episodes.csv line {i} has {len(r)} fields, not {len(header)}: {r}"
    keys = [(int(r[0]), int(r[1])) for r in rows[1:]]
    assert len(set(keys)) == len(keys), "episodes.csv has duplicated episodes"
    steps = [k[0] for k in keys]
    assert steps == sorted(steps), "episodes.csv steps go backwards"
    return rows[1:]


def _check_after_kill(seg: Segment, mid_write: int | None) -> dict:
    """The invariants a SIGKILL must never break; returns the newest checkpoint's data."""
    run = seg.run
    ckpts = {int(p.name[5:-3]): runs.load_checkpoint(p) for p in runs.list_checkpoints(run)}  # every one loads
    header = runs.episode_columns(runs.read_run_config(run)["train"]["reward_terms"])
    rows = _episode_rows(run, header, allow_torn_tail=True)
    for u, c in ckpts.items():
        assert c["counters"]["update"] == u and c["counters"]["global_step"] == u * STEPS_PER_UPDATE
        assert sum(int(r[0]) <= c["counters"]["global_step"] for r in rows) == c["counters"]["episodes"], u
    newest = max(ckpts, default=0)
    assert newest >= seg.seen, f"checkpoint {seg.seen} was seen before the kill and is gone"
    steps = [int(r[0]) for r in rows]
    lost = max(steps, default=0) - newest * STEPS_PER_UPDATE  # work logged past the newest checkpoint
    assert lost <= STEPS_PER_UPDATE, f"{lost} steps lost, more than one checkpoint interval"
    if mid_write is not None:  # the cut write was update `newest + 1`, so exactly one interval is lost
        assert not (seg.ckdir / runs.checkpoint_name(mid_write)).exists() and newest == mid_write - 1
    return ckpts.get(newest, {})


def _tear_last_row(run: Path, rng: np.random.Generator) -> str:
    """Append the start of the last row, cut inside its first field and without its newline."""
    last = (run / "episodes.csv").read_text().rstrip("\n").rsplit("\n", 1)[-1]
    step = last.split(",")[0]
    assert step.isdigit() and len(step) >= 2, last
    torn = step[: int(rng.integers(1, len(step)))]  # e.g. "12" of "124,...": an earlier step, if trusted
    with open(run / "episodes.csv", "a") as f:
        f.write(torn)
    return torn


def _assert_equal(a, b, where: str = "checkpoint") -> None:
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for k in a:
            _assert_equal(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, (list, tuple)):
        assert type(a) is type(b) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_equal(x, y, f"{where}[{i}]")
    elif isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b), where
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True), where
    else:
        assert a == b or (a != a and b != b), where


def _tb_steps(tb: Path, tag: str) -> list[int]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(tb), size_guidance={"scalars": 0})  # purges what a resumed run's purge_step says
    acc.Reload()
    return [e.step for e in acc.Scalars(tag)]


@pytest.mark.slow
def test_sigkill_anywhere_then_resume_is_lossless_and_bit_identical(tmp_path):
    rng = np.random.default_rng(20240613)
    a_dir, b_dir = tmp_path / "a", tmp_path / "b"
    run = a_dir / "r"
    logs = iter(tmp_path / f"seg{i}.log" for i in range(100))
    caught_mid_write = 0

    # Kill 0: inside the first checkpoint's write (no checkpoint yet, but episodes.csv has rows).
    seg = Segment(a_dir, next(logs))
    cut = seg.kill_in_checkpoint_write(skip=0)
    caught_mid_write += cut is not None
    _check_after_kill(seg, cut)

    # Kill 1: at a random moment in the (re)started run's third update: rollout, PPO update, CSV append or
    # checkpoint. Copy the run to B.
    before = max((int(p.name[5:-3]) for p in runs.list_checkpoints(run)), default=0)
    seg = Segment(a_dir, next(logs))
    t_ready = seg.wait_new_checkpoint(after=before)
    dt = seg.wait_new_checkpoint(after=before + 1) - t_ready  # one update, checkpoint included
    seg.kill_after(t_ready + dt * (1.0 + rng.uniform(0.0, 1.0)))
    start_b = _check_after_kill(seg, None)
    assert start_b, "kill 1 came after a checkpoint"
    shutil.copytree(a_dir, b_dir)
    b_log = open(tmp_path / "b.log", "w")
    b = subprocess.Popen([sys.executable, "-m", "scannav", "train", "--resume", *COMMON, "--runs-dir", str(b_dir)],
                         stdout=b_log, stderr=subprocess.STDOUT, env=ENV)  # uninterrupted, alongside A
    try:
        _tear_last_row(run, rng)  # what a kill inside the CSV append leaves; resume must drop it

        # Kill 2: at a random moment from the process start (imports, resume, CSV truncation or training).
        seg = Segment(a_dir, next(logs))
        assert seg.resume
        seg.kill_after(rng.uniform(0.0, t_ready + dt))
        _check_after_kill(seg, None)

        # Kill 3 (and retries until one is caught mid-write): inside a later checkpoint write.
        for _ in range(4):
            if caught_mid_write >= 2:
                break
            seg = Segment(a_dir, next(logs))
            cut = seg.kill_in_checkpoint_write(skip=int(rng.integers(0, 3)))
            caught_mid_write += cut is not None
            _check_after_kill(seg, cut)
        assert caught_mid_write >= 1, "no kill landed inside a checkpoint write"

        # Continue A to the end, uninterrupted.
        final_a = subprocess.run([sys.executable, "-m", "scannav", "train", "--resume", *COMMON,
                                  "--runs-dir", str(a_dir)], capture_output=True, text=True, env=ENV,
                                 timeout=TIMEOUT)
        assert final_a.returncode == 0, final_a.stdout + final_a.stderr
        assert b.wait(timeout=TIMEOUT) == 0, (tmp_path / "b.log").read_text()
    finally:
        if b.poll() is None:
            b.kill()
            b.wait()
        b_log.close()

    # A (killed 4+ times) and B (uninterrupted from A's checkpoint at kill 1) end bit-identical.
    ck_a, ck_b = runs.latest_checkpoint(run), runs.latest_checkpoint(b_dir / "r")
    assert ck_a.name == ck_b.name == runs.checkpoint_name(TOTAL_UPDATES)
    data_a, data_b = runs.load_checkpoint(ck_a), runs.load_checkpoint(ck_b)
    assert data_a["counters"]["global_step"] == TOTAL
    _assert_equal(data_a, data_b)
    header = runs.episode_columns(data_a["train_config"]["reward_terms"])
    rows_a = _episode_rows(run, header, allow_torn_tail=False)
    assert len(rows_a) == data_a["counters"]["episodes"] > start_b["counters"]["episodes"] > 0
    assert (run / "episodes.csv").read_bytes() == (b_dir / "r" / "episodes.csv").read_bytes()
    for d in (run, b_dir / "r"):  # the killed writers' temp files were cleaned up on resume
        assert not [p for p in (*d.iterdir(), *(d / "checkpoints").iterdir()) if ".tmp-" in p.name]
    # TensorBoard: after the purges, exactly one value per update's step.
    want = list(range(STEPS_PER_UPDATE, TOTAL + 1, STEPS_PER_UPDATE))
    assert _tb_steps(run / "tb", "charts/update") == want
