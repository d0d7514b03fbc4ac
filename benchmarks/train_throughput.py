"""Training throughput: env-steps/s of scannav's PPO trainer vs Stable-Baselines3 PPO vs the NN ceiling.

All three use the same env (default: course ``static``, ``rgbd`` 64x64), the
same network (paper §3: two convolutions each followed by a residual block,
one hidden layer of 256 ReLU units, separate policy and value networks) and
the same PPO settings (N envs, horizon T, epochs, minibatches, lr, clip ε, γ,
λ, c1, c2, gradient clip):

1. ``scannav``: :class:`~scannav.agent.trainer.Trainer` on the native batched
   :class:`~scannav.env.vector_env.ScanNavVectorEnv`. Timers put on the
   instances (``envs.step``, ``model.act``, ``collector.collect``; no scannav
   file is patched) and the trainer's ``charts/rollout_s``/``charts/update_s``
   split the time into env step / policy forward / other rollout / update.
2. ``sb3``: SB3 PPO with the same network as a custom policy: a
   ``BaseFeaturesExtractor`` that *is* scannav's ``ObsPreprocessor`` +
   ``ConvTrunk``, ``share_features_extractor=False``, ``net_arch=dict(pi=[], vf=[])``,
   on a ``DummyVecEnv`` of N single ``ScanNavEnv`` (SB3 cannot take a gymnasium
   VectorEnv), ``device="cpu"``. SB3 has no adaptive KL penalty (only an
   optional early stop on ``target_kl``, left off), so its loss lacks scannav's
   β·KL term; it clips the gradient norm over both networks jointly.
3. ``nn_ceiling``: scannav's own ``ppo_update`` on a random batch of N·T
   observations of the env's dtypes (uint8 RGB, float32 depth), training
   minibatch size and epochs: N·T / seconds per update = fwd+bwd samples/s /
   epochs = the env-steps/s training would reach with an infinitely fast env
   and free rollout inference. ``nn_ceiling_with_act`` also charges the T
   ``model.act`` calls at batch N that a rollout needs.

Each method gets one warm-up update (numba compile, torch/oneDNN init, SB3's
first calls), then ``--updates`` timed updates, **interleaved round by round**
(scannav, SB3, ceiling, scannav, ...) so that the background load of the
shared machine hits all three alike. Besides wall-clock rates, env steps per
CPU-second of the whole process (``*_per_cpu_s``, numba's workers included)
are reported: less sensitive to the load, but blind to multi-core speed-ups.

Threads: ``torch.set_num_threads(--threads)``, default 1: on the shared 2-core
development machine (load average 3-4) 1 thread measured ~2.5-3x faster than 2
for the whole training loop and for the update alone, as numba's ray caster
and the other processes use the other core. ``NUMBA_NUM_THREADS=2``. The
1-minute load average is recorded before and after. The last line printed is
one JSON object.

    python benchmarks/train_throughput.py [--quick] [--course static] [--obs rgbd] [--envs 16]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from dataclasses import dataclass
from typing import Any, Callable

os.environ.setdefault("NUMBA_NUM_THREADS", "2")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from gymnasium import spaces  # noqa: E402

from scannav.agent.config import NetworkConfig, PPOConfig, TrainConfig  # noqa: E402
from scannav.benchinfo import cpu_model  # noqa: E402
from scannav.agent.networks import ActorCritic, ConvTrunk, ObsPreprocessor, obs_to_torch  # noqa: E402
from scannav.agent.ppo import PPOBatch, ppo_update  # noqa: E402
from scannav.agent.trainer import Trainer  # noqa: E402
from scannav.env.scan_env import ScanNavEnv  # noqa: E402
from scannav.env.vector_env import ScanNavVectorEnv  # noqa: E402


@dataclass(frozen=True)
class BenchSettings:
    """What every one of the three measurements shares."""

    course: str = "static"
    """Course name or YAML path."""
    obs_mode: str = "rgbd"
    """"depth", "rgb" or "rgbd"."""
    num_envs: int = 16
    """N parallel envs."""
    horizon_steps: int = 128
    """T, steps per env per update."""
    update_epochs: int = 4
    """PPO epochs per update."""
    num_minibatches: int = 4
    """Minibatches per epoch (minibatch size N·T / this)."""
    timed_updates: int = 2
    """Updates timed after the warm-up update."""
    threads: int = 1
    """torch.set_num_threads."""
    seed: int = 0
    """Weight init, action noise and env seeds."""
    bf16: str = "off"
    """scannav's TrainConfig.bf16 ("off", "on", "auto"): bf16 autocast of its conv trunks; SB3 and the
    NN ceiling always run float32, so with "on" the ratio includes the precision speed-up."""

    def __post_init__(self) -> None:
        for name in ("num_envs", "horizon_steps", "update_epochs", "num_minibatches", "timed_updates", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"BenchSettings.{name} must be >= 1, got {getattr(self, name)}")
        if self.batch_size % self.num_minibatches:
            raise ValueError(f"BenchSettings: N*T = {self.batch_size} must be divisible by num_minibatches "
                             f"= {self.num_minibatches} (SB3 needs equal minibatches)")

    @property
    def batch_size(self) -> int:
        """N·T, env steps per update."""
        return self.num_envs * self.horizon_steps

    @property
    def minibatch_size(self) -> int:
        """Samples per Adam step."""
        return self.batch_size // self.num_minibatches

    def ppo_config(self) -> PPOConfig:
        """scannav's PPO config with these sizes (everything else default)."""
        return PPOConfig(horizon_steps=self.horizon_steps, update_epochs=self.update_epochs,
                         num_minibatches=self.num_minibatches)


