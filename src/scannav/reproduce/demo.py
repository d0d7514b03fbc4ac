"""``make demo``: fly the shipped SCAN policies through the static and dynamic courses.

For each course it loads the policy shipped for it (``scannav/policies/<course>.pt``,
trained from scratch with ``scannav train``, see REPORT.md), flies
``episodes`` episodes from the course start (start distribution D: a uniform
position in the start region), prints the success table, and writes the
table, the trajectory figures (top view and XY/XZ/YZ planes, untrained random
init next to trained) and one MP4 per course (RGB, depth, top view and the
reward terms). If a course has no shipped policy the scripted route-following
oracle (ground-truth pose, no images) flies it instead and the table says so.

Outputs are staged and moved into ``out_dir`` at the end; the paths are printed.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..eval.episodes import EpisodeRecord, fly_episode, oracle_policy
from ..eval.evaluate import make_eval_env, staged_output
from ..eval.trajectory_plots import plot_planes, plot_top_view
from ..policies import POLICY_DIR

DEMO_COURSES = ("static", "dynamic")


def _controller(course: str, policy_dir: Path):
    """(policy or None, label) for ``course``: the shipped policy if present."""
    ckpt = policy_dir / f"{course}.pt"
    if not ckpt.is_file():
        return None, "scripted route follower (no trained policy shipped)"
    from ..agent.inference import load_policy

    return load_policy(ckpt), f"SCAN {ckpt.name}"


def _env_for(course: str, policy, render_mode: str | None = None):
    from ..eval.evaluate import policy_env_config

    cfg = policy_env_config(policy, "rgbd", None) if policy is not None else None
    return make_eval_env(course, cfg, obs_mode="rgbd", render_mode=render_mode)


def _fly(env, fn, episodes: int, seed: int) -> list[EpisodeRecord]:
    return [fly_episode(env, fn, seed=seed + k) for k in range(episodes)]


def _row(course: str, who: str, recs: list[EpisodeRecord], wall_s: float) -> dict:
    return {"course": course, "controller": who, "success": np.mean([r.success for r in recs]),
            "crash": np.mean([r.crash for r in recs]), "collision": np.mean([r.collision for r in recs]),
            "timeout": np.mean([r.truncated for r in recs]), "ret": np.mean([r.ret for r in recs]),
            "steps": np.mean([r.length for r in recs]), "n": len(recs), "wall_s": wall_s}


def success_table(rows: list[dict]) -> str:
    """Markdown table of the demo rows."""
    lines = ["| course | controller | episodes | success | ground-truth crash | onboard collision | timeout "
             "| mean return | mean steps |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['course']} | {r['controller']} | {r['n']} | {r['success']:.0%} | {r['crash']:.0%} "
                     f"| {r['collision']:.0%} | {r['timeout']:.0%} | {r['ret']:.2f} | {r['steps']:.0f} |")
    return "\n".join(lines)


def run_demo(out_dir: str = "out/demo", episodes: int = 10, seed: int = 0, courses=DEMO_COURSES,
             video: bool = True, policy_dir: str | Path | None = None) -> int:
    """Fly each course ``episodes`` times from the start; write the table, figures and videos to ``out_dir``."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    from ..threads import single_env_threads

    single_env_threads()  # one env at a time: more threads only fight over the cores (scannav.threads)
    from ..agent.inference import random_init_policy
    from ..eval.video import episode_frames, fly_and_capture, write_video

    policy_dir = Path(policy_dir) if policy_dir is not None else POLICY_DIR
    out = Path(out_dir)
    rows, written = [], []
    with staged_output(out) as tmp:
        for course in courses:
            t0 = time.perf_counter()
            policy, who = _controller(course, policy_dir)
            env = _env_for(course, policy)
            fn = policy.policy_fn() if policy is not None else oracle_policy(env)
            recs = _fly(env, fn, episodes, seed)
            rows.append(_row(course, who, recs, time.perf_counter() - t0))
            best = next((r for r in recs if r.success), recs[0])
            paths = [(f"trained ({who})", best.path_world_m)]
            if policy is not None:
                untrained = random_init_policy(env.observation_space, env.action_space, seed=seed)
                paths.insert(0, ("untrained (random init)", fly_episode(env, untrained.policy_fn(), seed=seed)
                                 .path_world_m))
            plot_top_view(env.course, paths, tmp / f"{course}_top.png", title=f"{course}: start to goal")
            plot_planes(env.course, paths, tmp / f"{course}_planes.png")
            written += [f"{course}_top.png", f"{course}_planes.png"]
            if video:
                venv = _env_for(course, policy, render_mode="rgb_array")
                vfn = policy.policy_fn() if policy is not None else oracle_policy(venv)
                cap = fly_and_capture(venv, vfn, seed=seed)
                write_video(episode_frames(cap, venv.cfg.world.camera.max_range_m), tmp / f"{course}.mp4")
                written.append(f"{course}.mp4")
        table = success_table(rows)
        (tmp / "success_table.md").write_text(table + "\n")
        written.append("success_table.md")
    print(table)
    print(f"\nwrote {', '.join(written)}\n   to {out.resolve()}/")
    return 0
