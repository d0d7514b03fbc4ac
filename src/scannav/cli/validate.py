"""``scannav validate CANDIDATE...``: choose a checkpoint on validation courses (see :mod:`scannav.eval.validation`).

Flies each candidate (a ``.pt`` checkpoint, an ``.onnx`` policy, or a folder of ``ckpt_*.pt``) from the
course start with deterministic actions, on generated courses from seed 2,000,000 (chains, and the same
seeds laid out as one hall like the paper's static course) and on the shipped
courses (static, dynamic, unknown, corridor, slalom, tiny) and the mirror images of static, dynamic, slalom
and tiny, with episode seeds from 10,000: never Table 1's seeds, never the report's test courses.
``--seed-base`` and ``--episode-seed-base`` (at least those defaults) fly an independent second draw. A ``.pt`` is flown from its ONNX export unless ``--as pt``. Prints one line per candidate as it finishes, the best by mean
success (one per kind when goal-blind and goal-conditioned candidates are mixed: they fly different rows),
and as its last line one JSON object; ``--out`` also writes that JSON (atomically).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..threads import single_env_threads


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def _names(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(",") if x.strip())


def _line(res) -> str:
    rows = "  ".join(f"{k} {100 * v:.1f}%" for k, v in res.success.items())
    return (f"{Path(res.path).name} ({res.flown_as}, {res.seconds:.0f} s): {rows}  mean {100 * res.mean:.1f}% "
            f"(crashes {100 * res.mean_crash:.1f}%, timeouts {100 * res.mean_timeout:.1f}%)")


def cmd_validate(args) -> int:
    from .. import runs
    from ..eval import validation as V
    from ..eval.generalisation import NOISE_PROFILES

    single_env_threads()
    if args.noise not in NOISE_PROFILES:
        raise ValueError(f"--noise must be one of {sorted(NOISE_PROFILES)}, got {args.noise!r}")
    out = Path(args.out) if args.out else None
    if out is not None and (out.is_dir() or not out.parent.is_dir()):
        raise ValueError(f"--out {out}: must be a file path in an existing folder")
    progress = None
    if not args.no_progress:
        from tqdm import tqdm

        progress = tqdm(unit="ep", leave=False)
    try:
        # Options left out keep validate()'s own defaults (the help texts quote them; a test checks that).
        rows = {k: getattr(args, k) for k in ROW_OPTIONS if getattr(args, k) is not None}
        results = V.validate(args.candidates, **rows, flown_as=args.flown_as, noise=NOISE_PROFILES[args.noise],
                             noise_name=args.noise, max_steps=args.max_steps, progress=progress,
                             on_result=lambda r: print(_line(r), flush=True))
    finally:
        if progress is not None:
            progress.close()
    tops = V.best_by_rows(results)  # goal-blind and goal-conditioned candidates fly different rows
    for top in tops:
        print(f"best: {top.path} (mean {100 * top.mean:.1f}% over {', '.join(top.success)})")
    doc = {"candidates": [r.to_dict() for r in results], "best": [t.path for t in tops], "noise": args.noise,
           "generator_seed_base": rows.get("seed_base", V.VALIDATION_SEED_BASE),
           "episode_seed_base": rows.get("episode_seed_base", V.VALIDATION_EPISODE_SEED_BASE)}
    text = json.dumps(doc)
    if out is not None:
        runs.atomic_write_bytes(out, (text + "\n").encode())
    print(text)
    return 0


ROW_OPTIONS = ("episodes", "fixed_episodes", "difficulties", "courses", "mirrored", "hall_difficulties", "repainted",
               "repainted_difficulties", "seed_base", "episode_seed_base")
"""Options passed to :func:`scannav.eval.validation.validate` only when given. The library is not imported
here, so that building the parser stays cheap for every ``scannav`` command."""


def register(sub) -> None:
    """Add the ``validate`` sub-command to the CLI."""
    p = sub.add_parser("validate", help="fly candidate checkpoints on validation courses to choose one",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("candidates", nargs="+", help=".pt checkpoints, .onnx policies or folders of ckpt_*.pt")
    p.add_argument("--episodes", type=int, help="generated courses per difficulty (default 40)")
    p.add_argument("--fixed-episodes", type=int, help="episodes per fixed course, 0 for none (default 20)")
    p.add_argument("--difficulties", type=_floats, help="comma-separated generator difficulties (default 0.5,1.0)")
    p.add_argument("--hall-difficulties", type=_floats, help="comma-separated difficulties of generated courses "
                   "laid out as one hall, as the paper's static course, '' for none (default 0.5)")
    p.add_argument("--courses", type=_names, help="comma-separated fixed courses, names or YAML paths "
                   "(default static,dynamic,unknown,corridor,slalom,tiny)")
    p.add_argument("--mirrored", type=_names, help="comma-separated fixed courses also flown as their mirror image "
                   "(y -> -y), '' for none (default static,dynamic,slalom,tiny)")
    p.add_argument("--repainted", type=_names, help="comma-separated fixed courses also flown repainted, each episode "
                   "from its own random palette of 1-4 colours (the goal sign keeps its H), '' for none (default none)")
    p.add_argument("--repainted-difficulties", type=_floats, help="comma-separated difficulties of generated "
                   "validation courses also flown repainted, '' for none (default none)")
    p.add_argument("--seed-base", type=int, help="generator seed of the first generated course of each row, at "
                   "least the default: another value is an independent draw, to confirm a pick (default 2000000)")
    p.add_argument("--episode-seed-base", type=int, help="reset seed of each row's first episode, at least the "
                   "default (default 10000)")
    p.add_argument("--as", dest="flown_as", choices=("onnx", "pt"), default="onnx",
                   help="fly a .pt from its ONNX export (default) or from the checkpoint")
    p.add_argument("--noise", default="off", help="camera noise profile: off (default) or kinect")
    p.add_argument("--max-steps", type=int, help="episode step limit (default: the policy's own)")
    p.add_argument("--out", help="also write the JSON result to this file")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_validate)
