"""The policy the node serves while learning: Gaussian samples remembered for PPO (see :mod:`scannav.ros.online`).

:class:`SamplingPolicy` wraps the torch policy network, samples ``mean + std *
noise`` (noise from a seeded numpy Generator) and remembers the raw sample,
its log-prob and the weights' version for the step, so the policy protocol
(``act(obs) -> (3,)``) is unchanged. The learner pairs the record the core
hands its listener with the sample by the identity of the observation dict
(the core passes the same dict to both), and swaps new weights in under a
lock (a reference swap: the tick thread never waits for an update).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
import torch

from scannav.agent.networks import PolicyNet, gaussian_log_prob


@dataclass(frozen=True)
class Sample:
    """One stochastic action as the acting policy drew it."""

    obs: dict
    """The observation dict it was computed from (pairs the sample with its StepRecord by identity)."""
    action_raw: np.ndarray
    """(A,) float32 unclipped ``mean + std * noise`` (what PPO's ratio uses)."""
    logprob: float
    """log π(action_raw | obs) of the acting weights."""
    mean: np.ndarray
    """(A,) float32 action mean."""
    log_std: np.ndarray
    """(A,) float32 log-std."""
    version: int
    """Number of updates behind the acting weights."""


class SamplingPolicy:
    """The policy the node serves while learning: Gaussian samples, weights swapped atomically by the learner."""

    def __init__(self, net: PolicyNet, obs_keys: tuple[str, ...], image_hw: tuple[int, int] | None,
                 rng: np.random.Generator, frame_stride: int = 1) -> None:
        self.obs_keys = tuple(obs_keys)
        if image_hw is not None:
            self.image_hw = (int(image_hw[0]), int(image_hw[1]))
        self.frame_stack = int(net.pre.frame_stack)
        """Frames per image key the network reads (the node's core then feeds its rolling frame buffer)."""
        self.frame_stride = int(frame_stride)
        """Decisions between those frames (the run's ``EnvConfig.frame_stride``; the network cannot show it)."""
        self._rng = rng  # used only on the acting (tick) thread
        self._lock = threading.Lock()
        self._net, self._version = net, 0
        self._last: Sample | None = None

    @property
    def version(self) -> int:
        """Updates behind the weights now acting."""
        with self._lock:
            return self._version

    @property
    def net(self) -> PolicyNet:
        """The policy network acting now (read-only for callers)."""
        with self._lock:
            return self._net

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Sample an action (3,) in [-1, 1] for one observation and remember the raw sample."""
        with self._lock:  # held for the reference only, never during a forward pass
            net, version = self._net, self._version
        x = {k: torch.from_numpy(np.ascontiguousarray(obs[k])[None]) for k in self.obs_keys}
        with torch.no_grad():
            mean = net(x)[0]
            log_std = net.log_std.detach()
            noise = torch.from_numpy(self._rng.standard_normal(mean.shape[0]).astype(np.float32))
            raw = mean + torch.exp(log_std) * noise
            logp = float(gaussian_log_prob(raw[None], mean[None], log_std[None])[0])
        self._last = Sample(obs, raw.numpy().copy(), logp, mean.numpy().copy(), log_std.numpy().copy(), version)
        return np.clip(raw.numpy().astype(np.float64), -1.0, 1.0)  # the env clips the same way

    def take(self, obs: dict) -> Sample | None:
        """The sample drawn for ``obs`` (the same dict object), or None if the last act was for another."""
        s = self._last
        return s if s is not None and s.obs is obs else None

    def swap(self, net: PolicyNet) -> int:
        """Make ``net`` (which no one else mutates) the acting network; returns the new version."""
        with self._lock:
            self._net, self._version = net, self._version + 1
            return self._version
