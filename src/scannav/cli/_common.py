"""Argument helpers shared by several sub-command modules (not a command: not in :data:`scannav.cli.COMMANDS`)."""

from __future__ import annotations

from pathlib import Path

MODULES_HELP = ("comma-separated module names the generator draws from, e.g. trees,windows,movers,movers; a name "
                "given twice is drawn twice as often, and without l_turn, u_turn or stairs a course runs straight "
                "(default: every module once; the names: trees, windows, pipe, nets, pillars, half_walls, crates, "
                "movers, corridor, l_turn, u_turn, stairs)")
"""Help of ``--modules`` (``courses generate`` and ``train``); written out rather than imported, so that the CLI
starts without loading the generator (a test checks the names against ``ALL_MODULES``)."""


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