class _Timer:
    """Wraps a callable and sums its wall time and the calling thread's CPU time (seconds) and call count.

    Thread CPU time is what the call cost this thread; on a shared, loaded machine wall time is larger
    by the time the scheduler gave the core to someone else (numba's worker threads are not counted).
    """

    def __init__(self, fn: Callable[..., Any]) -> None:
        self.fn, self.seconds, self.cpu_seconds, self.calls = fn, 0.0, 0.0, 0

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            return self.fn(*args, **kwargs)
        finally:
            self.seconds += time.perf_counter() - t0
            self.cpu_seconds += time.thread_time() - c0
            self.calls += 1

    def reset(self) -> None:
        self.seconds, self.cpu_seconds, self.calls = 0.0, 0.0, 0


class _Clock:
    """Wall time and whole-process CPU time (all threads, numba's workers included) since start."""

    def __init__(self) -> None:
        self.t0, self.c0 = time.perf_counter(), time.process_time()

    def stop(self) -> tuple[float, float]:
        return time.perf_counter() - self.t0, time.process_time() - self.c0


class _Runner:
    """One method: ``warm_up()`` once, then ``timed_update()`` in rounds interleaved with the other methods
    (so that the background load of the shared machine hits all three alike); ``stats()`` sums them up."""

    def __init__(self) -> None:
        self.wall_s = self.cpu_s = 0.0
        self.num_params = 0
        self.env_steps = 0

    def _timed(self, fn: Callable[[], int]) -> None:
        clock = _Clock()
        steps = fn()
        wall, cpu = clock.stop()
        self.wall_s += wall
        self.cpu_s += cpu
        self.env_steps += steps

    def stats(self) -> dict[str, float]:
        return {"steps_per_s": self.env_steps / self.wall_s, "steps_per_cpu_s": self.env_steps / self.cpu_s,
                "wall_s": self.wall_s, "process_cpu_s": self.cpu_s, "env_steps": float(self.env_steps)}


