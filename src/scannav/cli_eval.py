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

import numpy as np

from .env.config import OBS_MODES
from .threads import single_env_threads

DEFAULT_COURSE = "static"


def resolve_run_path(arg: str, runs_dir: str | Path = "runs") -> Path:
    """``arg`` as a path, else ``<runs_dir>/<arg>``; CheckpointError naming both if neither exists."""
    from .runs import CheckpointError

    p = Path(arg)
    if p.exists():
        return p
    q = Path(runs_dir) / arg
    if q.exists():
        return q
    raise CheckpointError(f"no such run or checkpoint: {arg!r} (looked for {p} and {q})")


def _run_course(policy) -> str | None:
    rc = policy.run_config or {}
    c = rc.get("course", (rc.get("env") or {}).get("course") if isinstance(rc.get("env"), dict) else None)
    return c if isinstance(c, str) else None


def _load(args, obs_mode_for_untrained: str):
    """The policy named by ``args.run`` / ``args.untrained``."""
    from .agent.inference import load_policy, random_init_policy
    from .env.scan_env import make_spaces
    from .eval.evaluate import eval_env_config

    if args.untrained or args.run == "untrained":
        obs_space, act_space = make_spaces(eval_env_config(None, obs_mode_for_untrained))
        return random_init_policy(obs_space, act_space, seed=args.seed)
    if not args.run:
        raise ValueError("give a run folder, run name, checkpoint file or 'untrained' (or --untrained)")
    return load_policy(resolve_run_path(args.run, args.runs_dir))


def _policy_fn(policy, stochastic: bool, seed: int):
    return policy.policy_fn(deterministic=not stochastic,
                            rng=np.random.default_rng(seed) if stochastic else None)


# --------------------------------------------------------------------------- eval

def cmd_eval(args) -> int:
    from tqdm import tqdm

    from .agent.inference import random_init_policy
    from .eval.evaluate import (evaluate, make_eval_env, policy_env_config, staged_output, write_comparison_figures,
                                write_results, write_trajectory_figures)

    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    if args.trajectories < 0:
        raise ValueError(f"--trajectories must be >= 0, got {args.trajectories}")
    single_env_threads()
    policy = _load(args, args.obs_mode or "rgbd")
    courses = args.course or [_run_course(policy) or DEFAULT_COURSE]
    cfg = policy_env_config(policy, args.obs_mode, args.max_steps)
    envs = []
    for c in dict.fromkeys(courses):  # build every env first: an unknown course fails before any flight
        env = make_eval_env(c, cfg)
        policy.check_compatible(env.observation_space)
        envs.append(env)
    controllers = [(policy.name, policy)]
    if args.compare_untrained and policy.name != "untrained":
        controllers.append(("untrained", random_init_policy(envs[0].observation_space, envs[0].action_space,
                                                            seed=args.seed)))
    out = Path(args.out) if args.out else Path("out") / "eval" / policy.name
    keep = max(args.trajectories, 1 if len(controllers) > 1 else 0)
    results = []
    with staged_output(out) as tmp, tqdm(total=args.episodes * len(envs) * len(controllers), desc="eval",
                                         unit="ep", dynamic_ncols=True) as bar:
        for env in envs:
            recs = {}
            for name, pol in controllers:
                bar.set_postfix_str(f"{env.course.name} / {name}")
                res, recs[name] = evaluate(env, _policy_fn(pol, args.stochastic, args.seed), args.episodes,
                                           args.seed, name, keep_records=keep, progress=bar)
                results.append(res)
            if args.trajectories:
                for name, _ in controllers:
                    write_trajectory_figures(env.course, recs[name][:args.trajectories], tmp, name)
            if len(controllers) > 1:
                write_comparison_figures(env.course, recs["untrained"][0], recs[policy.name][0], tmp, policy.name)
        write_results(results, tmp)
    print((out / "results.md").read_text())
    print(f"results written to {out.resolve()}/")
    return 0


# --------------------------------------------------------------------------- plot

def cmd_plot(args) -> int:
    from .eval.evaluate import staged_output
    from .eval.learning_curves import plot_learning_curves, read_run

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
    from tqdm import tqdm

    from .eval.evaluate import make_eval_env, policy_env_config, staged_output
    from .eval.video import episode_frames, fly_and_capture, write_video

    if args.fps <= 0:
        raise ValueError(f"--fps must be > 0, got {args.fps}")
    if args.map3d and not args.voxel > 0:
        raise ValueError(f"--voxel must be > 0, got {args.voxel}")
    single_env_threads()
    policy = _load(args, "rgbd")
    course = args.course or _run_course(policy) or DEFAULT_COURSE
    # Record RGB and depth for the video whatever the policy reads; it is fed only its own keys.
    cfg = policy_env_config(policy, "rgbd", args.max_steps)
    env = make_eval_env(course, cfg, render_mode="rgb_array")
    policy.check_compatible(env.observation_space, allow_extra_keys=True)
    out = Path(args.out) if args.out else Path("out") / "play" / policy.name
    stem = f"{env.course.name}_{policy.name}_seed{args.seed}"
    fn = _policy_fn(policy, args.stochastic, args.seed)
    with staged_output(out) as tmp:
        with tqdm(total=env.task.max_steps, desc=f"fly {env.course.name}", unit="step", dynamic_ncols=True) as bar:
            def stepping(obs, info):
                bar.update(1)
                return fn(obs, info)

            cap = fly_and_capture(env, stepping, seed=args.seed)
        rec = cap.record
        frames = episode_frames(cap, env.cfg.world.camera.max_range_m)
        video = write_video(frames, tmp / f"{stem}.{args.format}", fps=args.fps, fmt=args.format)
        written = [video.name]
        if args.map3d:
            from .eval.map3d import fuse_episode, write_map3d

            cloud = fuse_episode(rec, env.cfg.world.camera, args.voxel)
            written += [p.name for p in write_map3d(cloud, rec.path_world_m, tmp, f"{stem}_map3d",
                                                    f"{env.course.name}: {policy.name} (fused depth, "
                                                    f"{args.voxel:g} m voxels)")]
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
    from .eval.watch import WatchConfig, watch, watch_once

    single_env_threads()
    run_dir = resolve_run_path(args.run, args.runs_dir)
    cfg = WatchConfig(episodes=args.episodes, seed=args.seed, every_s=args.every, keep_above=args.keep_above)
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
