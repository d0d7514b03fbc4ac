"""``scannav ablate``: do RSP and CSS speed up learning? (paper §3.1, issue 7)

Trains every start scheme - D ("neither"), RSP ("RSP only"), CSS ("RSP+CSS")
- from scratch for each seed with the same env-step budget, evaluating the
policy's success from the course start (not training success: RSP starts near
the goal succeed easily) as it learns. Writes ``<out>/<scheme>-s<seed>/`` run
folders, then ``ablation.png`` (success from start and training return vs env
steps, mean over seeds with a min-max band), ``ablation.md`` (table) and
``summary.json``. Re-running skips finished runs and redoes unfinished ones,
so an interrupted ablation continues where it stopped.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..reproduce.ablation.runs import AblationConfig


def register(sub) -> None:
    """Add the ``ablate`` sub-command to the CLI."""
    import dataclasses
    import types

    from ..reproduce.ablation.runs import SCHEMES, AblationConfig

    # Field defaults without constructing a config: validation imports the env (numba), and --help stays fast.
    d = types.SimpleNamespace(**{f.name: f.default for f in dataclasses.fields(AblationConfig)})
    a = sub.add_parser("ablate", help="ablation: learning with neither, RSP only, RSP+CSS start schemes (§3.1)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    a.add_argument("--course", default=d.course, help=f"course name or YAML path (default: {d.course})")
    a.add_argument("--obs", default=d.obs_mode, choices=["depth", "rgb", "rgbd"],
                   help=f"observation mode (default: {d.obs_mode})")
    a.add_argument("--schemes", nargs="+", default=list(d.schemes), choices=list(SCHEMES),
                   help="start schemes: D (neither), RSP (RSP only), CSS (RSP+CSS) (default: all three)")
    a.add_argument("--seeds", nargs="+", type=int, default=list(d.seeds),
                   help=f"seeds of every scheme (default: {' '.join(map(str, d.seeds))})")
    a.add_argument("--steps", type=int, default=d.total_env_steps,
                   help=f"env steps per run, a multiple of envs x horizon (default: {d.total_env_steps:,})")
    a.add_argument("--envs", type=int, default=d.num_envs, help=f"parallel envs per run (default: {d.num_envs})")
    a.add_argument("--horizon", type=int, default=d.horizon_steps,
                   help=f"steps per env per PPO update (default: {d.horizon_steps})")
    a.add_argument("--eval-every", type=int, default=d.eval_every_updates,
                   help=f"evaluate success from the start every K updates (default: {d.eval_every_updates})")
    a.add_argument("--eval-episodes", type=int, default=d.eval_episodes,
                   help=f"episodes per evaluation (default: {d.eval_episodes})")
    a.add_argument("--eval-seed", type=int, default=d.eval_seed,
                   help=f"evaluation episode k uses seed EVAL_SEED + k (default: {d.eval_seed})")
    a.add_argument("--threads", type=int, default=d.torch_threads, help=f"torch threads (default: {d.torch_threads})")
    a.add_argument("--bf16", choices=("off", "on", "auto"), default=d.bf16,
                   help=f"bf16 autocast of the conv trunks (default: {d.bf16})")
    a.add_argument("--out", default="reports/logs/ablation", help="output folder (default: reports/logs/ablation)")
    a.add_argument("--report-only", action="store_true",
                   help="train nothing; redraw the figure and table from the runs already in --out")
    a.set_defaults(func=cmd_ablate)


def config_from_args(args) -> AblationConfig:
    """AblationConfig from the CLI arguments (ValueError on bad values)."""
    from ..reproduce.ablation.runs import AblationConfig

    return AblationConfig(course=args.course, obs_mode=args.obs, schemes=tuple(args.schemes),
                          seeds=tuple(args.seeds), total_env_steps=args.steps, num_envs=args.envs,
                          horizon_steps=args.horizon, eval_every_updates=args.eval_every,
                          eval_episodes=args.eval_episodes, eval_seed=args.eval_seed, torch_threads=args.threads,
                          bf16=args.bf16)


def cmd_ablate(args) -> int:
    from ..reproduce.ablation.report import write_report
    from ..reproduce.ablation.runs import run_ablation

    out = Path(args.out)
    if args.report_only:
        if not out.is_dir():
            raise ValueError(f"--report-only: no such ablation folder: {out}")
    else:
        cfg = config_from_args(args)
        print(f"ablation: {len(cfg.schemes)} scheme(s) x {len(cfg.seeds)} seed(s), {cfg.total_env_steps:,} env steps "
              f"({cfg.num_updates} updates) each, on {cfg.course} ({cfg.obs_mode}) -> {out}", flush=True)
        run_ablation(cfg, out, log=lambda s: print(s, flush=True))
    paths = write_report(out)
    print((out / "ablation.md").read_text(), end="")
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0
