"""Cost of the privileged teacher's labels (``scannav.agent.teacher``), per call and per safety query.

Flies a 16-env ``ProcgenVectorEnv`` (difficulty 0.7, generator stream 3) with the route follower's actions
plus Gaussian noise (std 0.5) and times, at every step, four unsafe-only ``RouteTeacher``: route labels,
nearest-safe labels, nearest-safe labels with the stall test (``stall_gain_m`` 0.3 m) and nearest-safe labels
judged over the movers' worst case (``mover_worst_case``, ``--imitate-movers either``); then the
127-candidate safety query of ``held_actions_clearance_m`` with and without the reach cutoff (``cutoff_m``) at
poses along generated courses. Prints the shares of unsafe (both ways of judging movers) and stalled states, the mean |label - flown action|
per dimension of each label kind and the times in milliseconds.
``--quick``: 40 steps and 40 poses instead of 150 and 200. The last line printed is one JSON object.

    python benchmarks/teacher_cost.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from scannav.agent.teacher import RouteTeacher, candidate_actions, held_actions_clearance_m  # noqa: E402
from scannav.benchinfo import cpu_model  # noqa: E402
from scannav.config import WorldConfig  # noqa: E402
from scannav.env.config import EnvConfig  # noqa: E402
from scannav.env.procgen_env import ProcgenEnvConfig, ProcgenVectorEnv  # noqa: E402
from scannav.eval.scripted import MoverAwareFollower  # noqa: E402
from scannav.world.procgen import generate_course  # noqa: E402
from scannav.world.world import WorldBatch  # noqa: E402


STALL_GAIN_M = 0.3
"""The stall test's gain threshold timed here (``RouteTeacher(stall_gain_m=)``, ``--imitate-stall 0.3``)."""


def label_costs(steps: int) -> dict:
    envs = ProcgenVectorEnv(16, config=EnvConfig(obs_mode="depth"), procgen=ProcgenEnvConfig(seed=3, difficulty=0.7))
    envs.reset(seed=1)
    route, near = RouteTeacher(envs, only_when_unsafe=True), RouteTeacher(envs, only_when_unsafe=True,
                                                                         label="nearest_safe")
    stall = RouteTeacher(envs, only_when_unsafe=True, label="nearest_safe", stall_gain_m=STALL_GAIN_M)
    rng, t_route, t_near, unsafe, d_route, d_near = np.random.default_rng(0), 0.0, 0.0, 0.0, [], []
    worst = RouteTeacher(envs, only_when_unsafe=True, label="nearest_safe", mover_worst_case=True)
    t_stall, t_worst = 0.0, 0.0
    for _ in range(steps):
        base, _ = route(np.zeros((16, 3), np.float32))
        a = np.clip(base + rng.normal(0.0, 0.5, (16, 3)), -1, 1).astype(np.float32)
        t0 = time.perf_counter()
        lab_r, w = route(a)
        t1 = time.perf_counter()
        lab_n, _ = near(a)
        t2 = time.perf_counter()
        stall(a)
        t3 = time.perf_counter()
        worst(a)
        t4 = time.perf_counter()
        t_worst += t4 - t3
        t_route, t_near, unsafe = t_route + t1 - t0, t_near + t2 - t1, unsafe + float(w.sum())
        t_stall += t3 - t2
        m = w > 0
        if m.any():
            d_route.append(float(np.abs(lab_r[m] - a[m]).mean()))
            d_near.append(float(np.abs(lab_n[m] - a[m]).mean()))
        envs.step(a)
    return {"route_label_ms_per_call": 1000 * t_route / steps, "nearest_safe_label_ms_per_call": 1000 * t_near / steps,
            "unsafe_share": unsafe / (16 * steps), "route_label_gap": float(np.mean(d_route)),
            "nearest_safe_label_gap": float(np.mean(d_near)),
            "stall_label_ms_per_call": 1000 * t_stall / steps, "stall_gain_m": STALL_GAIN_M,
            "stall_share": stall.counts["stalled"] / max(stall.counts["labels"], 1),
            "worst_case_label_ms_per_call": 1000 * t_worst / steps,
            "worst_case_unsafe_share": worst.counts["unsafe"] / max(worst.counts["labels"], 1)}


def query_costs(poses: int) -> dict:
    rng, grid, flight = np.random.default_rng(0), candidate_actions(), WorldConfig().flight
    times = {"full": 0.0, "cutoff": 0.0}
    per_course = max(1, poses // 10)
    for seed in range(10):
        course = generate_course(seed, 0.7)
        f = MoverAwareFollower(course, WorldBatch(course, WorldConfig(), 1), flight)
        for _ in range(per_course):
            pos = course.route_m[rng.integers(len(course.route_m))] + rng.normal(0.0, 0.3, 3)
            yaw = float(rng.uniform(-np.pi, np.pi))
            for key, cut in (("full", None), ("cutoff", 0.45)):
                t0 = time.perf_counter()
                held_actions_clearance_m(f, pos, yaw, grid, 3, cutoff_m=cut)
                times[key] += time.perf_counter() - t0
    n = 10 * per_course
    return {"candidates": len(grid), "query_full_ms": 1000 * times["full"] / n,
            "query_cutoff_ms": 1000 * times["cutoff"] / n}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="40 steps and 40 poses instead of 150 and 200")
    args = p.parse_args()
    out = {"benchmark": "teacher_cost", "cpu": cpu_model(), "quick": bool(args.quick)}
    out.update(label_costs(40 if args.quick else 150))
    out.update(query_costs(40 if args.quick else 200))
    print(f"labels for 16 envs: route {out['route_label_ms_per_call']:.1f} ms, nearest-safe "
          f"{out['nearest_safe_label_ms_per_call']:.1f} ms per call; unsafe share {out['unsafe_share']:.2f}; "
          f"|label - action| route {out['route_label_gap']:.3f}, nearest-safe {out['nearest_safe_label_gap']:.3f}")
    print(f"nearest-safe with the stall test ({out['stall_gain_m']} m): {out['stall_label_ms_per_call']:.1f} ms "
          f"per call; stalled share {out['stall_share']:.2f}")
    print(f"nearest-safe over the movers' worst case: {out['worst_case_label_ms_per_call']:.1f} ms per call; "
          f"unsafe share {out['worst_case_unsafe_share']:.2f}")
    print(f"{out['candidates']}-candidate safety query: {out['query_full_ms']:.2f} ms full, "
          f"{out['query_cutoff_ms']:.2f} ms with the reach cutoff ({out['cpu']})")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
