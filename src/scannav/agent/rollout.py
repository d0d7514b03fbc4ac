"""Rollouts over a ``gymnasium.vector.VectorEnv`` (paper §3, Algorithm 1).

Autoreset mode: **SAME_STEP** is required. On the step where env i ends, the
vector env returns the *reset* observation of the next episode in ``obs[i]``,
the true last observation in ``info["final_obs"][i]`` and the last step's info
in ``info["final_info"]`` (with masks ``info["_final_obs"]``,
``info["_final_info"]``); this is what gymnasium 1.x ``SyncVectorEnv`` /
``AsyncVectorEnv(autoreset_mode=AutoresetMode.SAME_STEP)`` do, and what a
native batched vector env must do too. Compared with NEXT_STEP, no step of the
rollout is a dummy "reset" step that would have to be masked out, and the
value of a time-limit truncation is bootstrapped from V(final_obs) directly.
``info["final_obs"]`` may be an object array of per-env observation dicts
(gymnasium) or a dict of batched arrays (native envs).

Randomness: the Gaussian action noise is drawn from the passed numpy Generator.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from .gae import compute_gae
from .networks import ActorCritic, obs_to_torch
from .normalize import RewardScaler
from .ppo import PPOBatch


def make_vector_env(env_fns: Sequence[Callable[[], gym.Env]], vectorization: str = "sync") -> VectorEnv:
    """Wrap single envs in a gymnasium vector env with SAME_STEP autoreset.

    ``"sync"`` (default) steps the envs in this process: on 2 cores, with the
    ray caster already parallel in numba, worker processes only add IPC cost.
    ``"async"`` runs one subprocess per env.
    """
    if vectorization == "sync":
        return gym.vector.SyncVectorEnv(list(env_fns), autoreset_mode=AutoresetMode.SAME_STEP)
    if vectorization == "async":
        return gym.vector.AsyncVectorEnv(list(env_fns), autoreset_mode=AutoresetMode.SAME_STEP)
    raise ValueError(f"vectorization must be 'sync' or 'async', got {vectorization!r}")


def check_vector_env(envs: VectorEnv) -> None:
    """Raise ValueError unless ``envs`` follows the contract the rollout relies on."""
    mode = envs.metadata.get("autoreset_mode")
    if mode not in (AutoresetMode.SAME_STEP, AutoresetMode.SAME_STEP.value):
        raise ValueError(f"vector env: autoreset_mode must be AutoresetMode.SAME_STEP, got {mode!r} "
                         "(build it with scannav.agent.rollout.make_vector_env)")
    if not isinstance(envs.single_observation_space, spaces.Dict):
        raise ValueError(f"vector env: single_observation_space must be a Dict, got {envs.single_observation_space}")
    act = envs.single_action_space
    if not isinstance(act, spaces.Box) or len(act.shape) != 1:
        raise ValueError(f"vector env: single_action_space must be a 1-D Box, got {act}")


@dataclass
class EpisodeRecord:
    """One finished episode (a row of episodes.csv)."""

    global_step: int
    """Env steps taken by the whole run when the episode ended (summed over envs)."""
    env_index: int
    """Which of the parallel envs."""
    ret: float
    """Undiscounted, unscaled return."""
    length: int
    """Steps."""
    terms: dict[str, float]
    """Per reward term, the episode's sum of ``info["reward/<term>"]``."""
    success: bool
    """Goal reached (``info["success"]`` of the last step)."""
    crash: bool
    """Any ground-truth contact during the episode (``info["crash"]``)."""
    collision: bool
    """Any onboard-detected collision during the episode (``info["collision"]``)."""
    start_kind: str
    """How the episode started: "D", "RSP" or "CSS" ("" if the env does not say)."""