# ---------------------------------------------------------------------------------------------- 1. scannav
class ScannavRunner(_Runner):
    """``Trainer`` on ``ScanNavVectorEnv``. Instance timers on ``envs.step`` and ``model.act`` and the trainer's
    own ``charts/rollout_s`` / ``charts/update_s`` split the time (no scannav file is patched)."""

    def __init__(self, s: BenchSettings) -> None:
        super().__init__()
        self.envs = ScanNavVectorEnv(s.course, num_envs=s.num_envs, obs_mode=s.obs_mode)
        cfg = TrainConfig(seed=s.seed, total_env_steps=10**12, torch_threads=s.threads, checkpoint_every_updates=0,
                          ppo=s.ppo_config(), bf16=s.bf16)
        self.trainer = Trainer(self.envs, cfg, run_dir=None)
        self.step_t = _Timer(self.envs.step)
        self.act_t = _Timer(self.trainer.model.act)
        self.collect_t = _Timer(self.trainer.collector.collect)
        self.envs.step = self.step_t  # type: ignore[method-assign]
        self.trainer.model.act = self.act_t  # type: ignore[method-assign]
        self.trainer.collector.collect = self.collect_t  # type: ignore[method-assign]
        self.rollout_s = self.update_s = self.main_cpu_s = 0.0
        self.threads = s.threads
        self.num_params = sum(p.numel() for p in self.trainer.model.parameters())

    def _one(self) -> int:
        torch.set_num_threads(self.threads)
        step0 = self.trainer.global_step
        c0 = time.thread_time()
        self.trainer.train(num_updates=1, callback=self._on_metrics)
        self.main_cpu_s += time.thread_time() - c0
        return self.trainer.global_step - step0

    def _on_metrics(self, m: dict[str, float]) -> None:
        self.rollout_s += m["charts/rollout_s"]
        self.update_s += m["charts/update_s"]

    def warm_up(self) -> None:
        """One update: numba compile, torch / oneDNN init."""
        self._one()
        for t in (self.step_t, self.act_t, self.collect_t):
            t.reset()
        self.rollout_s = self.update_s = self.main_cpu_s = 0.0

    def timed_update(self) -> None:
        self._timed(self._one)

    def stats(self) -> dict[str, float]:
        return {**super().stats(), "env_step_s": self.step_t.seconds, "policy_act_s": self.act_t.seconds,
                "rollout_other_s": self.rollout_s - self.step_t.seconds - self.act_t.seconds,
                "rollout_s": self.rollout_s, "ppo_update_s": self.update_s,
                "env_step_main_thread_cpu_s": self.step_t.cpu_seconds, "policy_act_cpu_s": self.act_t.cpu_seconds,
                # Main-thread CPU outside the rollout: the update (GAE, flatten, ppo_update), single-threaded
                # torch, so comparable with the ceiling's CPU time per update.
                "ppo_update_cpu_s": self.main_cpu_s - self.collect_t.cpu_seconds}


# ---------------------------------------------------------------------------------------------- 2. SB3
def _hwc_space(space: spaces.Dict) -> spaces.Dict:
    """Undo SB3's VecTransposeImage on the space: a (3, H, W) uint8 'rgb' becomes (H, W, 3) again."""
    out = dict(space.spaces)
    rgb = out.get("rgb")
    if rgb is not None and rgb.shape[0] == 3 and rgb.shape[2] != 3:
        out["rgb"] = spaces.Box(0, 255, (rgb.shape[1], rgb.shape[2], 3), np.uint8)
    return spaces.Dict(out)


def make_sb3_extractor_class():
    """The SB3 features extractor class (built lazily so that importing this module does not need SB3)."""
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

    class ScanTrunkExtractor(BaseFeaturesExtractor):
        """scannav's ObsPreprocessor + ConvTrunk as an SB3 features extractor (features_dim = hidden units).

        SB3 wraps the env in VecTransposeImage (uint8 'rgb' arrives as (B, 3, H, W)) and, with
        ``normalize_images=False``, hands over floats in 0..255; permuting back to (B, H, W, 3) is a view,
        and ObsPreprocessor's own permute then gives a contiguous (B, C, H, W) again, so the preprocessing
        (RGB / 255, depth / range clamped to [0, 1]) is literally scannav's.
        """

        def __init__(self, observation_space: spaces.Dict, net: NetworkConfig = NetworkConfig()) -> None:
            super().__init__(observation_space, features_dim=net.hidden_units)
            hwc = _hwc_space(observation_space)
            self.rgb_channels_first = "rgb" in hwc.spaces and hwc["rgb"].shape != observation_space["rgb"].shape
            self.pre = ObsPreprocessor(hwc)
            self.trunk = ConvTrunk(self.pre.in_channels, self.pre.height_px, self.pre.width_px, net)

        def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
            obs = dict(observations)
            if self.rgb_channels_first:
                obs["rgb"] = obs["rgb"].permute(0, 2, 3, 1)
            return self.trunk(self.pre(obs))

    return ScanTrunkExtractor


