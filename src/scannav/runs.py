"""Run folders and checkpoints.

A run lives in ``runs/<name>/``::

    config.json           the resolved config: {"train": TrainConfig.to_dict(), **run_config}
    episodes.csv          one row per finished episode (see EPISODE_COLUMNS)
    tb/                   TensorBoard events
    checkpoints/ckpt_000010.pt, ...   every K updates, and after the last update

A checkpoint is a ``torch.save`` of a plain dict that ``torch.load(weights_only=True)``
can read: tensors, dicts, lists, strings, numbers, None. Numpy arrays are stored
as ``{"__ndarray__": tensor}`` and come back as numpy arrays, so opaque state
(CSS tables, env state) round-trips exactly. Top-level keys::

    format          "scannav-checkpoint"
    format_version  CHECKPOINT_VERSION (an int; other versions are refused)
    train_config    TrainConfig.to_dict()
    run_config      the caller's extra config (JSON-able), e.g. the env config
    model           ActorCritic.state_dict() (policy, value, log-std, obs-normalisation buffers)
    optimizer       Adam state_dict
    kl_beta         float, the adaptive KL coefficient for the next update
    counters        {"update": int, "global_step": int, "episodes": int}
    rng             {"numpy": Generator.bit_generator.state, "torch": torch.get_rng_state()}
    rollout         RolloutCollector.state_dict() (current obs, episode sums, reward scaler)
    extra           the dict returned by the caller's extra_state_fn (CSS table, env state) or {}

Writes are atomic: a temp file in the same folder, fsync, then ``os.replace``.

Kill -9 safety (tests/test_kill9.py): a SIGKILL can land anywhere. A checkpoint
is then either complete or absent (only its temp file ``.ckpt_*.pt.tmp-<pid>``
remains; :func:`remove_stale_temp_files` deletes such leftovers of dead
processes). episodes.csv is appended before the update's checkpoint, so it may
hold rows past the newest checkpoint and a torn last line; a resumed run drops
both (:meth:`EpisodeLog.truncate_after`) and a fresh run in a folder without a
checkpoint starts the log afresh (``EpisodeLog(..., fresh=True)``).
"""

from __future__ import annotations

import csv
import io
import json
import os
import re
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np
import torch

CHECKPOINT_FORMAT = "scannav-checkpoint"
CHECKPOINT_VERSION = 1
REQUIRED_KEYS = ("train_config", "run_config", "model", "optimizer", "kl_beta", "counters", "rng", "rollout", "extra")
_NDARRAY_TAG = "__ndarray__"
_CKPT_RE = re.compile(r"^ckpt_(\d{6,})\.pt$")


class CheckpointError(ValueError):
    """A checkpoint file is missing, unreadable, truncated, corrupt, foreign or of another format version."""


