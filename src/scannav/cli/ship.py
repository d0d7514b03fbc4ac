"""``scannav ship RUN --as NAME``: put a trained run's policy into the package (see :mod:`scannav.reproduce.ship`)."""

from __future__ import annotations

import argparse
from pathlib import Path


def cmd_ship(args) -> int:
    from ..policies import POLICY_DIR
    from ..reproduce.ship import ship_run
    from ._common import resolve_run_path

    run_dir = resolve_run_path(args.run, args.runs_dir)
    res = ship_run(run_dir, args.name, args.policies_dir or POLICY_DIR, args.logs_dir,
                   checkpoint=args.checkpoint, machine=args.machine, notes=args.notes)
    s = res.summary
    print(f"wrote {res.pt_path} ({s['pt_bytes'] / 2**20:.1f} MB), {res.onnx_path} ({s['onnx_bytes'] / 2**20:.1f} MB)")
    print(f"logs in {res.logs_dir}: {s['global_step']} steps, {s['updates']} updates, "
          f"train wall-clock {s['train_wall_s']} s, {s['mean_steps_per_s']} steps/s on {s['machine']}")
    return 0


def register(sub) -> None:
    """Add the ``ship`` sub-command to the CLI."""
    p = sub.add_parser("ship", help="ship a run's policy (.pt + .onnx) and its training logs with the package",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", help="run folder or run name under --runs-dir")
    p.add_argument("--as", dest="name", required=True, help="shipped policy name (static, dynamic)")
    p.add_argument("--checkpoint", type=Path, help="checkpoint to ship (default: the run's newest)")
    p.add_argument("--policies-dir", type=Path, help="where .pt/.onnx go (default: the package's policies/)")
    p.add_argument("--logs-dir", type=Path, default=Path("reports/logs"), help="where logs go (default: reports/logs)")
    p.add_argument("--machine", help="machine description for summary.json (default: this CPU's model)")
    p.add_argument("--notes", default="", help="free text for summary.json (e.g. sessions, load)")
    p.add_argument("--runs-dir", default="runs", help="where run names are looked up (default: runs)")
    p.set_defaults(func=cmd_ship)
