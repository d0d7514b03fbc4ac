"""Scale-out throughput: training env-steps/s of the local backend and of the Ray backend with 1 and 2 workers.

Three trainers on the same course and observations, each worker (and the local run) with K envs and
horizon T, the learner on the CPU with one torch thread:

* ``local``: :class:`~scannav.agent.trainer.Trainer` on one ScanNavVectorEnv of K envs in this process;
* ``ray_1``: the Ray backend with 1 worker of K envs (the same batch: ``ray_overhead = ray_1 / local``
  is what the actor, the object store and the transfers cost);
* ``ray_2``: 2 workers of K envs each (batch 2·K·T), on a local Ray instance with 2 CPUs.

Each gets one warm-up update (JIT, oneDNN, Ray workers), then ``--updates`` timed updates, **interleaved
round by round** (local, ray_1, ray_2, local, ...) so that the background load of the shared machine hits
all three alike. Per update the trainer's own timers split rollout and update: the learner's samples/s is
N·K·T / update seconds, summed over every timed update of the three; each worker's rollout steps/s is its
K·T steps over the seconds its ``collect`` took inside the actor.

Projection to N nodes (one worker of K envs per node), from those measured figures. Synchronous PPO, as
implemented: an update waits for the slowest worker, then learns, so per update::

    t(N) = T·K / w  +  o  +  N·K·T·B / bw  +  N·K·T / L          steps/s(N) = N·K·T / t(N)

with w the measured rollout steps/s of a worker that has the machine to itself (ray_1's), L the
learner's samples/s, o the measured per-update Ray overhead (ray_1's collect time minus its worker's
rollout time: weights broadcast, request, result hand-over through the local object store), B the bytes
of one step's observation (RGB-D: 64·64·3 uint8 + 64·64 float32 = 28,672 B) and bw the bandwidth into
the learner's node (``--network-gbit``, default 10). As N grows, steps/s(N) tends to
1 / (B/bw + 1/L): with a CPU learner L is far below bw/B (10 Gbit/s carries ~43,600 RGB-D steps/s),
so **the learner is the bound**; a learner faster than bw/B would move the bound to the network. The
model assumes every node as fast as this one, a fixed o, and no overlap of rollout and learning (an
asynchronous pipeline would reach min(N·w, L, bw/B)).

Ray runs with a throw-away auth token (RAY_AUTH_TOKEN), so nothing is written to ~/.ray. The 1-minute
load average is recorded before and after. The last line printed is one JSON object.

    python benchmarks/scale_throughput.py [--quick] [--course static] [--obs rgbd] [--envs-per-worker 8]
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import sys
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
# Token auth is on by default in Ray 2.60; a throw-away token keeps ~/.ray untouched (set before Ray loads).
os.environ.setdefault("RAY_AUTH_MODE", "token")
os.environ.setdefault("RAY_AUTH_TOKEN", secrets.token_hex(32))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from scannav.agent.config import PPOConfig, RayConfig, TrainConfig  # noqa: E402
from scannav.agent.trainer import Trainer  # noqa: E402
from scannav.benchinfo import cpu_model  # noqa: E402
from scannav.env.config import EnvConfig  # noqa: E402
from scannav.env.vector_env import ScanNavVectorEnv  # noqa: E402

PROJECT_NODES = (1, 2, 4, 8, 16, 32, 64)


def _load() -> float:
    return os.getloadavg()[0]


class Run:
    """One trainer and the sums of its timed updates."""

    def __init__(self, name: str, trainer: Trainer) -> None:
        self.name, self.trainer = name, trainer
        self.steps = 0
        self.wall_s = self.update_s = self.rollout_s = 0.0
        self.worker_rates: list[list[float]] = []
        self.overheads: list[float] = []

    def update(self, timed: bool) -> None:
        metrics: dict[str, float] = {}
        step0, t0 = self.trainer.global_step, time.perf_counter()
        self.trainer.train(num_updates=1, callback=metrics.update, final_checkpoint=False)
        if not timed:
            return
        self.wall_s += time.perf_counter() - t0
        self.steps += self.trainer.global_step - step0
        self.update_s += metrics["charts/update_s"]
        self.rollout_s += metrics["charts/rollout_s"]
        rates = [v for k, v in sorted(metrics.items()) if k.startswith("ray/worker")]
        if rates:
            self.worker_rates.append(rates)
            self.overheads.append(metrics["ray/overhead_s"])

    def stats(self) -> dict[str, float]:
        out = {"steps_per_s": self.steps / self.wall_s, "env_steps": self.steps, "wall_s": self.wall_s,
               "rollout_s": self.rollout_s, "update_s": self.update_s}
        if self.worker_rates:
            out["worker_steps_per_s"] = [float(np.mean(r)) for r in zip(*self.worker_rates)]
            out["overhead_s_per_update"] = float(np.mean(self.overheads))
        return out


def project(nodes: int, k: int, t: int, worker_sps: float, learner_sps: float, overhead_s: float,
            bytes_per_step: int, network_bytes_per_s: float) -> float:
    """steps/s of N nodes under the synchronous model of the module doc."""
    samples = nodes * k * t
    per_update = t * k / worker_sps + overhead_s + samples * bytes_per_step / network_bytes_per_s + samples / learner_sps
    return samples / per_update


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="small sizes, under 90 s (CI smoke and README figures)")
    p.add_argument("--course", default="static")
    p.add_argument("--obs", default="rgbd", choices=["depth", "rgb", "rgbd"])
    p.add_argument("--envs-per-worker", type=int, default=None, help="K (default: 8; --quick: 4)")
    p.add_argument("--horizon", type=int, default=None, help="T (default: 64; --quick: 32)")
    p.add_argument("--epochs", type=int, default=None, help="PPO epochs (default: 4; --quick: 2)")
    p.add_argument("--updates", type=int, default=None, help="timed updates per trainer (default: 4; --quick: 2)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--network-gbit", type=float, default=10.0, help="bandwidth into the learner's node for the "
                   "projection, Gbit/s (default: 10)")
    args = p.parse_args(argv)
    k = args.envs_per_worker or (4 if args.quick else 8)
    t = args.horizon or (32 if args.quick else 64)
    epochs = args.epochs or (2 if args.quick else 4)
    updates = args.updates or (2 if args.quick else 4)

    import ray

    from scannav.agent.ray_backend import RayRolloutCollector

    t_start, load_before = time.perf_counter(), _load()
    torch.set_num_threads(1)
    env_cfg = EnvConfig(obs_mode=args.obs)
    cfg = TrainConfig(seed=args.seed, total_env_steps=10**12, torch_threads=1, checkpoint_every_updates=0,
                      ppo=PPOConfig(horizon_steps=t, update_epochs=epochs, num_minibatches=4))
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    collectors = []
    try:
        local = Run("local", Trainer(ScanNavVectorEnv(args.course, num_envs=k, config=env_cfg), cfg))
        runs_ = [local]
        for n in (1, 2):
            col = RayRolloutCollector(args.course, env_cfg, cfg,
                                      RayConfig(workers=n, envs_per_worker=k, worker_cpus=0.5))
            collectors.append(col)
            runs_.append(Run(f"ray_{n}", Trainer(None, cfg, collector=col)))
        setup_s = time.perf_counter() - t_start
        for r in runs_:
            r.update(timed=False)
        for _ in range(updates):
            for r in runs_:
                r.update(timed=True)
    finally:
        for col in collectors:
            col.close()
        ray.shutdown()
    s = {r.name: r.stats() for r in runs_}
    learner = sum(r.steps for r in runs_) / sum(r.update_s for r in runs_)
    worker_sps = float(s["ray_1"]["worker_steps_per_s"][0])
    overhead = s["ray_1"]["overhead_s_per_update"]
    obs_bytes = {"depth": 64 * 64 * 4, "rgb": 64 * 64 * 3, "rgbd": 64 * 64 * 7}[args.obs]
    bw = args.network_gbit * 1e9 / 8
    projection = {str(n): round(project(n, k, t, worker_sps, learner, overhead, obs_bytes, bw), 1)
                  for n in PROJECT_NODES}
    bound = 1.0 / (obs_bytes / bw + 1.0 / learner)
    result = {
        "benchmark": "scale_throughput", "cpu": cpu_model(), "cores": os.cpu_count(),
        "load_1min_before": round(load_before, 2), "load_1min_after": round(_load(), 2),
        "course": args.course, "obs": args.obs, "envs_per_worker": k, "horizon": t, "epochs": epochs,
        "timed_updates": updates, "torch_threads": 1, "learner_device": "cpu",
        "local_steps_per_s": round(s["local"]["steps_per_s"], 1),
        "ray_1_steps_per_s": round(s["ray_1"]["steps_per_s"], 1),
        "ray_2_steps_per_s": round(s["ray_2"]["steps_per_s"], 1),
        "ray_overhead": round(s["ray_1"]["steps_per_s"] / s["local"]["steps_per_s"], 3),
        "learner_samples_per_s": round(learner, 1),
        "worker_steps_per_s": {"ray_1": [round(x, 1) for x in s["ray_1"]["worker_steps_per_s"]],
                               "ray_2": [round(x, 1) for x in s["ray_2"]["worker_steps_per_s"]]},
        "ray_overhead_s_per_update": round(overhead, 4),
        "projection_steps_per_s": projection,
        "projection_model": "t(N) = T*K/w + o + N*K*T*B/bw + N*K*T/L; steps/s = N*K*T/t(N) -> 1/(B/bw + 1/L)",
        "projection_worker_steps_per_s": round(worker_sps, 1), "network_gbit": args.network_gbit,
        "bound_steps_per_s": round(bound, 1), "bound": "learner" if 1.0 / learner > obs_bytes / bw else "network",
        "network_steps_per_s": round(bw / obs_bytes, 1),
        "bytes_per_step": obs_bytes, "learner_ingest_MB_per_s_at_bound": round(bound * obs_bytes / 1e6, 2),
        "setup_s": round(setup_s, 1), "total_s": round(time.perf_counter() - t_start, 1),
    }
    for name in ("local", "ray_1", "ray_2"):
        r = s[name]
        print(f"{name:6s} {r['steps_per_s']:8.1f} env-steps/s  (rollout {r['rollout_s']:.2f} s, "
              f"update {r['update_s']:.2f} s over {updates} updates)", file=sys.stderr)
    print(f"learner {learner:.1f} samples/s; a lone worker's rollout steps/s {worker_sps:.1f}; Ray overhead "
          f"{overhead * 1e3:.0f} ms/update; projection {projection}", file=sys.stderr)
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
