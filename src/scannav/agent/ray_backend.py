"""The Ray backend of ``scannav train``: rollout workers as Ray actors, the learner in the driver.

Only ``scannav train --backend ray`` (and code that asks for this module) imports Ray; the local
backend (:class:`~scannav.agent.rollout.RolloutCollector` in the trainer's process) never does.

Layout (one PPO update)::

    driver (learner)                                   worker i = RolloutWorker actor, i = 0..N-1
    ----------------                                   ------------------------------------------
    ray.put({weights, CSS table})  ── one object ──►   load weights and the CSS table
    request_i {noise RNG state, step, ...} ────────►   K envs (ScanNavVectorEnv / ProcgenVectorEnv)
                                                       + a CPU copy of the policy: collect T steps
    ray.get(worker 0), ray.get(worker 1), ... ◄─────   numpy rollout (T, K, ...), episodes, the CSS
    concatenate along the env axis in worker order     outcomes of its finished episodes, its RNG
    merge CSS outcomes in worker order                 state and its env state
    PPO update (cpu or cuda)

:class:`RayRolloutCollector` has the interface of :class:`~scannav.agent.rollout.RolloutCollector`
(``collect``, ``reset``, ``global_step``, ``state_dict``/``load_state_dict``), so the one
:class:`~scannav.agent.trainer.Trainer` runs both backends: checkpoints, ``--resume``,
TensorBoard, episodes.csv and the progress bar are the trainer's and unchanged.

Determinism and equivalence. Worker 0 draws its action noise from the trainer's own Generator
(its state travels with the request and comes back with the rollout); worker i > 0 from its own
Generator seeded with (seed, i), checkpointed. Horizon-mode resets give env j of worker i the seed
``seed + i*K + j``, as env ``i*K + j`` of a local run with N*K envs. Results are taken in worker
order, so they never depend on which worker finishes first. With one worker the rollouts, the
episodes and the weights after every update are bit-identical to the local backend with K envs
(tests/test_ray_backend.py). Observations travel as they are (uint8 RGB, float32 depth): nothing
is compressed on the wire, so the learner sees exactly what a local run sees.

The CSS table (paper §3.1.2) stays one table: the driver holds it and ships it with the weights;
each worker's envs start the rollout from it and record the (subset, return) outcomes of the
episodes they finish, which the driver then applies to its table in worker order, episode order
within a worker (``v_k <- (v_k + G) / 2`` each). During a rollout a worker sees its own outcomes,
not yet the other workers'. The reward scaler (``PPOConfig.normalize_reward``) is the driver's too:
workers return raw rewards. A procgen course stream (pool, curriculum) is per worker: worker i > 0
draws generator seeds from its own block of the stream (``CourseStream(first_k=...)``).

Faults. Every rollout returns the worker's full state (env state, episode sums, current
observations), which the driver keeps. If a worker dies (``ray.kill``, SIGKILL of its process, a
lost node), ``ray.get`` raises; the driver starts a new actor, hands it the state and RNG the lost
rollout started from, and collects that rollout again: the result is the one the dead worker
would have returned. If the driver dies, ``--resume`` continues from the last checkpoint, which
holds every worker's state.
"""

from __future__ import annotations

import sys
import time
import warnings
from typing import Any, Sequence

import numpy as np
import ray
import torch

from .config import RayConfig, TrainConfig
from .networks import ActorCritic
from .ray_worker import RemoteRolloutWorker
from .rollout import EpisodeRecord, Rollout

ACTOR_ERRORS = (ray.exceptions.RayActorError, ray.exceptions.ActorUnavailableError)
"""What ``ray.get`` raises when the actor that runs a rollout dies or cannot be reached."""


