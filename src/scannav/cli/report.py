"""``scannav report``: regenerate REPORT.md and reports/figures/ (``make report``, issue 7).

Flies the shipped policies for the Table 1 equivalent and the Generalisation
section (every shipped policy on the unknown course, generated test courses,
static and dynamic, noise off and Kinect-like), draws the learning
curves, trajectories and 3-D map from them and the saved logs, and writes
everything at once at the end (see :mod:`scannav.reproduce.report`). ``--quick`` is the
smoke version for tests and CI: 3 episodes per row and reduced figures, but
every section.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def cmd_report(args) -> int:
    from ..reproduce.report.build import QUICK_EPISODES, ReportConfig, build_report
    from ..threads import single_env_threads

    episodes = args.episodes if args.episodes is not None else (QUICK_EPISODES if args.quick else 100)
    if episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {episodes}")
    if args.gen_episodes is not None and args.gen_episodes < 1:
        raise ValueError(f"--gen-episodes must be >= 1, got {args.gen_episodes}")
    single_env_threads()
    cfg = ReportConfig(out_dir=Path(args.out), policy_dir=Path(args.policies) if args.policies else None,
                       logs_dir=Path(args.logs), notes=Path(args.notes), episodes=episodes, quick=args.quick,
                       generalisation_episodes=args.gen_episodes, allow_missing=args.allow_missing)
    path = build_report(cfg, progress=not args.no_progress)
    print(f"wrote {path.resolve()}")
    return 0


def register(sub) -> None:
    """Add the ``report`` sub-command to the CLI."""
    r = sub.add_parser("report", help="regenerate REPORT.md from the shipped policies and the training logs",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("--out", default=".", help="folder receiving REPORT.md and reports/figures/ (default: .)")
    r.add_argument("--policies", help="folder of the shipped <name>.pt files (default: src/scannav/policies)")
    r.add_argument("--logs", default="reports/logs", help="training logs folder (default: reports/logs)")
    r.add_argument("--notes", default="reports/notes.md",
                   help="method notes included verbatim (default: reports/notes.md; skipped if absent)")
    r.add_argument("--episodes", type=int, help="episodes per Table 1 row, seeds 0..N-1 (default: 100; "
                                                "--quick: 3)")
    r.add_argument("--gen-episodes", type=int,
                   help="episodes per Generalisation row: on a fixed course seeds 0..N-1, else N generated test "
                        "courses, one episode each (default: --episodes)")
    r.add_argument("--quick", action="store_true", help="smoke mode: few episodes, reduced figures, every section")
    r.add_argument("--allow-missing", action="store_true",
                   help="build a partial report from the shipped policies, naming the missing ones at the top "
                        "(default: a missing policy is an error)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_report)
