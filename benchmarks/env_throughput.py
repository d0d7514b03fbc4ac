"""Env throughput: SCAN env steps/s including rendering, onboard detection, rewards and resets.

One env (``ScanNavEnv``), the native vector env of 16 (``ScanNavVectorEnv``,
one batched kernel call per step for all 16), and the procgen vector env of 16
(``ProcgenVectorEnv``: every sub-env on its own generated course from a pool of
64 refreshed every 16 episodes, a course drawn at every reset; issue 14 asks for
>= 70% of the single-course vector env), and the same without pool refreshes
(the env's cost without course generation), on 2 cores. Actions are random
(as early in training), so episodes end and reset often. The last line printed
is one JSON object.

    python benchmarks/env_throughput.py [--quick] [--course static] [--obs rgbd]
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "2")

import numpy as np  # noqa: E402

from scannav.env.scan_env import ScanNavEnv  # noqa: E402
from scannav.benchinfo import cpu_model  # noqa: E402
from scannav.env.vector_env import ScanNavVectorEnv  # noqa: E402


def bench_single(course, obs, seconds, rng):
    env = ScanNavEnv(course, obs_mode=obs)
    env.reset(seed=0)
    acts = rng.uniform(-1, 1, (1024, 3)).astype(np.float32)
    acts[:, 0] = np.abs(acts[:, 0])  # mostly forward, like a policy that learned to fly
    for k in range(20):
        _, _, term, trunc, _ = env.step(acts[k])
        if term or trunc:
            env.reset()
    steps, episodes = 0, 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, term, trunc, _ = env.step(acts[steps % len(acts)])
        steps += 1
        if term or trunc:
            env.reset()
            episodes += 1
    dt = time.perf_counter() - t0
    return steps / dt, episodes


def bench_vector(course, obs, n, seconds, rng, refresh_every=None):
    if course == "procgen":
        from scannav.env.procgen_env import ProcgenEnvConfig, ProcgenVectorEnv

        pcfg = ProcgenEnvConfig() if refresh_every is None else ProcgenEnvConfig(refresh_every_episodes=refresh_every)
        venv = ProcgenVectorEnv(n, obs_mode=obs, procgen=pcfg)  # a pool of 64 courses
    else:
        venv = ScanNavVectorEnv(course, num_envs=n, obs_mode=obs)
    venv.reset(seed=0)
    acts = rng.uniform(-1, 1, (256, n, 3))
    acts[..., 0] = np.abs(acts[..., 0])
    for k in range(5):
        venv.step(acts[k])
    calls, episodes = 0, 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, term, trunc, _ = venv.step(acts[calls % len(acts)])
        episodes += int((term | trunc).sum())
        calls += 1
    dt = time.perf_counter() - t0
    return calls * n / dt, episodes


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="short run (under 30 s)")
    p.add_argument("--course", default="static")
    p.add_argument("--obs", default="rgbd", choices=["depth", "rgb", "rgbd"])
    p.add_argument("--envs", type=int, default=16)
    args = p.parse_args()
    seconds = 4.0 if args.quick else 20.0
    rng = np.random.default_rng(0)
    sps_1, ep_1 = bench_single(args.course, args.obs, seconds, rng)
    sps_n, ep_n = bench_vector(args.course, args.obs, args.envs, seconds, rng)
    sps_p, ep_p = bench_vector("procgen", args.obs, args.envs, seconds, rng)
    # The same pool, refreshed only every 10^9 episodes: the env's own cost, without course generation
    # (random actions end an episode every ~10 steps, 10x more often than a policy that flies).
    sps_f, ep_f = bench_vector("procgen", args.obs, args.envs, seconds, rng, refresh_every=10**9)
    print(f"ScanNavEnv (1 env)            : {sps_1:9.0f} steps/s  ({ep_1} episodes ended)")
    print(f"ScanNavVectorEnv ({args.envs} envs)     : {sps_n:9.0f} steps/s  ({ep_n} episodes ended)")
    print(f"ProcgenVectorEnv ({args.envs} envs)     : {sps_p:9.0f} steps/s  ({ep_p} episodes ended), "
          f"{sps_p / sps_n:.0%} of the single-course vector env (target >= 70%)")
    print(f"  same, pool not refreshed    : {sps_f:9.0f} steps/s  ({ep_f} episodes ended), {sps_f / sps_n:.0%}")
    print(json.dumps({
        "course": args.course, "obs_mode": args.obs, "num_envs": args.envs,
        "steps_per_s_1": round(sps_1, 1), f"steps_per_s_{args.envs}": round(sps_n, 1),
        "steps_per_s_16": round(sps_n, 1) if args.envs == 16 else None,
        "episodes_1": ep_1, "episodes_vec": ep_n, "seconds_per_measurement": seconds,
        "procgen_steps_per_s": round(sps_p, 1), "procgen_episodes": ep_p,
        "procgen_vs_vector": round(sps_p / sps_n, 3),
        "procgen_fixed_pool_steps_per_s": round(sps_f, 1), "procgen_fixed_pool_vs_vector": round(sps_f / sps_n, 3),
        "cpu_count": os.cpu_count(), "machine": cpu_model(),
    }))


if __name__ == "__main__":
    main()