@dataclass
class Rollout:
    """Time-major rollout data, (T, N, ...)."""

    obs: dict[str, torch.Tensor]
    actions: torch.Tensor
    logprobs: torch.Tensor
    means: torch.Tensor
    log_std: torch.Tensor
    values: np.ndarray
    rewards: np.ndarray
    next_values: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    valid: np.ndarray
    """(T, N) bool: False for steps an env took after its episode in "episode" mode (never learned from)."""
    raw_rewards: np.ndarray | None = None
    """(T, N) float64, the env's rewards before any scaling (``rewards`` is what GAE uses); the Ray
    backend's learner applies the run's one reward scaler to these."""
    teacher_actions: torch.Tensor | None = None
    """(T, N, A) the privileged teacher's action at each observation (None: no teacher)."""
    teacher_weights: torch.Tensor | None = None
    """(T, N) each label's weight in the imitation loss (1, or 0 where the teacher does not intervene)."""
    mover_labels: torch.Tensor | None = None
    """(T, N, 3) the body-frame direction of motion of the mover in view at each observation (None: no labeler)."""
    mover_weights: torch.Tensor | None = None
    """(T, N) 1 where a mover was in view and within range of the drone (a label), else 0."""

    def to_batch(self, gamma: float, lam: float) -> PPOBatch:
        """GAE over the rollout, then flatten the valid steps into a :class:`PPOBatch`."""
        adv, ret = compute_gae(self.rewards, self.values, self.next_values, self.terminated, self.truncated,
                               gamma, lam)
        keep = torch.from_numpy(self.valid.reshape(-1))

        def flat(x: torch.Tensor) -> torch.Tensor:
            return x.reshape(-1, *x.shape[2:])[keep]

        return PPOBatch(
            obs={k: flat(v) for k, v in self.obs.items()}, actions=flat(self.actions),
            logprobs=flat(self.logprobs), means=flat(self.means), log_std=self.log_std,
            advantages=flat(torch.from_numpy(adv)), returns=flat(torch.from_numpy(ret)),
            values=flat(torch.from_numpy(self.values.astype(np.float32))),
            teacher_actions=None if self.teacher_actions is None else flat(self.teacher_actions),
            teacher_weights=None if self.teacher_weights is None else flat(self.teacher_weights),
            mover_labels=None if self.mover_labels is None else flat(self.mover_labels),
            mover_weights=None if self.mover_weights is None else flat(self.mover_weights),
        )


def _get(info: dict[str, Any], key: str, i: int, default: Any) -> Any:
    """``info[key][i]`` if present and unmasked (gymnasium vector-info convention), else default."""
    if key not in info:
        return default
    mask = info.get("_" + key)
    if mask is not None and not bool(mask[i]):
        return default
    return info[key][i]