class SB3Runner(_Runner):
    """SB3 PPO with scannav's network on ``DummyVecEnv`` of N ``ScanNavEnv``; one ``model.learn`` of N·T steps
    per timed update. Instance timers on ``env.step_wait`` and ``model.train`` split the time."""

    def __init__(self, s: BenchSettings) -> None:
        from stable_baselines3 import PPO
        from stable_baselines3.common.vec_env import DummyVecEnv

        super().__init__()
        p, net = s.ppo_config(), NetworkConfig()
        venv = DummyVecEnv([lambda: ScanNavEnv(s.course, obs_mode=s.obs_mode) for _ in range(s.num_envs)])
        self.model = PPO(
            "MultiInputPolicy", venv, n_steps=s.horizon_steps, batch_size=s.minibatch_size,
            n_epochs=s.update_epochs, learning_rate=p.learning_rate, clip_range=p.clip_eps, gamma=p.gamma,
            gae_lambda=p.gae_lambda, ent_coef=p.ent_coef, vf_coef=p.vf_coef, max_grad_norm=p.max_grad_norm,
            normalize_advantage=p.norm_adv, target_kl=None, device="cpu", seed=s.seed, verbose=0,
            policy_kwargs=dict(features_extractor_class=make_sb3_extractor_class(),
                               features_extractor_kwargs=dict(net=net), share_features_extractor=False,
                               net_arch=dict(pi=[], vf=[]), normalize_images=False,
                               log_std_init=net.init_log_std, optimizer_kwargs=dict(eps=p.adam_eps)),
        )
        self.env_t = _Timer(self.model.env.step_wait)
        self.train_t = _Timer(self.model.train)
        self.model.env.step_wait = self.env_t  # type: ignore[method-assign]
        self.model.train = self.train_t  # type: ignore[method-assign]
        self.batch_size, self.threads = s.batch_size, s.threads
        self.num_params = sum(p.numel() for p in self.model.policy.parameters())

    def _one(self) -> int:
        torch.set_num_threads(self.threads)
        step0 = self.model.num_timesteps
        # reset_num_timesteps=False: keep the envs' episodes running across calls (no reset), as scannav does.
        self.model.learn(total_timesteps=self.batch_size, reset_num_timesteps=step0 == 0)
        return self.model.num_timesteps - step0

    def warm_up(self) -> None:
        """One rollout + one update (first calls of SB3's code paths)."""
        self._one()
        self.env_t.reset()
        self.train_t.reset()

    def timed_update(self) -> None:
        self._timed(self._one)

    def stats(self) -> dict[str, float]:
        return {**super().stats(), "env_step_s": self.env_t.seconds, "train_s": self.train_t.seconds,
                "rollout_policy_and_other_s": self.wall_s - self.env_t.seconds - self.train_t.seconds,
                "env_step_main_thread_cpu_s": self.env_t.cpu_seconds, "train_cpu_s": self.train_t.cpu_seconds}


# ---------------------------------------------------------------------------------------------- 3. NN ceiling
def random_batch(model: ActorCritic, space: spaces.Dict, size: int, rng: np.random.Generator) -> PPOBatch:
    """A PPOBatch of ``size`` random observations of the env's dtypes, with π_old = ``model``."""
    obs: dict[str, torch.Tensor] = {}
    for key, box in space.spaces.items():
        if box.dtype == np.uint8:
            obs[key] = torch.from_numpy(rng.integers(0, 256, (size, *box.shape), dtype=np.uint8))
        else:
            hi = float(np.max(box.high))
            obs[key] = torch.from_numpy(rng.uniform(0.0, hi, (size, *box.shape)).astype(box.dtype))
    noise = torch.from_numpy(rng.standard_normal((size, model.action_dim)).astype(np.float32))
    act, logp, mean, value = model.act(obs, noise)
    ret = torch.from_numpy(rng.standard_normal(size).astype(np.float32))
    return PPOBatch(obs=obs, actions=act, logprobs=logp, means=mean, log_std=model.policy.log_std.detach().clone(),
                    advantages=ret - value, returns=ret, values=value)


