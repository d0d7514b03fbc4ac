"""``make demo``: fly the static and dynamic courses and write what a researcher wants to see.

With shipped policies (``scannav/policies/<course>.pt``) it flies SCAN from
the course start; until they exist it flies the scripted route-following
oracle (ground-truth pose, no images) and says so.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .env.config import EnvConfig
from .env.scan_env import ScanNavEnv
from .env.starts import StartConfig
from .eval.episodes import fly_episode, oracle_policy
from .eval.trajectory_plots import plot_planes, plot_top_view

POLICY_DIR = Path(__file__).parent / "policies"


def _policy_for(env: ScanNavEnv, course: str):
    ckpt = POLICY_DIR / f"{course}.pt"
    if ckpt.exists():
        from .agent.inference import load_policy_fn  # shipped with the trained policies

        return load_policy_fn(ckpt, env), f"SCAN policy {ckpt.name}"
    return oracle_policy(env), "scripted route follower (no trained policy shipped yet)"


def run_demo(out_dir: str = "out/demo", episodes: int = 10, seed: int = 0, courses=("static", "dynamic")) -> int:
    """Fly each course ``episodes`` times from the start and write the success table and figures."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for course in courses:
        t0 = time.perf_counter()
        env = ScanNavEnv(course, config=EnvConfig(start=StartConfig(mode="D")))
        policy, who = _policy_for(env, course)
        recs = [fly_episode(env, policy, seed=seed + k) for k in range(episodes)]
        wall = time.perf_counter() - t0
        succ = np.mean([r.success for r in recs])
        rows.append((course, who, succ, np.mean([r.crash for r in recs]), np.mean([r.collision for r in recs]),
                     np.mean([r.ret for r in recs]), np.mean([r.length for r in recs]), wall))
        best = next((r for r in recs if r.success), recs[0])
        plot_top_view(env.course, [(f"{course}: {who}", best.path_world_m)], out / f"{course}_top.png")
        plot_planes(env.course, [(who, best.path_world_m)], out / f"{course}_planes.png")
    lines = ["| course | controller | success | crash | onboard collision | mean return | mean steps |",
             "|---|---|---|---|---|---|---|"]
    for c, who, s, cr, co, ret, ln, _ in rows:
        lines.append(f"| {c} | {who} | {s:.0%} | {cr:.0%} | {co:.0%} | {ret:.2f} | {ln:.0f} |")
    table = "\n".join(lines)
    (out / "success_table.md").write_text(table + "\n")
    print(table)
    print(f"\nfigures and table written to {out.resolve()}/")
    return 0
