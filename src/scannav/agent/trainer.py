"""The SCAN training loop (paper §3, Algorithm 1): rollout → GAE → PPO update, with run folders.

Usage::

    envs = ScanNavVectorEnv(...)          # or make_vector_env([...]) (SAME_STEP autoreset)
    def load(extra): envs.load_state_dict(extra["env_state"]); return True
    trainer = Trainer(envs, TrainConfig(...), run_dir="runs/demo", run_config={"env": ...},
                      extra_state_fn=lambda: {"env_state": envs.state_dict()}, load_extra_state_fn=load)
    trainer.train()
    ...
    trainer = Trainer.resume(envs, "runs/demo")   # continues from the newest checkpoint
    trainer.train()

Bit-identical resume: the checkpoint holds the model, optimiser, β, counters,
the numpy Generator and torch RNG states, the current observations and
episode sums. The envs' own state is opaque to the trainer: it is saved
through ``extra_state_fn`` (together with e.g. the CSS table) and restored by
``load_extra_state_fn(extra) -> bool``, which returns True if the envs are now
exactly where they were at the checkpoint. If it returns False (or is not
given), the trainer resets the envs with a seed derived from (seed, update)
and starts fresh episodes; training continues deterministically but not
bit-identically to an uninterrupted run. In "episode" rollout mode every
update starts by resetting the envs, so only the CSS-like state matters.

Rollouts come from a collector: by default a :class:`~scannav.agent.rollout.RolloutCollector`
over ``envs`` in this process (the local backend, which imports nothing from Ray). The Ray
backend passes ``collector=`` a :class:`~scannav.agent.ray_backend.RayRolloutCollector` with the
same interface (and ``envs=None``); see that module.

Learner device (``TrainConfig.device``): on the CPU the one model acts and learns. On CUDA the
model in ``self.model`` stays on the CPU (rollouts, checkpoints, export) and a copy on the GPU,
``self.learner``, takes the PPO update (optionally in autocast, ``TrainConfig.amp``); its weights
are copied back after every update. Checkpoints hold CPU tensors only, so they load on either.
"""

from __future__ import annotations

import contextlib
import copy
import time
import warnings
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
import torch
from gymnasium.vector import VectorEnv

from .. import runs
from .config import TrainConfig, resolve_device
from .networks import ActorCritic
from .ppo import UpdateStats, ppo_update
from .rollout import EpisodeRecord, RolloutCollector

ExtraStateFn = Callable[[], dict]
LoadExtraStateFn = Callable[[dict], bool]