class CeilingRunner(_Runner):
    """scannav's ``ppo_update`` on a random N·T batch: the env-steps/s of training with an infinitely fast env.

    Each timed update also times the T ``model.act`` calls at batch N that a rollout needs (numpy → torch
    as the collector does), reported separately as the ceiling including rollout inference.
    """

    def __init__(self, s: BenchSettings, observation_space: spaces.Dict, action_space: spaces.Box) -> None:
        super().__init__()
        torch.manual_seed(s.seed)
        self.rng = np.random.default_rng(s.seed)
        self.p, self.s = s.ppo_config(), s
        self.model = ActorCritic(observation_space, action_space, NetworkConfig())
        self.opt = torch.optim.Adam(self.model.parameters(), lr=self.p.learning_rate, eps=self.p.adam_eps)
        self.batch = random_batch(self.model, observation_space, s.batch_size, self.rng)
        self.obs_np = {k: v[: s.num_envs].numpy() for k, v in self.batch.obs.items()}
        self.noise = torch.zeros(s.num_envs, self.model.action_dim)
        self.act_t = _Timer(self.model.act)

    def _update(self) -> int:
        ppo_update(self.model, self.opt, self.batch, self.p.kl_beta_init, self.p, self.rng)
        return self.s.batch_size

    def warm_up(self) -> None:
        torch.set_num_threads(self.s.threads)
        self._update()
        self.model.act(obs_to_torch(self.obs_np, self.model.obs_keys), self.noise)

    def timed_update(self) -> None:
        torch.set_num_threads(self.s.threads)
        self._timed(self._update)
        for _ in range(self.s.horizon_steps):
            self.act_t(obs_to_torch(self.obs_np, self.model.obs_keys), self.noise)

    def stats(self) -> dict[str, float]:
        st = super().stats()
        return {**st, "update_s": self.wall_s, "samples_per_s": st["steps_per_s"] * self.s.update_epochs,
                "act_s": self.act_t.seconds, "act_cpu_s": self.act_t.cpu_seconds,
                "with_act_steps_per_s": self.env_steps / (self.wall_s + self.act_t.seconds)}


