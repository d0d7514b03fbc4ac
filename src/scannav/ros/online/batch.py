"""Transitions of learning after deployment and their PPO batch with GAE (see :mod:`scannav.ros.online`).

A hold, a dropped event or a step gap cuts an episode: GAE bootstraps across
the cut with V(next_obs) (truncation), see :func:`build_batch`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from scannav.agent.gae import compute_gae
from scannav.agent.networks import ActorCritic
from scannav.agent.ppo import PPOBatch


@dataclass
class Transition:
    """One learnable step; its value V(obs) is computed by the learner thread when the batch is built."""

    obs: dict[str, np.ndarray]
    action_raw: np.ndarray
    logprob: float
    mean: np.ndarray
    log_std: np.ndarray
    reward: float
    """Reward used for learning (scaled if the run normalises rewards)."""
    terms: dict[str, float]
    """Raw reward terms."""
    terminated: bool
    next_obs: dict[str, np.ndarray] | None
    """Observation after the step (the next transition's ``obs`` object when contiguous); None after a hold."""


def build_batch(trs: list[Transition], model: ActorCritic, gamma: float, lam: float
                ) -> tuple[PPOBatch, np.ndarray, np.ndarray]:
    """PPOBatch of ``trs`` (one drone, time order) with GAE; also returns values and next_values (T,).

    A step is contiguous with the next when its ``next_obs`` *is* the next
    step's ``obs``; any other non-terminal step is a cut (truncation), bootstrapped
    with V(next_obs). The last step is bootstrapped the same way (the horizon end).
    """
    T, keys = len(trs), model.obs_keys
    obs = {k: torch.from_numpy(np.stack([tr.obs[k] for tr in trs])) for k in keys}
    term = np.array([tr.terminated for tr in trs])
    contiguous = np.array([i + 1 < T and trs[i].next_obs is trs[i + 1].obs for i in range(T)])
    trunc = ~term & ~contiguous
    cut = np.flatnonzero(trunc)
    if any(trs[i].next_obs is None for i in cut):
        raise ValueError("build_batch: a non-terminal transition has no next_obs to bootstrap from")
    with torch.no_grad():
        values = model.value(obs).numpy().astype(np.float64)
        next_values = np.zeros(T)
        next_values[:-1] = values[1:]
        if cut.size:
            nxt = {k: torch.from_numpy(np.stack([trs[i].next_obs[k] for i in cut])) for k in keys}
            next_values[cut] = model.value(nxt).numpy()
    rewards = np.array([tr.reward for tr in trs])
    adv, ret = compute_gae(rewards[:, None], values[:, None], next_values[:, None], term[:, None],
                           trunc[:, None], gamma, lam)
    batch = PPOBatch(obs=obs, actions=torch.from_numpy(np.stack([tr.action_raw for tr in trs])),
                     logprobs=torch.tensor([tr.logprob for tr in trs], dtype=torch.float32),
                     means=torch.from_numpy(np.stack([tr.mean for tr in trs])),
                     log_std=torch.from_numpy(trs[0].log_std.copy()),
                     advantages=torch.from_numpy(adv[:, 0]), returns=torch.from_numpy(ret[:, 0]),
                     values=torch.from_numpy(values.astype(np.float32)))
    return batch, values, next_values