def _final_obs(info: dict[str, Any], idx: np.ndarray, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    final = info.get("final_obs")
    if final is None:
        raise ValueError("vector env: an episode ended but info has no 'final_obs' (autoreset_mode must be SAME_STEP)")
    if isinstance(final, dict):
        return {k: np.asarray(final[k])[idx] for k in keys}
    return {k: np.stack([np.asarray(final[i][k]) for i in idx]) for k in keys}


@dataclass
class _EpisodeAcc:
    ret: np.ndarray
    length: np.ndarray
    terms: np.ndarray
    crash: np.ndarray
    collision: np.ndarray
    start_kind: list[str] = field(default_factory=list)

    @staticmethod
    def zeros(n: int, k: int) -> "_EpisodeAcc":
        return _EpisodeAcc(np.zeros(n), np.zeros(n, np.int64), np.zeros((n, k)), np.zeros(n, bool),
                           np.zeros(n, bool), [""] * n)

    def clear(self, i: int) -> None:
        self.ret[i] = 0.0
        self.length[i] = 0
        self.terms[i] = 0.0
        self.crash[i] = self.collision[i] = False


class RolloutCollector:
    """Steps a vector env with a policy and keeps the state that spans rollouts (current obs, episode sums)."""

    def __init__(self, envs: VectorEnv, reward_terms: Sequence[str], gamma: float, normalize_reward: bool,
                 teacher: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None,
                 mover_labeler: Callable[[], tuple[np.ndarray, np.ndarray]] | None = None) -> None:
        """``teacher``: called before each step with the policy's mean actions (N, A), gives the (N, A) labels
        of the current observations and their (N,) weights (:class:`~scannav.agent.teacher.RouteTeacher`);
        they are recorded, never executed. ``mover_labeler``: called before each step, gives the (N, 3)
        auxiliary mover labels of the current observations and their (N,) weights
        (:class:`~scannav.agent.mover_labels.MoverLabeler`)."""
        check_vector_env(envs)
        self.envs = envs
        self.teacher = teacher
        self.mover_labeler = mover_labeler
        self.num_envs = int(envs.num_envs)
        self.reward_terms = tuple(reward_terms)
        self.scaler = RewardScaler(self.num_envs, gamma) if normalize_reward else None
        self.obs: dict[str, np.ndarray] | None = None
        self.global_step = 0
        self.acc = _EpisodeAcc.zeros(self.num_envs, len(self.reward_terms))

    def metrics(self) -> dict[str, float]:
        """TensorBoard scalars of the env itself: ``charts/difficulty`` for a procgen env with a curriculum."""
        d = getattr(self.envs, "difficulty", None)
        return {} if d is None else {"charts/difficulty": float(d)}

    def reset(self, seed: int | None) -> None:
        """Reset all envs (seeded) and discard the episode sums."""
        obs, info = self.envs.reset(seed=seed)
        self.obs = {k: np.array(v, copy=True) for k, v in obs.items()}
        self.acc = _EpisodeAcc.zeros(self.num_envs, len(self.reward_terms))
        for i in range(self.num_envs):
            self.acc.start_kind[i] = str(_get(info, "start_kind", i, ""))
        if self.scaler is not None:
            self.scaler.returns[:] = 0.0

    def collect(self, model: ActorCritic, rng: np.random.Generator, horizon: int | None,
                max_steps: int = 10_000) -> tuple[Rollout, list[EpisodeRecord]]:
        """Collect ``horizon`` steps per env, or (horizon None) reset and run one full episode per env."""
        episode_mode = horizon is None
        if episode_mode:
            self.reset(int(rng.integers(2**31 - 1)))
        elif self.obs is None:
            raise ValueError("RolloutCollector.collect: call reset() first")
        assert self.obs is not None
        keys, n = model.obs_keys, self.num_envs
        adim = model.action_dim
        bufs: dict[str, list] = {k: [] for k in ("obs", "act", "logp", "mean", "val", "rew", "nval", "term",
                                                 "trunc", "valid", "raw", "teach", "tw", "mv", "mw")}
        episodes: list[EpisodeRecord] = []
        finished = np.zeros(n, dtype=bool)
        t = 0
        while True:
            if episode_mode and finished.all():
                break
            if not episode_mode and t >= horizon:
                break
            if t >= max_steps:
                raise ValueError(f"rollout: no episode end after {max_steps} steps (episode_max_steps); "
                                 "the env needs a time limit")
            obs_t = obs_to_torch(self.obs, keys)
            noise = torch.from_numpy(rng.standard_normal((n, adim)).astype(np.float32))
            action, logp, mean, value = model.act(obs_t, noise)
            env_action = model.clip_action(action).numpy()
            if self.teacher is not None:  # labels of this observation: read before the step moves the drones
                labels, weights = self.teacher(mean.numpy())
                bufs["teach"].append(torch.from_numpy(np.asarray(labels, dtype=np.float32)))
                bufs["tw"].append(torch.from_numpy(np.asarray(weights, dtype=np.float32)))
            if self.mover_labeler is not None:  # likewise: the movers' state this observation shows
                labels, weights = self.mover_labeler()
                bufs["mv"].append(torch.from_numpy(np.asarray(labels, dtype=np.float32)))
                bufs["mw"].append(torch.from_numpy(np.asarray(weights, dtype=np.float32)))
            next_obs, reward, term, trunc, info = self.envs.step(env_action)
            reward = np.asarray(reward, dtype=np.float64)
            term, trunc = np.asarray(term, dtype=bool), np.asarray(trunc, dtype=bool)
            done = term | trunc
            valid = ~finished
            nval = np.zeros(n, dtype=np.float32)
            tr_idx = np.flatnonzero(trunc)
            if tr_idx.size:
                # Time-limit truncation: bootstrap from the value of the true final observation.
                with torch.no_grad():
                    nval[tr_idx] = model.value(obs_to_torch(_final_obs(info, tr_idx, keys), keys)).numpy()
            self.global_step += n
            episodes.extend(self._account(reward, done, info, valid))
            scaled = self.scaler(reward, done) if self.scaler is not None else reward.astype(np.float32)
            for k, v in (("obs", obs_t), ("act", action), ("logp", logp), ("mean", mean),
                         ("val", value.numpy()), ("rew", scaled), ("nval", nval), ("term", term),
                         ("trunc", trunc), ("valid", valid), ("raw", reward)):
                bufs[k].append(v)
            self.obs = {k: np.array(v, copy=True) for k, v in next_obs.items()}
            if episode_mode:
                finished |= done
            t += 1
        with torch.no_grad():
            last_value = model.value(obs_to_torch(self.obs, keys)).numpy()
        values = np.stack(bufs["val"])
        next_values = np.concatenate([values[1:], last_value[None]], axis=0)
        trunc_all = np.stack(bufs["trunc"])
        next_values = np.where(trunc_all, np.stack(bufs["nval"]), next_values).astype(np.float32)
        rollout = Rollout(
            obs={k: torch.stack([o[k] for o in bufs["obs"]]) for k in keys},
            actions=torch.stack(bufs["act"]), logprobs=torch.stack(bufs["logp"]), means=torch.stack(bufs["mean"]),
            log_std=model.policy.log_std.detach().clone(), values=values, rewards=np.stack(bufs["rew"]),
            next_values=next_values, terminated=np.stack(bufs["term"]), truncated=trunc_all,
            valid=np.stack(bufs["valid"]), raw_rewards=np.stack(bufs["raw"]),
            teacher_actions=torch.stack(bufs["teach"]) if bufs["teach"] else None,
            teacher_weights=torch.stack(bufs["tw"]) if bufs["tw"] else None,
            mover_labels=torch.stack(bufs["mv"]) if bufs["mv"] else None,
            mover_weights=torch.stack(bufs["mw"]) if bufs["mw"] else None,
        )
        return rollout, episodes

    def _account(self, reward: np.ndarray, done: np.ndarray, info: dict[str, Any],
                 valid: np.ndarray) -> list[EpisodeRecord]:
        """Add this step to the episode sums; emit records for valid episodes that ended."""
        acc, out = self.acc, []
        final_info = info.get("final_info")
        if final_info is None and done.any():
            raise ValueError("vector env: an episode ended but info has no 'final_info' "
                             "(autoreset_mode must be SAME_STEP)")
        for i in range(self.num_envs):
            step_info = final_info if done[i] else info
            acc.ret[i] += reward[i]
            acc.length[i] += 1
            for j, term in enumerate(self.reward_terms):
                acc.terms[i, j] += float(_get(step_info, "reward/" + term, i, 0.0))
            acc.crash[i] |= bool(_get(step_info, "crash", i, False))
            acc.collision[i] |= bool(_get(step_info, "collision", i, False))
            kind = _get(step_info, "start_kind", i, None)
            if kind is not None:
                acc.start_kind[i] = str(kind)
            if done[i]:
                if valid[i]:
                    out.append(EpisodeRecord(
                        global_step=self.global_step, env_index=i, ret=float(acc.ret[i]),
                        length=int(acc.length[i]),
                        terms={t: float(acc.terms[i, j]) for j, t in enumerate(self.reward_terms)},
                        success=bool(_get(step_info, "success", i, False)), crash=bool(acc.crash[i]),
                        collision=bool(acc.collision[i]), start_kind=acc.start_kind[i]))
                acc.clear(i)
                # The top-level info of a done env is the reset info of its next episode (SAME_STEP).
                acc.start_kind[i] = str(_get(info, "start_kind", i, ""))
        return out

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue mid-episode (numpy arrays and plain types)."""
        return {
            "obs": None if self.obs is None else {k: v.copy() for k, v in self.obs.items()},
            "global_step": self.global_step,
            "ep_return": self.acc.ret.copy(), "ep_length": self.acc.length.copy(),
            "ep_terms": self.acc.terms.copy(), "ep_crash": self.acc.crash.copy(),
            "ep_collision": self.acc.collision.copy(), "ep_start_kind": list(self.acc.start_kind),
            "reward_scaler": None if self.scaler is None else self.scaler.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any], env_restored: bool) -> None:
        """Restore counters and scaler; the saved obs and episode sums only if the envs were restored too."""
        self.global_step = int(state["global_step"])
        if self.scaler is not None and state.get("reward_scaler") is not None:
            self.scaler.load_state_dict(state["reward_scaler"])
        if env_restored and state.get("obs") is not None:
            if len(state["ep_start_kind"]) != self.num_envs:
                raise ValueError(f"rollout state: saved for {len(state['ep_start_kind'])} envs, have {self.num_envs}")
            self.obs = {k: np.asarray(v).copy() for k, v in state["obs"].items()}
            self.acc = _EpisodeAcc(np.asarray(state["ep_return"], np.float64).copy(),
                                   np.asarray(state["ep_length"], np.int64).copy(),
                                   np.asarray(state["ep_terms"], np.float64).copy(),
                                   np.asarray(state["ep_crash"], bool).copy(),
                                   np.asarray(state["ep_collision"], bool).copy(),
                                   [str(s) for s in state["ep_start_kind"]])
