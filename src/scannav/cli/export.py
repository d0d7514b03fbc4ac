"""``scannav export CKPT_OR_RUN --format onnx [--out PATH]``: the policy for deployment (paper §5).

Writes the policy mean network, with the observation normalisation inside,
as an ONNX file that takes the env's raw observations (``rgb`` uint8
(B, H, W, 3) and/or ``depth`` float32 (B, H, W, 1) metres) and outputs
``action_mean`` and the clipped ``action`` (B, 3). The export is checked
against PyTorch with onnxruntime (max |difference| <= 1e-5) before anything is
written; the file is written atomically. ``scannav eval``, ``scannav play`` and
the ROS node accept the .onnx file wherever they accept a checkpoint.

Default output: a checkpoint file ``.../ckpt_000100.pt`` is exported next to
itself as ``.../ckpt_000100.onnx``; a run folder (its newest checkpoint) or run
name goes to ``out/export/<run-name>.onnx``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

FORMATS = ("onnx",)


def default_out_path(src: Path, fmt: str = "onnx") -> Path:
    """Where ``scannav export`` writes when no ``--out`` is given (see the module doc)."""
    if src.is_file():
        return src.with_suffix(f".{fmt}")
    run = src.parent if src.name == "checkpoints" else src
    return Path("out") / "export" / f"{run.resolve().name}.{fmt}"


def cmd_export(args) -> int:
    from ..agent.export import PARITY_TOL, export_policy_onnx
    from ._common import resolve_run_path

    if args.format not in FORMATS:  # argparse's choices already refuse it; kept for direct callers
        raise ValueError(f"--format must be one of {FORMATS}, got {args.format!r}")
    src = resolve_run_path(args.checkpoint, args.runs_dir)
    out = Path(args.out) if args.out else default_out_path(src, args.format)
    report = export_policy_onnx(src, out, opset=args.opset)
    meta = report.metadata
    print(f"wrote {report.path}")
    print(f"parity: max |onnxruntime - pytorch| = {report.max_abs_diff:.3g} over {report.parity_samples} "
          f"observations (tolerance {PARITY_TOL:g}); source {meta.get('scannav.source_checkpoint', '?')}")
    return 0


def register(sub) -> None:
    """Add the ``export`` sub-command to the CLI."""
    e = sub.add_parser("export", help="export a trained policy to ONNX for deployment", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    e.add_argument("checkpoint", metavar="CKPT_OR_RUN",
                   help="checkpoint file, run folder (its newest checkpoint) or run name under --runs-dir")
    e.add_argument("--format", choices=FORMATS, default="onnx", help="export format (default: onnx)")
    e.add_argument("--out", metavar="PATH",
                   help="output .onnx file (default: next to a checkpoint file, else out/export/<run>.onnx)")
    e.add_argument("--opset", type=int, default=17, help="ONNX opset version, 13..21 (default: 17)")
    e.add_argument("--runs-dir", default="runs", help="where run names are looked up (default: runs)")
    e.set_defaults(func=cmd_export)
