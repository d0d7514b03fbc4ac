"""``scannav`` command line: demo, export-mjcf, train, eval, plot, play, export, ros.

Each sub-command lives in its own module and is imported lazily, so ``scannav
--help`` is instant and a missing optional component only breaks its command.
"""

from __future__ import annotations

import argparse
import sys


def _threads() -> None:
    # 2 cores: one numba pool, one torch thread pool, no oversubscription.
    import os

    os.environ.setdefault("NUMBA_NUM_THREADS", str(min(2, os.cpu_count() or 1)))
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def cmd_export_mjcf(args) -> int:
    from .world.course_yaml import load_course
    from .world.mjcf import export_mjcf

    course = load_course(args.course)
    out = export_mjcf(course, args.out)
    print(f"wrote {out} ({course.geometry.n} geoms); view it with: python -m mujoco.viewer --mjcf={out}")
    return 0


def cmd_demo(args) -> int:
    from .demo import run_demo

    return run_demo(out_dir=args.out, episodes=args.episodes, seed=args.seed)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="scannav", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("demo", help="fly the static and dynamic courses and write figures (make demo)")
    d.add_argument("--out", default="out/demo", help="output folder (default: out/demo)")
    d.add_argument("--episodes", type=int, default=10, help="evaluation episodes per course (default: 10)")
    d.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    d.set_defaults(func=cmd_demo)

    m = sub.add_parser("export-mjcf", help="export a course as MJCF for MuJoCo's viewer")
    m.add_argument("course", help="shipped course name (static, dynamic, unknown, tiny, corridor) or YAML path")
    m.add_argument("out", help="output .xml path")
    m.set_defaults(func=cmd_export_mjcf)

    for extra in _EXTRA_COMMANDS:
        extra(sub)
    return p


_EXTRA_COMMANDS: list = []
"""Sub-command registrars added by other modules (train, eval, plot, play, export, ros)."""


def main(argv: list[str] | None = None) -> int:
    _threads()
    _load_extras()
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as e:
        print(f"scannav {args.command}: error: {e}", file=sys.stderr)
        return 2


def _load_extras() -> None:
    import importlib

    for mod in ("scannav.cli_train", "scannav.cli_eval", "scannav.cli_export", "scannav.cli_ship",
                "scannav.cli_ablate", "scannav.cli_report", "scannav.ros.cli"):
        try:
            m = importlib.import_module(mod)
        except ModuleNotFoundError as e:
            if e.name == mod:
                continue
            raise
        if m.register not in _EXTRA_COMMANDS:
            _EXTRA_COMMANDS.append(m.register)


if __name__ == "__main__":
    raise SystemExit(main())
