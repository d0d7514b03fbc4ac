"""``scannav eval | plot | play``: success table, learning curves, videos and 3-D maps (paper §4.3, §5).

Every command checks its input before writing anything (the run or checkpoint
exists and fits the env, the courses load), stages its outputs in a temp
folder and moves them into ``out/<command>/<run-name>/`` (or ``--out``) at the
end, then prints that folder. Bad input exits non-zero with a message naming
the problem (``scannav.cli.main`` turns the ValueError into exit status 2).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..env.config import OBS_MODES
from ..threads import single_env_threads
from ._common import resolve_run_path

DEFAULT_COURSE = "static"


def _load(args, obs_mode_for_untrained: str):
    """The policy named by ``args.run`` / ``args.untrained``."""
    from ..agent.inference import load_policy, random_init_policy
    from ..env.scan_env import make_spaces
    from ..eval.evaluate import eval_env_config

    if args.untrained or args.run == "untrained":
        obs_space, act_space = make_spaces(eval_env_config(None, obs_mode_for_untrained))
        return random_init_policy(obs_space, act_space, seed=args.seed)
    if not args.run:
        raise ValueError("give a run folder, run name, checkpoint file or 'untrained' (or --untrained)")
    return load_policy(resolve_run_path(args.run, args.runs_dir))


# --------------------------------------------------------------------------- eval

def cmd_eval(args) -> int:
    from ..agent.inference import random_init_policy
    from ..eval.evaluate import evaluate_to_folder, policy_env_config, policy_envs, run_course

    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    if args.trajectories < 0:
        raise ValueError(f"--trajectories must be >= 0, got {args.trajectories}")
    single_env_threads()
    policy = _load(args, args.obs_mode or "rgbd")
    courses = args.course or [run_course(policy) or DEFAULT_COURSE]
    envs = policy_envs(policy, courses, policy_env_config(policy, args.obs_mode, args.max_steps))
    untrained = None
    if args.compare_untrained and policy.name != "untrained":
        untrained = random_init_policy(envs[0].observation_space, envs[0].action_space, seed=args.seed)
    out = Path(args.out) if args.out else Path("out") / "eval" / policy.name
    evaluate_to_folder(policy, envs, args.episodes, args.seed, out, untrained=untrained, stochastic=args.stochastic,
                       trajectories=args.trajectories)
    print((out / "results.md").read_text())
    print(f"results written to {out.resolve()}/")
    return 0


# --------------------------------------------------------------------------- plot

def cmd_plot(args) -> int:
    from ..eval.evaluate import staged_output
    from ..eval.learning_curves import plot_learning_curves, read_run

    if args.window is not None and args.window < 1:
        raise ValueError(f"--window must be >= 1, got {args.window}")
    curves = [read_run(resolve_run_path(r, args.runs_dir)) for r in args.runs]
    name = curves[0].name if len(curves) == 1 else "+".join(c.name for c in curves)[:80]
    out = Path(args.out) if args.out else Path("out") / "plot" / name
    with staged_output(out) as tmp:
        plot_learning_curves(curves, tmp / "learning_curves.png", args.window)
    n = sum(len(c.global_step) for c in curves)
    print(f"learning curves of {len(curves)} run(s), {n} episodes, written to {(out / 'learning_curves.png').resolve()}")
    return 0


# --------------------------------------------------------------------------- play

def cmd_play(args) -> int:
    from ..eval.evaluate import make_eval_env, policy_env_config, run_course
    from ..eval.video import play_to_folder

    if args.fps <= 0:
        raise ValueError(f"--fps must be > 0, got {args.fps}")
    if args.map3d and not args.voxel > 0:
        raise ValueError(f"--voxel must be > 0, got {args.voxel}")
    single_env_threads()
    policy = _load(args, "rgbd")
    course = args.course or run_course(policy) or DEFAULT_COURSE
    # Record RGB and depth for the video whatever the policy reads; it is fed only its own keys.
    cfg = policy_env_config(policy, "rgbd", args.max_steps)
    env = make_eval_env(course, cfg, render_mode="rgb_array")
    policy.check_compatible(env.observation_space, allow_extra_keys=True)
    out = Path(args.out) if args.out else Path("out") / "play" / policy.name
    rec, written = play_to_folder(policy, env, args.seed, out, stochastic=args.stochastic, fmt=args.format,
                                  fps=args.fps, map3d_voxel_m=args.voxel if args.map3d else None)
    outcome = "success" if rec.success else "crash" if rec.crash else "collision" if rec.collision else "timeout"
    print(f"{env.course.name}: {policy.name} flew {rec.length} steps ({outcome}), return {rec.ret:.2f}")
    print(f"wrote {', '.join(written)} to {out.resolve()}/")
    return 0


# --------------------------------------------------------------------------- registration

def _policy_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", nargs="?", help="run folder, run name under --runs-dir, checkpoint file, or 'untrained'")
    p.add_argument("--untrained", action="store_true", help="use a randomly initialised (untrained) policy")
    p.add_argument("--seed", type=int, default=0, help="episode k uses seed SEED+k; also the untrained init seed")
    p.add_argument("--out", help="output folder (default: out/<command>/<run-name>)")
    p.add_argument("--max-steps", type=int, help="episode step limit (default: the env's)")
    p.add_argument("--stochastic", action="store_true", help="sample actions (mean + std * noise) instead of the mean")
    p.add_argument("--runs-dir", default="runs", help="where run names are looked up (default: runs)")


def cmd_watch(args) -> int:
    from ..eval.watch import WatchConfig, watch, watch_once

    single_env_threads()
    run_dir = resolve_run_path(args.run, args.runs_dir)
    cfg = WatchConfig(episodes=args.episodes, seed=args.seed, every_s=args.every, keep_above=args.keep_above,
                      procgen_difficulty=args.procgen_difficulty)
    if args.once:
        row = watch_once(run_dir, cfg)
        print(row if row is not None else f"{run_dir}: no new checkpoint")
        return 0
    try:
        watch(run_dir, cfg, until_step=args.until_step, log=lambda m: print(m, flush=True))
    except KeyboardInterrupt:
        pass
    return 0


def register(sub) -> None:
    """Add ``eval``, ``plot``, ``play`` and ``watch`` to the ``scannav`` sub-command parser."""
    w = sub.add_parser("watch", help="evaluate a training run's new checkpoints from the course start (evals.csv)")
    w.add_argument("run", help="run folder or run name under --runs-dir")
    w.add_argument("--episodes", type=int, default=20, help="episodes per checkpoint (default: 20)")
    w.add_argument("--seed", type=int, default=10_000, help="first episode seed (default: 10000)")
    w.add_argument("--every", type=float, default=120.0, help="seconds between looks (default: 120)")
    w.add_argument("--keep-above", type=float, default=None, metavar="RATE",
                   help="copy every checkpoint whose success from the start is >= RATE (0-1) into <run>/kept/, "
                        "out of the trainer's rotation (default: keep none)")
    w.add_argument("--until-step", type=int, help="stop after a checkpoint at or past this env step")
    w.add_argument("--procgen-difficulty", type=float, default=0.5,
                   help="a procgen run is evaluated on --episodes validation courses (generator seeds from "
                        "2,000,000, one episode each) of this difficulty (default: 0.5)")
    w.add_argument("--once", action="store_true", help="evaluate the newest checkpoint once and exit")
    w.add_argument("--runs-dir", default="runs", help="where run names are looked up (default: runs)")
    w.set_defaults(func=cmd_watch)

    e = sub.add_parser("eval", help="success rate from the course start (paper Table 1) and trajectory figures")
    _policy_args(e)
    e.add_argument("--course", action="append",
                   help="static, dynamic, unknown, tiny, corridor or a YAML path; repeat for several rows "
                        f"(default: the run's course, else {DEFAULT_COURSE})")
    e.add_argument("--episodes", type=int, default=100, help="episodes per course (default: 100)")
    e.add_argument("--obs-mode", choices=OBS_MODES, help="env observation mode (default: the policy's)")
    e.add_argument("--trajectories", type=int, default=0, metavar="N",
                   help="write top-view and XY/XZ/YZ figures of the first N episodes per course")
    e.add_argument("--compare-untrained", action="store_true",
                   help="also fly a random-init policy and draw untrained next to trained (Figures 11-16)")
    e.set_defaults(func=cmd_eval)

    p = sub.add_parser("plot", help="learning curves of one or more runs (episodes.csv)")
    p.add_argument("runs", nargs="+", help="run folders or names under --runs-dir (several: seeds overlaid)")
    p.add_argument("--out", help="output folder (default: out/plot/<run-name>)")
    p.add_argument("--window", type=int, help="rolling-mean window in episodes (default: ~5%% of the episodes)")
    p.add_argument("--runs-dir", default="runs", help="where run names are looked up (default: runs)")
    p.set_defaults(func=cmd_plot)

    v = sub.add_parser("play", help="fly one episode and write a video (RGB, depth, top view, rewards)")
    _policy_args(v)
    v.add_argument("--course", help=f"course name or YAML path (default: the run's course, else {DEFAULT_COURSE})")
    v.add_argument("--format", choices=("mp4", "gif"), default="mp4", help="video format (default: mp4)")
    v.add_argument("--fps", type=float, default=4.0, help="frames per second (default: 4, one per action)")
    v.add_argument("--map3d", action="store_true", help="also write the fused-depth 3-D map (PLY, HTML, PNG)")
    v.add_argument("--voxel", type=float, default=0.1, help="3-D map voxel size in metres (default: 0.1)")
    v.set_defaults(func=cmd_play)