# ---------------------------------------------------------------------------------------------- driver
def run(s: BenchSettings, with_sb3: bool = True) -> dict[str, Any]:
    """All three measurements, timed updates interleaved round by round; returns the JSON line's content."""
    load_before = os.getloadavg()[0]
    t_all = time.perf_counter()
    probe = ScanNavEnv(s.course, obs_mode=s.obs_mode)
    runners: dict[str, _Runner] = {"scannav": ScannavRunner(s)}
    if with_sb3:
        runners["sb3"] = SB3Runner(s)
    runners["nn"] = CeilingRunner(s, probe.observation_space, probe.action_space)
    for r in runners.values():
        r.warm_up()
    for _ in range(s.timed_updates):
        for r in runners.values():
            r.timed_update()
    sc = runners["scannav"].stats()
    sb = runners["sb3"].stats() if with_sb3 else None
    nn = runners["nn"].stats()
    cam = probe.cfg.world.camera
    res: dict[str, Any] = {
        "benchmark": "train_throughput",
        "scannav_steps_per_s": sc["steps_per_s"],
        "sb3_steps_per_s": sb["steps_per_s"] if sb else None,
        "nn_ceiling_steps_per_s": nn["steps_per_s"],
        "nn_ceiling_with_act_steps_per_s": nn["with_act_steps_per_s"],
        "ratio_vs_sb3": sc["steps_per_s"] / sb["steps_per_s"] if sb else None,
        "fraction_of_ceiling": sc["steps_per_s"] / nn["steps_per_s"],
        "fraction_of_ceiling_with_act": sc["steps_per_s"] / nn["with_act_steps_per_s"],
        # Load-robust companions: env steps per CPU-second of the whole process (numba workers included).
        "scannav_steps_per_cpu_s": sc["steps_per_cpu_s"],
        "sb3_steps_per_cpu_s": sb["steps_per_cpu_s"] if sb else None,
        "nn_ceiling_steps_per_cpu_s": nn["steps_per_cpu_s"],
        "ratio_vs_sb3_cpu": sc["steps_per_cpu_s"] / sb["steps_per_cpu_s"] if sb else None,
        "targets": {"ratio_vs_sb3_min": 2.0, "fraction_of_ceiling_min": 0.7},
        "meets_targets": {"ratio_vs_sb3": bool(sb and sc["steps_per_s"] >= 2.0 * sb["steps_per_s"]),
                          "fraction_of_ceiling": bool(sc["steps_per_s"] >= 0.7 * nn["steps_per_s"])},
        # Same architecture check: both sides must train exactly the same number of parameters.
        "scannav_num_params": runners["scannav"].num_params,
        "sb3_num_params": runners["sb3"].num_params if with_sb3 else None,
        "scannav_detail": sc,
        "sb3_detail": sb,
        "nn_ceiling_detail": nn,
        "sb3_notes": "SB3 PPO has no adaptive KL penalty (loss = -L_CLIP + c1 L_VF - c2 S, target_kl off); "
                     "grad-norm clip over both networks jointly; DummyVecEnv of single ScanNavEnv; "
                     "rollout buffer stores observations as float32",
        "settings": {"course": s.course, "obs_mode": s.obs_mode, "image_px": [cam.height_px, cam.width_px],
                     "num_envs": s.num_envs, "horizon_steps": s.horizon_steps, "update_epochs": s.update_epochs,
                     "num_minibatches": s.num_minibatches, "minibatch_size": s.minibatch_size,
                     "timed_updates": s.timed_updates, "warmup_updates": 1, "torch_threads": s.threads,
                     "numba_threads": int(os.environ.get("NUMBA_NUM_THREADS", "0") or 0), "seed": s.seed,
                     "learning_rate": s.ppo_config().learning_rate, "clip_eps": s.ppo_config().clip_eps,
                     "scannav_bf16": runners["scannav"].trainer.bf16},
        "machine": {"cpu": cpu_model(), "cpu_count": os.cpu_count(), "loadavg_1min_before": load_before,
                    "loadavg_1min_after": os.getloadavg()[0], "torch_version": torch.__version__,
                    "python": platform.python_version()},
        "wall_s": time.perf_counter() - t_all,
    }
    return res


