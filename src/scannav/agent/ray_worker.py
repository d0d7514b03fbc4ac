"""The rollout worker of the Ray backend (a Ray actor): a vector env and a CPU copy of the policy.

Split from :mod:`scannav.agent.ray_backend` (the driver side) along the actor boundary: everything
here runs in the worker's process. The protocol (what a request and a rollout hold, determinism,
faults) is described in :mod:`scannav.agent.ray_backend`.
"""

from __future__ import annotations

import dataclasses
import os
import time
from typing import Any

import numpy as np
import ray
import torch

from ..env.factory import PROCGEN, make_vector_env
from .networks import ActorCritic


# ---------------------------------------------------------------------------------------------- the worker
class _RecordingCSSTable:
    """Wraps an env's :class:`~scannav.env.starts.CSSTable` so that every update is also logged."""

    @staticmethod
    def install(table) -> list[tuple[int, float]]:
        log: list[tuple[int, float]] = []
        update = table.update

        def recording_update(subset: int, episode_return: float) -> None:
            update(subset, episode_return)
            log.append((int(subset), float(episode_return)))

        table.update = recording_update  # the instance's bound method; the class is untouched
        return log


def _worker_course_stream(pcfg, worker: int, num_workers: int):
    """Worker ``worker``'s procgen course stream: its own draw generator and its own block of the
    stream's generator seeds, so that N workers do not fly the same courses (worker 0: the local stream)."""
    from ..env.procgen_env import STREAM_STRIDE, CourseStream

    return CourseStream(pcfg, seed=worker, first_k=worker * (STREAM_STRIDE // max(num_workers, 1)))


class RolloutWorker:
    """A vector env and a CPU copy of the policy; one :meth:`rollout` per PPO update (a Ray actor).

    ``spec`` is plain data (see :meth:`RayRolloutCollector._spec`). The thread counts are set before
    anything is compiled or run, and the numba kernels are compiled (or loaded from numba's cache)
    here on a throw-away one-env batch, so the first rollout is not slowed down by the JIT.
    """

    def __init__(self, spec: dict[str, Any]) -> None:
        t0 = time.perf_counter()
        threads = int(spec["threads"])
        # Ray sets OMP_NUM_THREADS in actors, not NUMBA_NUM_THREADS (the runtime_env sets both too).
        os.environ["NUMBA_NUM_THREADS"] = os.environ["OMP_NUM_THREADS"] = str(threads)
        import numba

        torch.set_num_threads(threads)
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        from ..configio import config_from_dict
        from ..env.config import EnvConfig
        from .config import NetworkConfig
        from .rollout import RolloutCollector

        self.index, self.num_envs = int(spec["index"]), int(spec["num_envs"])
        env_cfg = config_from_dict(EnvConfig, spec["env"], where="ray worker: env")
        procgen = None
        if spec["course"] == PROCGEN:
            from ..env.procgen_env import ProcgenEnvConfig

            procgen = config_from_dict(ProcgenEnvConfig, spec["procgen"], where="ray worker: procgen")
        self.venv = make_vector_env(spec["course"], env_cfg, self.num_envs, procgen)
        if spec["course"] == PROCGEN and self.index > 0:
            self.venv.task.stream = _worker_course_stream(procgen, self.index, int(spec["num_workers"]))
        self.css_log = _RecordingCSSTable.install(self.venv.css_table)
        self.collector = RolloutCollector(self.venv, spec["reward_terms"], float(spec["gamma"]),
                                          normalize_reward=False)  # the learner scales (one scaler per run)
        net = config_from_dict(NetworkConfig, spec["network"], where="ray worker: network")
        self.model = ActorCritic(self.venv.single_observation_space, self.venv.single_action_space, net)
        self.model.set_autocast_bf16(bool(spec["bf16"]))
        self.model.eval()
        t1 = time.perf_counter()
        self._warm_up(spec["course"], env_cfg)
        self.info = {"pid": os.getpid(), "node": ray.util.get_node_ip_address(), "index": self.index,
                     "node_id": ray.get_runtime_context().get_node_id(),
                     "init_s": t1 - t0, "warmup_s": time.perf_counter() - t1,
                     "torch_threads": torch.get_num_threads(), "numba_threads": numba.get_num_threads(),
                     "numba_env": os.environ.get("NUMBA_NUM_THREADS")}

    def _warm_up(self, course: str, env_cfg) -> None:
        """Compile the env's numba kernels and run the networks once, on envs this rollout never uses."""
        from ..env.vector_env import ScanNavVectorEnv
        from .networks import obs_to_torch

        warm = ScanNavVectorEnv("tiny" if course == PROCGEN else course, num_envs=1, config=env_cfg)
        obs, _ = warm.reset(seed=0)
        for _ in range(3):
            obs, *_ = warm.step(np.zeros((1, 3)))
        self.model.act(obs_to_torch(obs, self.model.obs_keys), torch.zeros(1, self.model.action_dim))

    def ready(self) -> dict[str, Any]:
        """Where this worker runs and how long it took to start (pid, node, seconds, thread counts)."""
        return self.info

    def rollout(self, bundle: dict[str, Any], request: dict[str, Any]) -> dict[str, Any]:
        """One rollout from the broadcast weights/CSS table; returns plain numpy data (see module doc)."""
        if request.get("pause_s"):
            time.sleep(float(request["pause_s"]))  # fault tests: a window in which the rollout is running
        state = request.get("state")
        if state is not None:
            self.venv.load_state_dict(state["env"])
            self.collector.load_state_dict(state["collector"], env_restored=True)
        if request.get("reset_seed") is not None:
            self.collector.reset(int(request["reset_seed"]))
        self.venv.css_table.load_state_dict(bundle["css"])
        self.css_log.clear()
        self.model.load_state_dict({k: torch.tensor(v) for k, v in bundle["weights"].items()})
        step0 = int(request["step0"])
        self.collector.global_step = step0
        rng = np.random.Generator(np.random.PCG64())
        rng.bit_generator.state = request["rng"]
        t0 = time.perf_counter()
        r, episodes = self.collector.collect(self.model, rng, request["horizon"], int(request["max_steps"]))
        seconds = time.perf_counter() - t0
        arrays = {"obs": {k: v.numpy() for k, v in r.obs.items()}, "actions": r.actions.numpy(),
                  "logprobs": r.logprobs.numpy(), "means": r.means.numpy(), "values": r.values,
                  "rewards": r.rewards, "raw_rewards": r.raw_rewards, "next_values": r.next_values,
                  "terminated": r.terminated, "truncated": r.truncated, "valid": r.valid}
        return {"rollout": arrays, "episodes": [dataclasses.asdict(e) for e in episodes],
                "css_log": list(self.css_log), "rng": rng.bit_generator.state,
                "steps": self.collector.global_step - step0, "rollout_s": seconds, "pid": os.getpid(),
                "env_metrics": self.collector.metrics(),  # e.g. charts/difficulty of this worker's curriculum
                "state": {"env": self.venv.state_dict(), "collector": self.collector.state_dict()}}


RemoteRolloutWorker = ray.remote(RolloutWorker)
