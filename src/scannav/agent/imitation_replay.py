"""A replay buffer of the privileged teacher's labelled states, so each label is learned from more than once.

Beyond the paper (§3 trains SCAN by PPO alone; :mod:`scannav.agent.teacher` adds the teacher's labels). The
imitation term of a PPO update sees the rollout's labelled states ``update_epochs`` times and then drops them.
With nearest-safe labels only the states where the policy's own action is unsafe count, about a tenth of the
steps, and in front of a moving wall or net they are the states that tell an opening gap from a closing one.
The eighth session's probe (reports/notes.md, "Frame differences and an auxiliary mover task") found that this
kind of distinction is learnable from two frames given some 40k labelled states, far more than one update holds
(~1k). Keeping the labelled states of past rollouts, as DAgger aggregates its data set (Ross et al. 2011), lets
each minibatch also regress the policy mean on a sample of them (``PPOConfig.imitation_replay_size``).

The labels stay valid as the policy changes: a nearest-safe label is a safe action that makes progress from
that state, whatever policy reached it. The buffer holds raw observations (uint8 RGB, float32 depth, the goal
vector), never the teacher's privileged state, and it is not checkpointed (at 57.4 kB a state with two
frames, 40k states are 2.3 GB): a resumed run refills it from its next rollouts.
"""

from __future__ import annotations

import numpy as np
import torch


class LabelledReplay:
    """FIFO buffer of up to ``capacity`` (observation, teacher label) pairs, the states whose label weight is > 0.

    ``add`` takes a flat batch (the observations of a :class:`~scannav.agent.ppo.PPOBatch`, its teacher actions
    and weights); ``sample`` draws with replacement from what is held, using the caller's seeded Generator.
    """

    def __init__(self, capacity: int) -> None:
        if isinstance(capacity, bool) or not isinstance(capacity, (int, np.integer)) or capacity < 1:
            raise ValueError(f"LabelledReplay: capacity must be an integer >= 1, got {capacity!r}")
        self.capacity = int(capacity)
        self._obs: dict[str, torch.Tensor] | None = None
        self._labels: torch.Tensor | None = None
        self._next = 0
        self._size = 0

    def __len__(self) -> int:
        return self._size

    @property
    def bytes_per_state(self) -> int:
        """Bytes one held state takes (its observation and label); 0 before the first :meth:`add`."""
        if self._obs is None:
            return 0
        return sum(v[0].numel() * v.element_size() for v in self._obs.values()) + self._labels[0].numel() * 4

    def add(self, obs: dict[str, torch.Tensor], labels: torch.Tensor, weights: torch.Tensor) -> int:
        """Keep the states of ``obs`` (dict of (B, ...) tensors) whose ``weights`` (B,) are > 0, with their
        ``labels`` (B, A); the oldest are overwritten once the buffer is full. Returns how many were added."""
        if not isinstance(obs, dict) or not obs:
            raise ValueError("LabelledReplay.add: obs must be a non-empty dict of raw observation tensors")
        n = int(labels.shape[0])
        if weights.shape != (n,) or any(int(v.shape[0]) != n for v in obs.values()):
            raise ValueError(f"LabelledReplay.add: obs, labels ({tuple(labels.shape)}) and weights "
                             f"({tuple(weights.shape)}) must have the same batch size")
        keep = torch.nonzero(weights > 0).flatten()[-self.capacity:]  # more than fit: the newest
        k = int(keep.numel())
        if k == 0:
            return 0
        if self._obs is None:
            self._obs = {key: torch.empty((self.capacity, *v.shape[1:]), dtype=v.dtype) for key, v in obs.items()}
            self._labels = torch.empty((self.capacity, *labels.shape[1:]), dtype=torch.float32)
        elif set(obs) != set(self._obs):
            raise ValueError(f"LabelledReplay.add: observation keys {sorted(obs)} differ from the buffer's "
                             f"{sorted(self._obs)}")
        slots = (self._next + torch.arange(k)) % self.capacity
        for key, v in obs.items():
            self._obs[key][slots] = v[keep].to(self._obs[key].dtype)
        self._labels[slots] = labels[keep].to(torch.float32)
        self._next = (self._next + k) % self.capacity
        self._size = min(self.capacity, self._size + k)
        return k

    def sample(self, batch_size: int, rng: np.random.Generator) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        """(observations, labels) of ``batch_size`` states drawn uniformly with replacement by ``rng``."""
        if self._size == 0:
            raise ValueError("LabelledReplay.sample: the buffer is empty")
        if batch_size < 1:
            raise ValueError(f"LabelledReplay.sample: batch_size must be >= 1, got {batch_size}")
        idx = torch.from_numpy(rng.integers(0, self._size, size=int(batch_size)))
        return {k: v[idx] for k, v in self._obs.items()}, self._labels[idx]