def report(res: dict[str, Any]) -> None:
    """Human-readable lines (the JSON line follows them)."""
    st, sc, nn = res["settings"], res["scannav_detail"], res["nn_ceiling_detail"]
    print(f"settings: course={st['course']} obs={st['obs_mode']} {st['image_px'][0]}x{st['image_px'][1]} "
          f"N={st['num_envs']} T={st['horizon_steps']} epochs={st['update_epochs']} "
          f"minibatches={st['num_minibatches']} (size {st['minibatch_size']}) timed updates={st['timed_updates']} "
          f"torch threads={st['torch_threads']} numba threads={st['numba_threads']} scannav bf16={st['scannav_bf16']}")
    print(f"scannav Trainer + ScanNavVectorEnv : {res['scannav_steps_per_s']:8.1f} env-steps/s")
    w = sc["wall_s"]
    print(f"    wall: env step {sc['env_step_s']:.2f} s ({sc['env_step_s'] / w:.0%}) | policy act "
          f"{sc['policy_act_s']:.2f} s ({sc['policy_act_s'] / w:.0%}) | other rollout {sc['rollout_other_s']:.2f} s"
          f" | PPO update {sc['ppo_update_s']:.2f} s ({sc['ppo_update_s'] / w:.0%}) | total {w:.2f} s")
    print(f"    main-thread CPU: env step {sc['env_step_main_thread_cpu_s']:.2f} s | policy act "
          f"{sc['policy_act_cpu_s']:.2f} s | update {sc['ppo_update_cpu_s']:.2f} s; process CPU (all threads) "
          f"{sc['process_cpu_s']:.2f} s -> {res['scannav_steps_per_cpu_s']:.1f} env-steps per CPU-s")
    if res["sb3_steps_per_s"] is not None:
        sb = res["sb3_detail"]
        print(f"SB3 PPO + DummyVecEnv(ScanNavEnv)  : {res['sb3_steps_per_s']:8.1f} env-steps/s "
              f"(no adaptive-KL penalty in SB3; {res['sb3_num_params']} parameters vs scannav's "
              f"{res['scannav_num_params']})")
        print(f"    env step {sb['env_step_s']:.2f} s | policy+other rollout {sb['rollout_policy_and_other_s']:.2f} s"
              f" | train {sb['train_s']:.2f} s | total {sb['wall_s']:.2f} s; process CPU {sb['process_cpu_s']:.2f} s"
              f" -> {res['sb3_steps_per_cpu_s']:.1f} env-steps per CPU-s")
        print(f"scannav / SB3                      : {res['ratio_vs_sb3']:8.2f} x   (target >= 2; "
              f"{res['ratio_vs_sb3_cpu']:.2f} x per CPU-s)")
    print(f"NN ceiling (ppo_update only)       : {res['nn_ceiling_steps_per_s']:8.1f} env-steps/s "
          f"({nn['samples_per_s']:.0f} fwd+bwd samples/s / {st['update_epochs']} epochs; "
          f"{nn['steps_per_cpu_s']:.1f} per CPU-s)")
    print(f"NN ceiling incl. rollout act calls : {res['nn_ceiling_with_act_steps_per_s']:8.1f} env-steps/s")
    print(f"    ceiling update: {nn['update_s']:.2f} s wall, {nn['process_cpu_s']:.2f} s CPU over "
          f"{st['timed_updates']} updates (scannav's own update: {sc['ppo_update_s']:.2f} s wall, "
          f"{sc['ppo_update_cpu_s']:.2f} s CPU)")
    print(f"scannav / ceiling                  : {res['fraction_of_ceiling']:8.1%}   (target >= 70%; "
          f"{res['fraction_of_ceiling_with_act']:.1%} of the ceiling incl. act)")
    m = res["machine"]
    print(f"machine: {m['cpu']} x{m['cpu_count']}, load average (1 min) {m['loadavg_1min_before']:.2f} before, "
          f"{m['loadavg_1min_after']:.2f} after")


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N=8, T=32, 1 timed update (under 60 s)")
    ap.add_argument("--course", default="static")
    ap.add_argument("--obs", default="rgbd", choices=["depth", "rgb", "rgbd"])
    ap.add_argument("--envs", type=int, help="N (default 16, quick 8)")
    ap.add_argument("--horizon", type=int, help="T (default 128, quick 32)")
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--minibatches", type=int, default=4)
    ap.add_argument("--updates", type=int, help="timed updates after the warm-up (default 2, quick 1)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1: faster than 2 on 2 cores)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-sb3", action="store_true", help="skip the SB3 measurement")
    ap.add_argument("--bf16", default="off", choices=["off", "on", "auto"],
                    help="scannav's bf16 autocast of the conv trunks (default off; SB3 stays float32)")
    args = ap.parse_args(argv)
    q = args.quick
    s = BenchSettings(course=args.course, obs_mode=args.obs, num_envs=args.envs or (8 if q else 16),
                      horizon_steps=args.horizon or (32 if q else 128), update_epochs=args.epochs,
                      num_minibatches=args.minibatches, timed_updates=args.updates or (1 if q else 2),
                      threads=args.threads, seed=args.seed, bf16=args.bf16)
    res = run(s, with_sb3=not args.no_sb3)
    res["quick"] = bool(q)
    report(res)
    print(json.dumps(res, sort_keys=True))
    return res


if __name__ == "__main__":
    main()
