"""Truncated GAE against hand-computed numbers, and the rollout's timeout bootstrap."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from fake_env import FlyForwardEnv
from scannav.agent.config import NetworkConfig
from scannav.agent.gae import compute_gae
from scannav.agent.networks import ActorCritic, obs_to_torch
from scannav.agent.rollout import RolloutCollector, make_vector_env

GAMMA, LAM = 0.9, 0.8  # γλ = 0.72


def _example():
    """5 steps, 2 envs. Env 0 terminates at t=2; env 1 is truncated by the time limit at t=1."""
    rewards = np.array([[1, 0], [0, 1], [2, 1], [1, 0], [0, 1]], dtype=np.float64)
    values = np.array([[0.5, 0.2], [1.0, 0.1], [0.2, 0.5], [0.4, 0.3], [0.3, 0.7]])
    # next_values[t] = V(true successor of step t): values[t+1] if not done, the bootstrap 0.6 / 0.4
    # after the last step, V(final_obs) = 2.0 for env 1's truncation (not values[2, 1] = 0.5, the
    # reset obs), and a junk 99.0 for env 0's termination (must be ignored).
    next_values = np.array([[1.0, 0.1], [0.2, 2.0], [99.0, 0.3], [0.3, 0.7], [0.6, 0.4]])
    terminated = np.zeros((5, 2), bool)
    truncated = np.zeros((5, 2), bool)
    terminated[2, 0] = True
    truncated[1, 1] = True
    return rewards, values, next_values, terminated, truncated


def test_gae_hand_computed():
    adv, ret = compute_gae(*_example(), gamma=GAMMA, lam=LAM)
    # Env 0: deltas t4..t0 = 0+0.9*0.6-0.3 = 0.24, 1+0.27-0.4 = 0.87, 2-0.2 = 1.8 (terminated, no
    # bootstrap), 0+0.18-1.0 = -0.82, 1+0.9-0.5 = 1.4.
    # A4 = 0.24; A3 = 0.87+0.72*0.24 = 1.0428; A2 = 1.8 (cut); A1 = -0.82+0.72*1.8 = 0.476;
    # A0 = 1.4+0.72*0.476 = 1.74272.
    # Env 1: deltas t4..t0 = 1+0.36-0.7 = 0.66, 0+0.63-0.3 = 0.33, 1+0.27-0.5 = 0.77,
    # 1+0.9*2.0-0.1 = 2.7 (truncated: bootstrap from V(final_obs)), 0+0.09-0.2 = -0.11.
    # A4 = 0.66; A3 = 0.33+0.72*0.66 = 0.8052; A2 = 0.77+0.72*0.8052 = 1.349744; A1 = 2.7 (cut);
    # A0 = -0.11+0.72*2.7 = 1.834.
    want_adv = np.array([[1.74272, 1.834], [0.476, 2.7], [1.8, 1.349744], [1.0428, 0.8052], [0.24, 0.66]])
    want_ret = want_adv + _example()[1]
    np.testing.assert_allclose(adv, want_adv, rtol=0, atol=1e-6)
    np.testing.assert_allclose(ret, want_ret, rtol=0, atol=1e-6)
    assert adv.dtype == np.float32 and ret.dtype == np.float32


def test_gae_lambda_one_is_discounted_return_to_go():
    # λ = 1, no episode end: A_t + V_t = Σ_k γ^k r_{t+k} + γ^(T-t) V_boot (brute force).
    rng = np.random.default_rng(0)
    T, N, g = 7, 3, 0.95
    r, v = rng.normal(size=(T, N)), rng.normal(size=(T, N))
    boot = rng.normal(size=N)
    nv = np.concatenate([v[1:], boot[None]])
    z = np.zeros((T, N), bool)
    _, ret = compute_gae(r, v, nv, z, z, gamma=g, lam=1.0)
    brute = np.array([[sum(g**k * r[t + k, i] for k in range(T - t)) + g ** (T - t) * boot[i]
                       for i in range(N)] for t in range(T)])
    np.testing.assert_allclose(ret, brute, atol=1e-5)


def test_gae_lambda_zero_is_one_step_td():
    r, v, nv, term, trunc = _example()
    adv, _ = compute_gae(r, v, nv, term, trunc, gamma=GAMMA, lam=0.0)
    want = r + GAMMA * np.where(term, 0.0, nv) - v
    np.testing.assert_allclose(adv, want, atol=1e-6)


def test_gae_rejects_bad_shapes():
    r, v, nv, term, trunc = _example()
    with pytest.raises(ValueError, match="next_values"):
        compute_gae(r, v, nv[:4], term, trunc, gamma=GAMMA, lam=LAM)
    with pytest.raises(ValueError, match="gamma"):
        compute_gae(r, v, nv, term, trunc, gamma=1.5, lam=LAM)


class _Recorder(gym.Wrapper):
    """Keeps every observation step() returned, to know the true final observation independently."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.step_obs: list[dict] = []

    def step(self, action):
        out = self.env.step(action)
        self.step_obs.append({k: v.copy() for k, v in out[0].items()})
        return out


def test_rollout_bootstraps_truncation_from_final_obs():
    """SAME_STEP autoreset: a truncated step's next value is V(final obs), a normal step's is V(next obs)."""
    recs = [_Recorder(FlyForwardEnv(max_steps=3, goal_x_m=6.0)) for _ in range(2)]
    envs = make_vector_env([lambda e=e: e for e in recs])
    torch.manual_seed(0)
    model = ActorCritic(envs.single_observation_space, envs.single_action_space, NetworkConfig())
    col = RolloutCollector(envs, ("motivation",), gamma=0.9, normalize_reward=False)
    col.reset(seed=3)
    ro, episodes = col.collect(model, np.random.default_rng(0), horizon=7)
    assert ro.truncated.sum() >= 2, "the 3-step time limit must truncate within 7 steps"
    with torch.no_grad():
        for t in range(7):
            for i in range(2):
                final = obs_to_torch({k: v[None] for k, v in recs[i].step_obs[t].items()}, model.obs_keys)
                v_final = float(model.value(final)[0])
                if ro.truncated[t, i]:
                    assert ro.next_values[t, i] == pytest.approx(v_final, abs=1e-6)
                    # ... and differs from the value of the reset obs the next step starts from.
                    if t + 1 < 7:
                        assert ro.values[t + 1, i] != pytest.approx(v_final, abs=1e-6)
                elif not ro.terminated[t, i] and t + 1 < 7:
                    assert ro.next_values[t, i] == ro.values[t + 1, i]
    assert all(e.length <= 3 for e in episodes) and len(episodes) >= 2
