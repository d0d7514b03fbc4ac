"""Argument helpers shared by several sub-command modules (not a command: not in :data:`scannav.cli.COMMANDS`)."""

from __future__ import annotations

from pathlib import Path


def resolve_run_path(arg: str, runs_dir: str | Path = "runs") -> Path:
    """``arg`` as a path, else ``<runs_dir>/<arg>``; CheckpointError naming both if neither exists."""
    from ..runs import CheckpointError

    p = Path(arg)
    if p.exists():
        return p
    q = Path(runs_dir) / arg
    if q.exists():
        return q
    raise CheckpointError(f"no such run or checkpoint: {arg!r} (looked for {p} and {q})")