class Trainer:
    """Owns the model, optimiser, RNGs, rollout collector and (optionally) a run folder."""

    def __init__(self, envs: VectorEnv, config: TrainConfig, run_dir: str | Path | None = None, *,
                 run_config: Mapping[str, Any] | None = None,
                 extra_state_fn: ExtraStateFn | None = None,
                 load_extra_state_fn: LoadExtraStateFn | None = None,
                 collector: Any = None,
                 _resuming: bool = False) -> None:
        """Build a fresh run. ``run_dir`` None: no files at all (tests, benchmarks).

        A fresh run refuses an existing ``run_dir`` that already holds checkpoints (use :meth:`resume`).
        ``run_config`` is any JSON-able dict saved next to the train config (e.g. the env config).
        ``collector``: where rollouts come from (default: a RolloutCollector over ``envs``; another
        collector brings its own spaces, and ``envs`` may then be None).
        """
        if not isinstance(config, TrainConfig):
            raise ValueError(f"config must be a TrainConfig, got {type(config).__name__}")
        if config.ppo.imitation_coef > 0 and collector is not None:
            raise ValueError("PPOConfig.imitation_coef > 0 needs the local rollout collector: the privileged "
                             "teacher reads the vector env's poses in this process (the Ray backend's workers "
                             "do not label their rollouts)")
        if config.ppo.mover_aux_coef > 0 and collector is not None:
            raise ValueError("PPOConfig.mover_aux_coef > 0 needs the local rollout collector: the mover labels "
                             "read the vector env's movers in this process (the Ray backend's workers do not "
                             "label their rollouts)")
        self.config = config
        self.run_config = dict(run_config or {})
        self.envs = envs
        self.extra_state_fn = extra_state_fn
        self.load_extra_state_fn = load_extra_state_fn
        torch.set_num_threads(config.torch_threads)
        torch.manual_seed(config.seed)  # weight init; everything later draws from self.rng
        self.rng = np.random.default_rng(config.seed)
        spaces_of = envs if collector is None else collector
        self.model = ActorCritic(spaces_of.single_observation_space, spaces_of.single_action_space, config.network)
        self.bf16 = config.use_bf16()
        self.model.set_autocast_bf16(self.bf16)  # rollout and update alike, so PPO's ratio starts at 1
        self.device = resolve_device(config.device)
        self.learner = self.model
        self._amp_dtype: torch.dtype | None = None
        if _needs_learner_copy(self.device):
            self.learner = copy.deepcopy(self.model).to(self.device)
            if self.device.type == "cuda":
                self.learner.set_autocast_bf16(False)  # the CPU trunk autocast; CUDA uses TrainConfig.amp
                if config.amp != "off":
                    self._amp_dtype = torch.bfloat16 if config.amp == "bf16" else torch.float16
        elif config.amp != "off":
            warnings.warn(f"TrainConfig.amp={config.amp!r} applies to a CUDA learner only; the learner is on "
                          f"{self.device}, so it runs in float32 (see TrainConfig.bf16 for CPU autocast)", stacklevel=2)
        self._grad_scaler = _grad_scaler_for(self.device, config.amp)
        self.optimizer = torch.optim.Adam(self.learner.parameters(), lr=config.ppo.learning_rate,
                                          eps=config.ppo.adam_eps)
        self.kl_beta = float(config.ppo.kl_beta_init)
        self.update = 0
        self.episodes = 0
        teacher = None
        if config.ppo.imitation_coef > 0:
            from .teacher import RouteTeacher

            teacher = RouteTeacher(envs, only_when_unsafe=config.ppo.imitation_only_unsafe,
                                   label=config.ppo.imitation_label,
                                   stall_gain_m=config.ppo.imitation_stall_gain_m,
                                   mover_worst_case=config.ppo.imitation_mover_worst_case,
                                   mover_zone_m=config.ppo.imitation_mover_zone_m,
                                   mover_zone_label=config.ppo.imitation_mover_zone_label)  # clear error: bad env
        mover_labeler = None
        if config.ppo.mover_aux_coef > 0:
            from .mover_labels import MoverLabeler

            mover_labeler = MoverLabeler(envs, config.ppo.mover_aux_range_m)  # clear error: bad env
        self.collector = collector if collector is not None else RolloutCollector(
            envs, config.reward_terms, config.ppo.gamma, config.ppo.normalize_reward, teacher=teacher,
            mover_labeler=mover_labeler)
        self.replay = None
        if config.ppo.imitation_replay_size > 0:
            from .imitation_replay import LabelledReplay

            self.replay = LabelledReplay(config.ppo.imitation_replay_size)
        self._needs_reset_seed: int | None = int(self.rng.integers(2**31 - 1))
        self.run_dir = None if run_dir is None else Path(run_dir)
        self._writer = None
        self._start_step = 0  # global_step this process started from (0, or the resumed checkpoint's)
        self._episode_log: runs.EpisodeLog | None = None
        if self.run_dir is not None and not _resuming:
            if runs.list_checkpoints(self.run_dir):
                raise ValueError(f"run_dir {self.run_dir} already has checkpoints; use Trainer.resume")
            self.run_dir.mkdir(parents=True, exist_ok=True)
            runs.remove_stale_temp_files(self.run_dir)
            runs.write_run_config(self.run_dir, self.resolved_config())
            # fresh=True: rows a killed, never-checkpointed run left here belong to no checkpoint.
            self._episode_log = runs.EpisodeLog(self.run_dir / "episodes.csv", config.reward_terms, fresh=True)

    # ------------------------------------------------------------------ public API
    @property
    def global_step(self) -> int:
        """Env steps taken so far, summed over the parallel envs."""
        return self.collector.global_step

    def resolved_config(self) -> dict[str, Any]:
        """What config.json holds: {"train": ..., **run_config}."""
        return {"train": self.config.to_dict(), **self.run_config}

    def train(self, num_updates: int | None = None,
              callback: Callable[[dict[str, float]], None] | None = None,
              final_checkpoint: bool = True) -> list[UpdateStats]:
        """Run updates until ``total_env_steps`` is reached, or at most ``num_updates`` more.

        ``callback`` gets each update's metrics (the TensorBoard scalars) for console progress.
        A checkpoint is written every ``checkpoint_every_updates`` and, if ``final_checkpoint``,
        after the last update (a caller stepping one update at a time passes False and saves itself).
        """
        cfg, stats = self.config, []
        done = 0
        while self.global_step < cfg.total_env_steps and (num_updates is None or done < num_updates):
            stats.append(self._one_update(callback))
            done += 1
            if self.run_dir is not None and cfg.checkpoint_every_updates and \
                    self.update % cfg.checkpoint_every_updates == 0:
                self.save_checkpoint()
        if self.run_dir is not None and done and final_checkpoint and not (
                cfg.checkpoint_every_updates and self.update % cfg.checkpoint_every_updates == 0):
            self.save_checkpoint()
        if self._writer is not None:
            self._writer.flush()
        return stats

    def save_checkpoint(self, path: str | Path | None = None) -> Path:
        """Write a checkpoint (default: ``<run_dir>/checkpoints/ckpt_<update>.pt``, then prune old ones)."""
        if path is None:
            if self.run_dir is None:
                raise ValueError("save_checkpoint: no run_dir and no path given")
            path = self.run_dir / "checkpoints" / runs.checkpoint_name(self.update)
        extra = self.extra_state_fn() if self.extra_state_fn is not None else {}
        if not isinstance(extra, dict):
            raise ValueError(f"extra_state_fn must return a dict, got {type(extra).__name__}")
        out = runs.save_checkpoint(path, {
            "train_config": self.config.to_dict(), "run_config": self.run_config,
            "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict() if self.learner is self.model else _to_cpu(self.optimizer.state_dict()),
            "kl_beta": self.kl_beta,
            # fp16 loss scaling (a CUDA learner's --amp fp16): the scale it has grown or backed off to, so a
            # resumed run does not start again from the initial 2^16 and skip steps finding it.
            **({} if self._grad_scaler is None else {"grad_scaler": self._grad_scaler.state_dict()}),
            "counters": {"update": self.update, "global_step": self.global_step, "episodes": self.episodes},
            "rng": {"numpy": self.rng.bit_generator.state, "torch": torch.get_rng_state()},
            "rollout": {**self.collector.state_dict(), "needs_reset_seed": self._needs_reset_seed},
            "extra": extra,
        })
        if self.run_dir is not None and Path(path).parent == self.run_dir / "checkpoints":
            runs.prune_checkpoints(self.run_dir, self.config.keep_checkpoints)
        return out

    @classmethod
    def resume(cls, envs: VectorEnv, run_dir: str | Path, *, checkpoint: str | Path | None = None,
               total_env_steps: int | None = None, torch_threads: int | None = None,
               extra_state_fn: ExtraStateFn | None = None,
               load_extra_state_fn: LoadExtraStateFn | None = None,
               device: str | None = None, amp: str | None = None, collector: Any = None,
               run_config_update: Mapping[str, Any] | None = None) -> "Trainer":
        """Continue a run from ``checkpoint`` (default: its newest). The config comes from the checkpoint;
        ``total_env_steps`` may extend it and ``torch_threads`` replace its thread count (bit-identical
        continuation needs the same count), ``device``/``amp`` the learner's. Episodes logged after the
        checkpoint are dropped from episodes.csv. ``collector`` as in the constructor;
        ``run_config_update`` replaces keys of the saved run config (e.g. the backend it continues on)."""
        run_dir = Path(run_dir)
        path = Path(checkpoint) if checkpoint is not None else runs.latest_checkpoint(run_dir)
        data = runs.load_checkpoint(path)
        try:
            config = TrainConfig.from_dict(data["train_config"], where=f"{path}: train_config")
        except ValueError as e:
            raise runs.CheckpointError(str(e)) from e
        overrides: dict[str, Any] = {k: int(v) for k, v in (("total_env_steps", total_env_steps),
                                                             ("torch_threads", torch_threads)) if v is not None}
        overrides.update({k: str(v) for k, v in (("device", device), ("amp", amp)) if v is not None})
        if config.ppo.anneal_lr and overrides.get("total_env_steps", config.total_env_steps) != config.total_env_steps:
            # The annealed rate is a function of total_env_steps: a new total moves the schedule's end.
            warnings.warn(f"resume from {path}: the learning rate anneals to 0 at total_env_steps, which changes "
                          f"from {config.total_env_steps} to {overrides['total_env_steps']}: the schedule jumps",
                          stacklevel=2)
        if overrides:
            config = TrainConfig.from_dict({**config.to_dict(), **overrides})
        run_config = {**data["run_config"], **(run_config_update or {})}
        self = cls(envs, config, run_dir, run_config=run_config, extra_state_fn=extra_state_fn,
                   load_extra_state_fn=load_extra_state_fn, collector=collector, _resuming=True)
        self._load_state(data, path)
        if self.replay is not None:
            warnings.warn(f"resume from {path}: the imitation replay (PPOConfig.imitation_replay_size) is not "
                          "checkpointed; it refills from the next rollouts (training continues, but not "
                          "bit-identically)", stacklevel=2)
        self._start_step = self.global_step
        run_dir.mkdir(parents=True, exist_ok=True)
        runs.remove_stale_temp_files(run_dir)  # e.g. the temp file of a checkpoint whose write was killed
        runs.write_run_config(run_dir, self.resolved_config())
        self._episode_log = runs.EpisodeLog(run_dir / "episodes.csv", config.reward_terms)
        kept = self._episode_log.truncate_after(self.global_step)
        if kept != self.episodes:
            warnings.warn(f"resume from {path}: episodes.csv holds {kept} episodes up to step {self.global_step}, "
                          f"the checkpoint counted {self.episodes}", stacklevel=2)
        return self

    def close(self) -> None:
        """Close the TensorBoard writer (the envs belong to the caller)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    # ------------------------------------------------------------------ internals
    def _load_state(self, data: dict[str, Any], path: Path) -> None:
        try:
            self.model.load_state_dict(data["model"])
            if self.learner is not self.model:
                self.learner.load_state_dict(self.model.state_dict())
            self.optimizer.load_state_dict(data["optimizer"])  # Adam's state follows its parameters' device
        except (RuntimeError, KeyError, ValueError) as e:
            raise runs.CheckpointError(f"checkpoint {path}: model/optimiser do not fit these envs ({e})") from e
        self.kl_beta = float(data["kl_beta"])
        if self._grad_scaler is not None and data.get("grad_scaler"):
            self._grad_scaler.load_state_dict(data["grad_scaler"])  # absent: a run saved without fp16 starts fresh
        self.update = int(data["counters"]["update"])
        self.episodes = int(data["counters"]["episodes"])
        self.rng.bit_generator.state = data["rng"]["numpy"]
        torch.set_rng_state(data["rng"]["torch"])
        restored = False
        if self.load_extra_state_fn is not None:
            restored = bool(self.load_extra_state_fn(data["extra"]))
        state = data["rollout"]
        self.collector.load_state_dict(state, env_restored=restored)
        if restored:
            self._needs_reset_seed = state["needs_reset_seed"]
        else:
            if self.config.ppo.rollout_mode == "horizon" and state.get("obs") is not None:
                warnings.warn(f"resume from {path}: env state not restored; starting fresh episodes "
                              "(training continues, but not bit-identically)", stacklevel=3)
            self._needs_reset_seed = (self.config.seed * 1_000_003 + self.update) % (2**31 - 1)

    def _lr(self) -> float:
        p = self.config.ppo
        if not p.anneal_lr:
            return p.learning_rate
        return p.learning_rate * max(0.0, 1.0 - self.global_step / self.config.total_env_steps)

    def _imitation_coef(self) -> float:
        """c_im now: ``PPOConfig.imitation_coef``, falling linearly to 0 over ``imitation_decay_steps``."""
        p = self.config.ppo
        if p.imitation_decay_steps <= 0:
            return p.imitation_coef
        return p.imitation_coef * max(0.0, 1.0 - self.global_step / p.imitation_decay_steps)

    def _one_update(self, callback: Callable[[dict[str, float]], None] | None) -> UpdateStats:
        p = self.config.ppo
        t0 = time.perf_counter()
        if p.rollout_mode == "horizon" and self._needs_reset_seed is not None:
            self.collector.reset(self._needs_reset_seed)
            self._needs_reset_seed = None
        horizon = p.horizon_steps if p.rollout_mode == "horizon" else None
        step0 = self.global_step
        rollout, episodes = self.collector.collect(self.model, self.rng, horizon, p.episode_max_steps)
        t1 = time.perf_counter()
        lr = self._lr()
        for g in self.optimizer.param_groups:
            g["lr"] = lr
        batch = rollout.to_batch(p.gamma, p.gae_lambda)
        c_im = self._imitation_coef()
        if self.learner is self.model:
            stats = ppo_update(self.model, self.optimizer, batch, self.kl_beta, p, self.rng, imitation_coef=c_im,
                               replay=self.replay)
        else:
            amp = (torch.autocast(self.device.type, dtype=self._amp_dtype) if self._amp_dtype is not None
                   else contextlib.nullcontext())
            with amp:
                stats = ppo_update(self.learner, self.optimizer, batch_to(batch, self.device), self.kl_beta, p,
                                   self.rng, grad_scaler=self._grad_scaler, imitation_coef=c_im,
                                   replay=self.replay)
            with torch.no_grad():  # the CPU model acts in the next rollout and is what checkpoints hold
                for dst, src in zip(self.model.state_dict().values(), self.learner.state_dict().values()):
                    dst.copy_(src)
        if self.replay is not None and batch.teacher_actions is not None:
            # After the update: the replay is the past rollouts' labels; this rollout's were just learned from.
            self.replay.add(batch.obs, batch.teacher_actions, batch.teacher_weights
                            if batch.teacher_weights is not None else torch.ones(batch.size))
        self.kl_beta = stats.kl_beta
        self.update += 1
        self.episodes += len(episodes)
        t2 = time.perf_counter()
        metrics = self._metrics(stats, episodes, (self.global_step - step0) / max(t2 - t0, 1e-9), t1 - t0, t2 - t1)
        self._log(metrics, episodes)
        if callback is not None:
            callback(metrics)
        return stats

    def _metrics(self, s: UpdateStats, episodes: list[EpisodeRecord], sps: float,
                 rollout_s: float, update_s: float) -> dict[str, float]:
        m = {"losses/policy": s.policy_loss, "losses/value": s.value_loss, "losses/entropy": s.entropy,
             "losses/kl": s.kl, "losses/kl_beta": s.kl_beta, "losses/clip_frac": s.clip_frac,
             "losses/explained_variance": s.explained_variance, "charts/learning_rate": s.learning_rate,
             "charts/steps_per_s": sps, "charts/rollout_s": rollout_s, "charts/update_s": update_s,
             "charts/action_std_mean": float(self.model.policy.log_std.detach().exp().mean()),
             "charts/bf16": float(self.bf16),
             "charts/update": float(self.update), "charts/global_step": float(self.global_step)}
        if self.config.ppo.imitation_coef > 0:
            m["losses/imitation"] = s.imitation_loss
            m["charts/imitation_coef"] = s.imitation_coef
            take = getattr(getattr(self.collector, "teacher", None), "take_counts", None)
            if take is not None:  # shares of this update's labels that counted, and why
                c = take()
                if c["labels"]:
                    m["charts/teacher_unsafe_share"] = c["unsafe"] / c["labels"]
                    m["charts/teacher_stall_share"] = c["stalled"] / c["labels"]
                    m["charts/teacher_mover_zone_share"] = c["mover_zone"] / c["labels"]
        if self.replay is not None:
            m["charts/imitation_replay_states"] = float(len(self.replay))
            if s.imitation_replay_loss is not None:
                m["losses/imitation_replay"] = s.imitation_replay_loss
        if self.config.ppo.mover_aux_coef > 0:
            m["losses/mover_aux"] = s.mover_aux_loss
            take = getattr(getattr(self.collector, "mover_labeler", None), "take_counts", None)
            if take is not None:
                c = take()
                if c["labels"]:
                    m["charts/mover_label_share"] = c["labelled"] / c["labels"]
        extra = getattr(self.collector, "metrics", None)  # e.g. the Ray backend's per-worker rates
        if extra is not None:
            m.update(extra())
        if episodes:
            m["episode/return"] = float(np.mean([e.ret for e in episodes]))
            m["episode/length"] = float(np.mean([e.length for e in episodes]))
            m["episode/success"] = float(np.mean([e.success for e in episodes]))
            m["episode/crash"] = float(np.mean([e.crash for e in episodes]))
            m["episode/collision"] = float(np.mean([e.collision for e in episodes]))
            m["episode/count"] = float(len(episodes))
            for t in self.config.reward_terms:
                m[f"reward/{t}"] = float(np.mean([e.terms[t] for e in episodes]))
            for kind in sorted({e.start_kind for e in episodes if e.start_kind}):
                m[f"success_by_start/{kind}"] = float(np.mean([e.success for e in episodes if e.start_kind == kind]))
        return m

    def _log(self, metrics: dict[str, float], episodes: list[EpisodeRecord]) -> None:
        if self.run_dir is None:
            return
        if self._episode_log is not None:
            self._episode_log.append(
                {"global_step": e.global_step, "env_index": e.env_index, "return": e.ret, "length": e.length,
                 **{f"reward_{t}": e.terms[t] for t in self.config.reward_terms},
                 "success": e.success, "crash": e.crash, "collision": e.collision, "start_kind": e.start_kind}
                for e in episodes)
        if self.update % self.config.log_every_updates == 0:
            writer = self._get_writer()
            for k, v in metrics.items():
                writer.add_scalar(k, v, self.global_step)

    def _get_writer(self):
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter  # imported lazily: it is slow to import
            assert self.run_dir is not None
            # purge_step drops events an interrupted run wrote after the checkpoint we resumed from (or, in
            # a fresh run, any that a killed never-checkpointed run left). It must be that checkpoint's step
            # + 1, not the current one: the writer is made lazily, after this process's first update, whose
            # step a run killed while checkpointing that same update has already logged.
            self._writer = SummaryWriter(str(self.run_dir / "tb"), purge_step=self._start_step + 1)
        return self._writer


def _grad_scaler_for(device: torch.device, amp: str):
    """The loss scaler of an fp16 CUDA learner (None otherwise: bf16 and float32 need none). Tests patch it
    to a CPU scaler to check that its state travels in checkpoints."""
    return torch.amp.GradScaler("cuda") if device.type == "cuda" and amp == "fp16" else None


def _needs_learner_copy(device: torch.device) -> bool:
    """Whether the learner is a copy of the acting model (on another device). Tests patch it to True to run
    the copy path on the CPU, where it must give the same bits as the one-model path."""
    return device.type != "cpu"


def _to_cpu(x: Any) -> Any:
    """``x`` (an optimiser state dict) with every tensor on the CPU, so a checkpoint loads anywhere."""
    if isinstance(x, torch.Tensor):
        return x.detach().cpu()
    if isinstance(x, dict):
        return {k: _to_cpu(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return type(x)(_to_cpu(v) for v in x)
    return x


def batch_to(batch, device: torch.device):
    """A :class:`~scannav.agent.ppo.PPOBatch` with its tensors on ``device``."""
    import dataclasses

    def mv(v):
        if v is None:  # no teacher labels
            return None
        return {k: t.to(device) for k, t in v.items()} if isinstance(v, dict) else v.to(device)

    return dataclasses.replace(batch, **{f.name: mv(getattr(batch, f.name)) for f in dataclasses.fields(batch)})


def load_policy(path: str | Path, observation_space, action_space) -> tuple[ActorCritic, TrainConfig]:
    """Load a checkpoint's networks for evaluation/export (CheckpointError if the file is bad or does not fit)."""
    data = runs.load_checkpoint(path)
    config = TrainConfig.from_dict(data["train_config"], where=f"{path}: train_config")
    model = ActorCritic(observation_space, action_space, config.network)
    try:
        model.load_state_dict(data["model"])
    except RuntimeError as e:
        raise runs.CheckpointError(f"checkpoint {path}: model does not fit the given spaces ({e})") from e
    model.eval()
    return model, config