def encode_state(x: Any) -> Any:
    """Make ``x`` weights_only-loadable: numpy arrays → tagged tensors, numpy scalars → Python scalars."""
    if isinstance(x, np.ndarray):
        if x.dtype == object:
            raise ValueError("encode_state: object arrays cannot be stored in a checkpoint")
        return {_NDARRAY_TAG: torch.from_numpy(np.ascontiguousarray(x).copy())}
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, dict):
        for k in x:
            if not isinstance(k, (str, int)):
                raise ValueError(f"encode_state: dict keys must be str or int, got {k!r}")
        return {k: encode_state(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return type(x)(encode_state(v) for v in x)
    if x is None or isinstance(x, (bool, int, float, str, torch.Tensor)):
        return x
    raise ValueError(f"encode_state: cannot store a {type(x).__name__} in a checkpoint")


def decode_state(x: Any) -> Any:
    """Inverse of :func:`encode_state`."""
    if isinstance(x, dict):
        if set(x) == {_NDARRAY_TAG} and isinstance(x[_NDARRAY_TAG], torch.Tensor):
            return x[_NDARRAY_TAG].numpy().copy()
        return {k: decode_state(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return type(x)(decode_state(v) for v in x)
    return x


def _temp_path(path: Path) -> Path:
    """The temp file beside ``path`` that an atomic rewrite goes through (``_TEMP_RE`` finds stale ones)."""
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temp file in the same folder and ``os.replace``; no partial file remains."""
    path = Path(path)
    tmp = _temp_path(path)
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


_TEMP_RE = re.compile(r"^\..+\.tmp-(\d+)$")  # atomic_write_bytes' temp names: .<name>.tmp-<pid>


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # e.g. PermissionError: it exists, owned by someone else
        return True
    return True


def remove_stale_temp_files(run_dir: str | Path) -> list[Path]:
    """Delete temp files that a killed writer left in the run folder and its checkpoints/ (returns them).

    A SIGKILL between ``open`` and ``os.replace`` in :func:`atomic_write_bytes` leaves
    ``.<name>.tmp-<pid>`` behind (a whole checkpoint's worth of bytes). Only files of processes
    that no longer exist are removed, so a live writer's temp file is never pulled from under it.
    """
    removed = []
    for folder in (Path(run_dir), Path(run_dir) / "checkpoints"):
        if not folder.is_dir():
            continue
        for p in folder.iterdir():
            m = _TEMP_RE.match(p.name)
            if m and p.is_file() and not _pid_alive(int(m.group(1))):
                p.unlink(missing_ok=True)
                removed.append(p)
    return removed


def save_checkpoint(path: str | Path, payload: Mapping[str, Any]) -> Path:
    """Atomically write a checkpoint; ``payload`` holds the REQUIRED_KEYS (format keys are added)."""
    missing = [k for k in REQUIRED_KEYS if k not in payload]
    if missing:
        raise ValueError(f"save_checkpoint({path}): payload lacks key(s) {missing}")
    data = {"format": CHECKPOINT_FORMAT, "format_version": CHECKPOINT_VERSION, **encode_state(dict(payload))}
    buf = io.BytesIO()
    torch.save(data, buf)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, buf.getvalue())
    return path


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read and validate a checkpoint (weights_only); raises CheckpointError naming the file and the problem."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path}: no such file")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many types for corrupt/truncated/unsafe files
        raise CheckpointError(f"checkpoint {path}: unreadable, truncated or corrupt "
                              f"({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})") from e
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"checkpoint {path}: not a scannav checkpoint (no format tag {CHECKPOINT_FORMAT!r})")
    version = data.get("format_version")
    if version != CHECKPOINT_VERSION:
        raise CheckpointError(f"checkpoint {path}: format version {version!r}, this scannav reads "
                              f"version {CHECKPOINT_VERSION}")
    missing = [k for k in REQUIRED_KEYS if k not in data]
    if missing:
        raise CheckpointError(f"checkpoint {path}: missing key(s) {missing}")
    return decode_state(data)


def checkpoint_name(update: int) -> str:
    """File name of the checkpoint written after ``update`` updates."""
    return f"ckpt_{update:06d}.pt"


def list_checkpoints(run_dir: str | Path) -> list[Path]:
    """The run's checkpoints, oldest first (by update number)."""
    folder = Path(run_dir) / "checkpoints"
    if not folder.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in folder.iterdir() if (m := _CKPT_RE.match(p.name))]
    return [p for _, p in sorted(found)]


def latest_checkpoint(run_dir: str | Path) -> Path:
    """The newest checkpoint of a run; CheckpointError if there is none."""
    found = list_checkpoints(run_dir)
    if not found:
        raise CheckpointError(f"run {run_dir}: no checkpoints in {Path(run_dir) / 'checkpoints'}")
    return found[-1]


def prune_checkpoints(run_dir: str | Path, keep: int) -> None:
    """Delete all but the newest ``keep`` checkpoints (keep = 0: delete none)."""
    if keep > 0:
        for p in list_checkpoints(run_dir)[:-keep]:
            p.unlink(missing_ok=True)


def write_run_config(run_dir: str | Path, config: Mapping[str, Any]) -> Path:
    """Atomically write ``config.json`` (must be JSON-able)."""
    path = Path(run_dir) / "config.json"
    try:
        text = json.dumps(config, indent=2, sort_keys=True)
    except TypeError as e:
        raise ValueError(f"run config for {path} is not JSON-able: {e}") from e
    atomic_write_bytes(path, (text + "\n").encode())
    return path


def read_run_config(run_dir: str | Path) -> dict[str, Any]:
    """Read ``config.json`` of a run."""
    path = Path(run_dir) / "config.json"
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"run {run_dir}: no config.json") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: invalid JSON ({e})") from e


def episode_columns(reward_terms: Iterable[str]) -> list[str]:
    """Header of episodes.csv."""
    return (["global_step", "env_index", "return", "length"] + [f"reward_{t}" for t in reward_terms]
            + ["success", "crash", "collision", "start_kind"])


class EpisodeLog:
    """Appends episode rows to ``episodes.csv`` (flushed after every batch of rows).

    ``fresh``: start the file anew (header only) even if it exists: a new run in a folder that a
    killed run left without a checkpoint must not keep (and later duplicate) that run's rows.
    """

    def __init__(self, path: str | Path, reward_terms: Iterable[str], *, fresh: bool = False) -> None:
        self.path = Path(path)
        self.columns = episode_columns(reward_terms)
        if fresh or not self.path.exists():
            atomic_write_bytes(self.path, (",".join(self.columns) + "\n").encode())
        else:
            with open(self.path, newline="") as f:
                header = next(csv.reader(f), None)
            if header != self.columns:
                raise ValueError(f"{self.path}: header {header} does not match {self.columns}")

    def truncate_after(self, global_step: int) -> int:
        """Drop rows logged after ``global_step`` (an interrupted run's episodes past its last checkpoint).

        Also drops a torn last line: a run killed inside :meth:`append` can leave the start of a row
        without its newline, e.g. ``12`` of ``1234,0,...``, whose cut first field would otherwise
        pass for an early step and stay, and the next append would run on from it. Rows are only
        ever complete when they end in a newline (every row is written with one). Returns the number
        of rows kept.
        """
        # Streamed line by line, and rewritten (temp file + os.replace) only when a row must go: reading the
        # whole file into lists of rows (the first version) made a transient allocation that grows with the
        # run on every resume, and glibc kept the pages: the 60-min soak's RSS crept up with its resumes
        # (200 resumes of a 40k-row file: +30 MB; flat now).
        width = len(self.columns)

        def keep(line: str) -> bool:  # a torn (unterminated) last line is dropped too
            if not line.endswith("\n"):
                return False
            row = next(csv.reader([line[:-1]]), [])
            return len(row) == width and int(row[0]) <= global_step

        with open(self.path, newline="") as src:
            header = src.readline()
            total = kept = 0
            for line in src:
                total += 1
                kept += keep(line)
        if header.endswith("\n") and kept == total:
            return kept
        tmp = _temp_path(self.path)
        try:
            with open(self.path, newline="") as src, open(tmp, "w", newline="") as dst:
                dst.write(src.readline().rstrip("\n") + "\n")
                dst.writelines(line for line in src if keep(line))
                dst.flush()
                os.fsync(dst.fileno())
            os.replace(tmp, self.path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        return kept

    def append(self, rows: Iterable[Mapping[str, Any]]) -> None:
        """Append rows given as dicts keyed by column name."""
        rows = list(rows)
        if not rows:
            return
        with open(self.path, "a", newline="") as f:
            w = csv.writer(f, lineterminator="\n")
            for r in rows:
                w.writerow([_fmt(r[c]) for c in self.columns])


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return str(int(v))
    if isinstance(v, float):
        return repr(v)
    return str(v)
