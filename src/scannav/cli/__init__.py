"""``scannav`` command line: demo, export-mjcf, courses, train, eval, plot, play, export, ros.

Each sub-command lives in its own module of this package and is imported
lazily, so ``scannav --help`` is instant and a missing optional component only
breaks its command. A module holds the argument parsing of its command (or
command group) and a thin call into the library, nothing else.

Adding a command: write ``scannav/cli/<name>.py`` with ``register(sub)``, which
adds its parser(s) to the ``argparse`` sub-parsers ``sub`` and sets
``func=cmd_<name>`` (a function of the parsed arguments returning the exit
status), and list ``<name>`` in :data:`COMMANDS` where it should appear in
``scannav --help``. A ValueError or FileNotFoundError from the command exits
with status 2 and its message.
"""

from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS = ("demo", "mjcf", "courses", "train", "eval", "export", "validate", "ship", "ablate", "report", "ros")
"""Sub-command modules of :mod:`scannav.cli`, in ``scannav --help`` order; each has ``register(sub)``.

demo: ``demo``; mjcf: ``export-mjcf``; courses: ``courses generate|show|list``; train: ``train``; eval: ``watch``,
``eval``, ``plot``, ``play``; export: ``export``; validate: ``validate``; ship: ``ship``; ablate:
``ablate``; report: ``report``; ros: ``ros node|sim``."""


def _threads() -> None:
    # 2 cores: one numba pool, one torch thread pool, no oversubscription.
    import os

    os.environ.setdefault("NUMBA_NUM_THREADS", str(min(2, os.cpu_count() or 1)))
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def registrars() -> list:
    """``register`` of every module in :data:`COMMANDS` that is installed, in order."""
    out = []
    for name in COMMANDS:
        mod = f"{__name__}.{name}"
        try:
            m = importlib.import_module(mod)
        except ModuleNotFoundError as e:
            if e.name == mod:  # an optional command that is not there: the others still work
                continue
            raise
        out.append(m.register)
    return out


def build_parser() -> argparse.ArgumentParser:
    """The ``scannav`` parser with every sub-command of :data:`COMMANDS`."""
    p = argparse.ArgumentParser(prog="scannav", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    for register in registrars():
        register(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    _threads()
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as e:
        print(f"scannav {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