def connect(address: str | None, num_cpus: int | None = None) -> bool:
    """Make sure this process is connected to Ray; True if this call started a local instance.

    ``address`` None: start a local instance (``num_cpus`` CPUs, no dashboard); "auto" or "HOST:PORT":
    join a running cluster (``ray start --head`` ...). Already connected (e.g. a test's ``ray.init``): nothing.
    """
    if ray.is_initialized():
        return False
    if address is None:
        ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=True)
        return True
    ray.init(address=address, log_to_driver=True)
    return False




# ---------------------------------------------------------------------------------------------- the driver
def _pad_time(x: np.ndarray, t: int) -> np.ndarray:
    """``x`` (T, K, ...) padded with zeros to ``t`` steps (episode mode: workers run different lengths)."""
    if x.shape[0] == t:
        return x
    pad = np.zeros((t - x.shape[0], *x.shape[1:]), dtype=x.dtype)
    return np.concatenate([x, pad], axis=0)


class RayRolloutCollector:
    """N :class:`RolloutWorker` actors behind the :class:`~scannav.agent.rollout.RolloutCollector` interface.

    ``course``, ``env_cfg``, ``procgen``: what each worker's vector env flies (as
    :func:`scannav.reproduce.train.make_envs`). ``train``: the run's TrainConfig (reward terms, γ,
    network, bf16, seed). ``ray_cfg``: workers, envs per worker, address, CPUs and threads per worker.
    Connects to (or starts) Ray and starts the workers; :meth:`close` stops them all.
    """

    def __init__(self, course: str, env_cfg, train: TrainConfig, ray_cfg: RayConfig, procgen=None) -> None:
        from ..configio import config_to_dict
        from ..env.scan_env import make_spaces
        from ..env.starts import CSSTable
        from .normalize import RewardScaler

        self.course, self.env_cfg, self.procgen, self.train, self.ray_cfg = course, env_cfg, procgen, train, ray_cfg
        self.num_workers, self.envs_per_worker = ray_cfg.workers, ray_cfg.envs_per_worker
        self.num_envs = self.num_workers * self.envs_per_worker
        self.single_observation_space, self.single_action_space = make_spaces(env_cfg)
        self.reward_terms = tuple(train.reward_terms)
        self.scaler = RewardScaler(self.num_envs, train.ppo.gamma) if train.ppo.normalize_reward else None
        self.css = CSSTable(env_cfg.start.n_subsets)
        self.global_step = 0
        self._noise_rngs = [np.random.default_rng([train.seed, i]) for i in range(self.num_workers)]
        self._states: list[dict | None] = [None] * self.num_workers  # each worker's state after its last rollout
        self._send_state = [False] * self.num_workers
        self._pending_reset: int | None = None
        self._metrics: dict[str, float] = {}
        self.restarts = 0
        self.pause_s: dict[int, float] = {}
        """Seconds worker i sleeps at the start of its next rollout (fault tests only)."""
        self._spec_base = {
            "course": course, "env": config_to_dict(env_cfg),
            "procgen": None if procgen is None else config_to_dict(procgen),
            "num_envs": self.envs_per_worker, "num_workers": self.num_workers,
            "reward_terms": list(self.reward_terms), "gamma": train.ppo.gamma,
            "network": config_to_dict(train.network), "bf16": train.use_bf16(), "threads": ray_cfg.worker_threads,
        }
        self._owns_ray = connect(ray_cfg.address, ray_cfg.local_cpus)
        self.workers: list[Any] = [None] * self.num_workers
        self.worker_info: list[dict] = [{} for _ in range(self.num_workers)]
        try:
            self._check_resources()
            self._start_workers()
        except BaseException:
            self.close()
            raise

    # -------------------------------------------------------------- workers
    def _check_resources(self) -> None:
        have = float(ray.cluster_resources().get("CPU", 0.0))
        need = self.num_workers * self.ray_cfg.worker_cpus
        if need > have + 1e-9:
            raise ValueError(f"ray backend: {self.num_workers} workers x {self.ray_cfg.worker_cpus} CPU need {need:g} "
                             f"CPUs, the cluster has {have:g}: the actors would never be scheduled (use fewer "
                             "--workers, a fractional --worker-cpus, or add nodes)")

    def _make_actor(self, i: int):
        threads = str(self.ray_cfg.worker_threads)
        return RemoteRolloutWorker.options(
            num_cpus=self.ray_cfg.worker_cpus, max_restarts=0, scheduling_strategy="SPREAD",
            runtime_env={"env_vars": {"NUMBA_NUM_THREADS": threads, "OMP_NUM_THREADS": threads,
                                      "MKL_NUM_THREADS": threads}},
        ).remote({**self._spec_base, "index": i})

    def _start_workers(self) -> None:
        # Worker 0 first: it compiles (or loads) the numba cache on its node before the others read it
        # (numba's cache writes are atomic renames, so workers on other nodes cannot corrupt it either).
        self.workers[0] = self._make_actor(0)
        self.worker_info[0] = self._wait_ready(0)
        for i in range(1, self.num_workers):
            self.workers[i] = self._make_actor(i)
        for i in range(1, self.num_workers):
            self.worker_info[i] = self._wait_ready(i)
        print(f"ray backend: {self.num_workers} workers x {self.envs_per_worker} envs, pids "
              f"{[w['pid'] for w in self.worker_info]} on nodes {[w['node'] for w in self.worker_info]}",
              file=sys.stderr, flush=True)

    def _wait_ready(self, i: int) -> dict[str, Any]:
        """Worker ``i``'s :meth:`RolloutWorker.ready`, saying every 30 s what it waits for (CPUs, usually);
        TimeoutError after ``RayConfig.start_timeout_s``."""
        ref = self.workers[i].ready.remote()
        t0 = time.perf_counter()
        while True:
            done, _ = ray.wait([ref], timeout=30.0)
            if done:
                return ray.get(ref)
            waited = time.perf_counter() - t0
            free = ray.available_resources().get("CPU", 0.0)
            msg = (f"ray backend: worker {i} not started after {waited:.0f} s (it needs {self.ray_cfg.worker_cpus:g} "
                   f"CPU, the cluster has {free:g} free)")
            if waited >= self.ray_cfg.start_timeout_s:
                raise TimeoutError(msg)
            print(msg + "; still waiting", file=sys.stderr, flush=True)

    def _restart(self, i: int, why: BaseException) -> None:
        self.restarts += 1
        print(f"ray backend: worker {i} lost ({type(why).__name__}); restarting it and collecting its rollout "
              "again", file=sys.stderr, flush=True)
        try:
            ray.kill(self.workers[i], no_restart=True)
        except Exception:  # already gone
            pass
        self.workers[i] = self._make_actor(i)
        self.worker_info[i] = self._wait_ready(i)
        self._send_state[i] = True

    def close(self) -> None:
        """Stop every worker (and the local Ray instance if this collector started it)."""
        for i, w in enumerate(getattr(self, "workers", [])):
            if w is not None:
                try:
                    ray.kill(w, no_restart=True)
                except Exception:
                    pass
                self.workers[i] = None
        if getattr(self, "_owns_ray", False) and ray.is_initialized():
            ray.shutdown()
            self._owns_ray = False

    # -------------------------------------------------------------- the collector interface
    def reset(self, seed: int | None) -> None:
        """Reset every worker's envs at the next rollout (env j of worker i gets ``seed + i*K + j``)."""
        self._pending_reset = seed
        if self.scaler is not None:
            self.scaler.returns[:] = 0.0

    def _request(self, i: int, rng: np.random.Generator, horizon: int | None, max_steps: int) -> dict[str, Any]:
        seed = self._pending_reset
        return {"rng": (rng if i == 0 else self._noise_rngs[i]).bit_generator.state, "horizon": horizon,
                "max_steps": max_steps, "step0": self.global_step,
                "reset_seed": None if seed is None else seed + i * self.envs_per_worker,
                "state": self._states[i] if self._send_state[i] else None, "pause_s": self.pause_s.pop(i, 0.0)}

    def collect(self, model: ActorCritic, rng: np.random.Generator, horizon: int | None,
                max_steps: int = 10_000) -> tuple[Rollout, list[EpisodeRecord]]:
        """One rollout from every worker, merged in worker order (see module doc)."""
        t0 = time.perf_counter()
        if horizon is None and self.scaler is not None:
            self.scaler.returns[:] = 0.0  # episode mode resets every env (as the local collector does)
        weights = {k: v.detach().cpu().numpy() for k, v in model.state_dict().items()}
        bundle = ray.put({"weights": weights, "css": self.css.state_dict()})  # once per update, for all workers
        requests = [self._request(i, rng, horizon, max_steps) for i in range(self.num_workers)]
        refs = [self.workers[i].rollout.remote(bundle, requests[i]) for i in range(self.num_workers)]
        results: list[dict] = []
        for i in range(self.num_workers):  # fixed worker order: never the order they finish in
            for attempt in range(self.ray_cfg.max_worker_restarts + 1):
                try:
                    results.append(ray.get(refs[i]))
                    break
                except ACTOR_ERRORS as e:
                    if attempt == self.ray_cfg.max_worker_restarts:
                        raise RuntimeError(f"ray backend: worker {i} died {attempt + 1} times in one rollout") from e
                    self._restart(i, e)
                    requests[i] = {**requests[i], "state": self._states[i], "pause_s": 0.0}
                    refs[i] = self.workers[i].rollout.remote(bundle, requests[i])
        t1 = time.perf_counter()
        step0 = self.global_step
        rng.bit_generator.state = results[0]["rng"]
        for i, res in enumerate(results):
            if i > 0:
                self._noise_rngs[i].bit_generator.state = res["rng"]
            self._states[i] = res["state"]
            self._send_state[i] = False
            for subset, ret in res["css_log"]:  # the one CSS table: outcomes in worker order
                self.css.update(subset, ret)
        self._pending_reset = None
        self.global_step = step0 + sum(int(r["steps"]) for r in results)
        rollout = self._merge([r["rollout"] for r in results], model)
        episodes = self._episodes(results, step0)
        self._metrics = {"ray/collect_s": t1 - t0, "ray/restarts": float(self.restarts)}
        for i, r in enumerate(results):
            self._metrics[f"ray/worker{i}_steps_per_s"] = r["steps"] / max(r["rollout_s"], 1e-9)
        self._metrics["ray/overhead_s"] = (t1 - t0) - max(r["rollout_s"] for r in results)
        self._metrics.update(_env_metrics(results))
        return rollout, episodes

    def _merge(self, parts: Sequence[dict], model: ActorCritic) -> Rollout:
        t = max(p["valid"].shape[0] for p in parts)

        def cat(get) -> np.ndarray:
            return np.concatenate([_pad_time(get(p), t) for p in parts], axis=1)

        raw = cat(lambda p: p["raw_rewards"])
        terminated, truncated = cat(lambda p: p["terminated"]), cat(lambda p: p["truncated"])
        if self.scaler is not None:
            done = terminated | truncated
            rewards = np.stack([self.scaler(raw[s], done[s]) for s in range(t)])
        else:
            rewards = cat(lambda p: p["rewards"])
        keys = parts[0]["obs"].keys()
        return Rollout(
            obs={k: torch.from_numpy(cat(lambda p: p["obs"][k])) for k in keys},
            actions=torch.from_numpy(cat(lambda p: p["actions"])), logprobs=torch.from_numpy(cat(lambda p: p["logprobs"])),
            means=torch.from_numpy(cat(lambda p: p["means"])), log_std=model.policy.log_std.detach().clone(),
            values=cat(lambda p: p["values"]), rewards=rewards, next_values=cat(lambda p: p["next_values"]),
            terminated=terminated, truncated=truncated, valid=cat(lambda p: p["valid"]), raw_rewards=raw)

    def _episodes(self, results: Sequence[dict], step0: int) -> list[EpisodeRecord]:
        """Every worker's episodes with run-wide env indices and steps, in (step, env) order like a local run."""
        out = []
        k, n = self.envs_per_worker, self.num_envs
        for i, res in enumerate(results):
            for e in res["episodes"]:
                steps_in = (int(e["global_step"]) - step0) // k  # the rollout step at which it ended (1-based)
                out.append(EpisodeRecord(**{**e, "env_index": i * k + int(e["env_index"]),
                                            "global_step": min(step0 + steps_in * n, self.global_step)}))
        out.sort(key=lambda e: (e.global_step, e.env_index))
        return out

    def metrics(self) -> dict[str, float]:
        """The last rollout's Ray figures (TensorBoard scalars): per-worker steps/s, collect time, restarts,
        and the workers' env scalars (:func:`_env_metrics`)."""
        return dict(self._metrics)

    # -------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict[str, Any]:
        """The trainer's ``rollout`` entry: counters, reward scaler, each worker's episode sums and noise RNG."""
        return {"backend": "ray", "global_step": self.global_step, "layout": [self.envs_per_worker] * self.num_workers,
                "workers": [None if s is None else s["collector"] for s in self._states],
                "noise_rngs": [r.bit_generator.state for r in self._noise_rngs],
                "reward_scaler": None if self.scaler is None else self.scaler.state_dict()}

    def extra_state(self) -> dict[str, Any]:
        """The trainer's ``extra`` entry: every worker's env state and the CSS table."""
        return {"env_states": [None if s is None else s["env"] for s in self._states], "css": self.css.state_dict(),
                "layout": [self.envs_per_worker] * self.num_workers}

    def load_extra_state(self, extra: dict[str, Any]) -> bool:
        """Take a checkpoint's ``extra``; True if every worker's envs can continue where they were."""
        layout = [self.envs_per_worker] * self.num_workers
        states = extra.get("env_states")
        if states is None or list(extra.get("layout", [])) != layout or any(s is None for s in states):
            if states is not None or "env_state" in extra:
                warnings.warn(f"ray backend: the checkpoint's env layout ({extra.get('layout', 'local backend')}) is "
                              f"not {layout}; starting fresh episodes (training continues, not bit-identically)",
                              stacklevel=2)
            return False
        self._states = [{"env": s, "collector": None} for s in states]
        self.css.load_state_dict(extra["css"])
        return True

    def load_state_dict(self, state: dict[str, Any], env_restored: bool) -> None:
        """Restore counters and the reward scaler; the workers' episode state too if ``env_restored``."""
        self.global_step = int(state["global_step"])
        if self.scaler is not None and state.get("reward_scaler") is not None:
            self.scaler.load_state_dict(state["reward_scaler"])
        if env_restored:
            for i, c in enumerate(state["workers"]):
                self._states[i]["collector"] = c
            for r, s in zip(self._noise_rngs, state["noise_rngs"]):
                r.bit_generator.state = s
            self._send_state = [True] * self.num_workers
        else:
            self._states = [None] * self.num_workers


def _env_metrics(results: Sequence[dict]) -> dict[str, float]:
    """The workers' env scalars: each worker's as ``ray/worker{i}/<name>`` and their mean under ``<name>``.

    Each worker's procgen env runs its own curriculum (its difficulty follows its own episodes), so
    ``charts/difficulty`` is the mean over workers and the per-worker values show how far they spread."""
    out: dict[str, float] = {}
    sums: dict[str, list[float]] = {}
    for i, r in enumerate(results):
        for name, v in (r.get("env_metrics") or {}).items():
            out[f"ray/worker{i}/{name.split('/')[-1]}"] = float(v)
            sums.setdefault(name, []).append(float(v))
    out.update({name: sum(vs) / len(vs) for name, vs in sums.items()})
    return out
