"""Truncated generalised advantage estimation (Schulman et al. 2016; paper §3).

Arrays are time-major, shape (T, N): T steps of N parallel envs.

The caller gives, for every step t, ``next_values[t]`` = V of the *true*
successor state s'_t of step t:

* not done: V(obs_{t+1}), i.e. ``values[t + 1]`` (or the bootstrap value of
  the observation after the rollout for t = T - 1);
* truncated by the time limit: V(final_obs), the value of the real last
  observation, *not* of the reset observation that replaced it. A time limit is
  not part of the task, so the return is bootstrapped ("Handle timeout by
  bootstrapping with value function", SB3);
* terminated (goal, crash): ignored, because the return ends there.

Then::

    delta_t = r_t + γ (1 - terminated_t) next_values[t] - values[t]
    A_t     = delta_t + γ λ (1 - done_t) A_{t+1},     done = terminated | truncated
    R_t     = A_t + values[t]                           (the value target)

The recursion is cut at every episode end (done), whether or not it bootstraps.
"""

from __future__ import annotations

import numpy as np


def compute_gae(
    rewards: np.ndarray,
    values: np.ndarray,
    next_values: np.ndarray,
    terminated: np.ndarray,
    truncated: np.ndarray,
    gamma: float,
    lam: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Advantages and value targets (returns), both float32 (T, N). See the module docstring."""
    rewards = np.asarray(rewards, dtype=np.float64)
    shape = rewards.shape
    if rewards.ndim != 2:
        raise ValueError(f"rewards must be (T, N), got shape {shape}")
    arrays = {"values": values, "next_values": next_values, "terminated": terminated, "truncated": truncated}
    for name, arr in arrays.items():
        if np.shape(arr) != shape:
            raise ValueError(f"{name} must have the shape of rewards {shape}, got {np.shape(arr)}")
    if not (0.0 <= gamma <= 1.0 and 0.0 <= lam <= 1.0):
        raise ValueError(f"gamma and lam must be in [0, 1], got gamma={gamma}, lam={lam}")
    values = np.asarray(values, dtype=np.float64)
    next_values = np.asarray(next_values, dtype=np.float64)
    term = np.asarray(terminated, dtype=bool)
    done = term | np.asarray(truncated, dtype=bool)
    # A terminated step's next value is irrelevant; zeroing it also drops NaN/garbage placeholders.
    boot = np.where(term, 0.0, next_values)
    deltas = rewards + gamma * boot - values
    adv = np.zeros(shape, dtype=np.float64)
    running = np.zeros(shape[1], dtype=np.float64)
    for t in range(shape[0] - 1, -1, -1):
        running = deltas[t] + gamma * lam * np.where(done[t], 0.0, running)
        adv[t] = running
    return adv.astype(np.float32), (adv + values).astype(np.float32)
