"""``scannav demo`` (``make demo``): fly the shipped policies and write figures (see :mod:`scannav.reproduce.demo`)."""

from __future__ import annotations


def cmd_demo(args) -> int:
    from ..reproduce.demo import run_demo

    return run_demo(out_dir=args.out, episodes=args.episodes, seed=args.seed)


def register(sub) -> None:
    """Add the ``demo`` sub-command to the CLI."""
    d = sub.add_parser("demo", help="fly the static and dynamic courses and write figures (make demo)")
    d.add_argument("--out", default="out/demo", help="output folder (default: out/demo)")
    d.add_argument("--episodes", type=int, default=10, help="evaluation episodes per course (default: 10)")
    d.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    d.set_defaults(func=cmd_demo)
