"""Running statistics used to scale rewards; their state is part of every checkpoint.

Observations need no running statistics: the networks normalise RGB by 1/255
and depth by the camera range (see :mod:`scannav.agent.networks`), and those
constants are buffers in the model's ``state_dict``.
"""

from __future__ import annotations

import numpy as np


class RunningMeanStd:
    """Mean and variance of a stream of scalars (parallel-merge formula of Chan et al. 1979), float64."""

    def __init__(self) -> None:
        self.mean = 0.0
        self.var = 1.0
        self.count = 1e-4  # as in OpenAI baselines: avoids a division by zero before the first update

    def update(self, x: np.ndarray) -> None:
        """Fold a batch of samples into the statistics."""
        x = np.asarray(x, dtype=np.float64).ravel()
        if x.size == 0:
            return
        b_mean, b_var, b_count = float(x.mean()), float(x.var()), x.size
        delta = b_mean - self.mean
        tot = self.count + b_count
        self.mean += delta * b_count / tot
        m2 = self.var * self.count + b_var * b_count + delta * delta * self.count * b_count / tot
        self.var = m2 / tot
        self.count = tot

    def state_dict(self) -> dict[str, float]:
        """Plain-float state (checkpoint friendly)."""
        return {"mean": self.mean, "var": self.var, "count": self.count}

    def load_state_dict(self, state: dict[str, float]) -> None:
        """Restore from :meth:`state_dict`."""
        self.mean, self.var, self.count = float(state["mean"]), float(state["var"]), float(state["count"])


class RewardScaler:
    """Divide rewards by the running std of the per-env discounted return (as gymnasium's NormalizeReward).

    Only the rewards used for learning are scaled; logged returns stay raw.
    """

    def __init__(self, num_envs: int, gamma: float, epsilon: float = 1e-8) -> None:
        self.gamma = gamma
        self.epsilon = epsilon
        self.returns = np.zeros(num_envs, dtype=np.float64)
        self.rms = RunningMeanStd()

    def __call__(self, rewards: np.ndarray, dones: np.ndarray) -> np.ndarray:
        """Update with this step's rewards (N,) and return them scaled; ``dones`` ends each env's return."""
        self.returns = self.returns * self.gamma + np.asarray(rewards, dtype=np.float64)
        self.rms.update(self.returns)
        self.returns[np.asarray(dones, dtype=bool)] = 0.0
        return (np.asarray(rewards, dtype=np.float64) / np.sqrt(self.rms.var + self.epsilon)).astype(np.float32)

    def state_dict(self) -> dict:
        """Checkpoint state (numpy array and floats)."""
        return {"returns": self.returns.copy(), "rms": self.rms.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        """Restore from :meth:`state_dict`."""
        returns = np.asarray(state["returns"], dtype=np.float64)
        if returns.shape != self.returns.shape:
            raise ValueError(f"reward scaler: saved state has {returns.shape[0]} envs, this run has {self.returns.shape[0]}")
        self.returns = returns.copy()
        self.rms.load_state_dict(state["rms"])
