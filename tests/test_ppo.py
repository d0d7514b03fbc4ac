"""PPO pieces against direct formulas, plus learning on the fake env."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest
import torch

from fake_env import make_envs
from scannav.agent.config import NetworkConfig, PPOConfig, TrainConfig
from scannav.agent.networks import ActorCritic
from scannav.agent.ppo import PPOBatch, adapt_kl_beta, clipped_surrogate, ppo_loss, ppo_update
from scannav.agent.trainer import Trainer
from gymnasium import spaces


@pytest.mark.parametrize("kl,want", [
    (0.0151, 2.0),   # > 1.5·d_targ: double
    (0.05, 2.0),
    (0.0066, 0.5),   # < d_targ/1.5 = 0.00667: halve
    (0.0, 0.5),
    (0.01, 1.0),     # inside the band: unchanged
    (0.015, 1.0),    # the band's edges are inclusive
    (0.01 / 1.5, 1.0),
])
def test_adaptive_kl_rule(kl, want):
    assert adapt_kl_beta(1.0, kl, 0.01) == pytest.approx(want)


def test_adaptive_kl_bounds():
    assert adapt_kl_beta(8.0, 1.0, 0.01, beta_min=0.1, beta_max=10.0) == 10.0
    assert adapt_kl_beta(0.15, 0.0, 0.01, beta_min=0.1, beta_max=10.0) == 0.1
    with pytest.raises(ValueError, match="kl_target"):
        adapt_kl_beta(1.0, 0.1, 0.0)


def test_clipped_surrogate_matches_piecewise_formula():
    rng = np.random.default_rng(0)
    eps = 0.2
    ratio = rng.uniform(0.3, 2.0, 1000)
    adv = rng.normal(size=1000)
    got = float(clipped_surrogate(torch.from_numpy(ratio), torch.from_numpy(adv), eps))
    # Schulman et al. 2017, Fig. 1: A > 0 caps the gain at r = 1 + ε; A < 0 caps it at r = 1 - ε.
    piecewise = np.where(adv > 0, np.minimum(ratio, 1 + eps) * adv, np.maximum(ratio, 1 - eps) * adv)
    assert got == pytest.approx(piecewise.mean(), rel=1e-12)
    direct = np.minimum(ratio * adv, np.clip(ratio, 1 - eps, 1 + eps) * adv).mean()
    assert got == pytest.approx(direct, rel=1e-12)


def _tiny_model_and_batch(n: int = 32, seed: int = 0):
    torch.manual_seed(seed)
    space = spaces.Dict({"depth": spaces.Box(0.0, 10.0, (8, 8, 1), np.float32)})
    model = ActorCritic(space, spaces.Box(-1, 1, (3,), np.float32), NetworkConfig(hidden_units=32))
    g = torch.Generator().manual_seed(seed)
    obs = {"depth": torch.rand(n, 8, 8, 1, generator=g) * 10}
    with torch.no_grad():
        means = model.policy(obs) + 0.1 * torch.randn(n, 3, generator=g)  # π_old ≠ π so KL > 0
        log_std = model.policy.log_std.detach() - 0.2
        actions = means + torch.exp(log_std) * torch.randn(n, 3, generator=g)
        logprobs = torch.distributions.Normal(means, log_std.exp()).log_prob(actions).sum(-1)
    batch = PPOBatch(obs=obs, actions=actions, logprobs=logprobs, means=means, log_std=log_std,
                     advantages=torch.randn(n, generator=g), returns=torch.randn(n, generator=g),
                     values=torch.zeros(n))
    return model, batch


def test_ppo_loss_is_clip_plus_kl_penalty_plus_value_minus_entropy():
    model, b = _tiny_model_and_batch()
    cfg = PPOConfig(vf_coef=0.7, ent_coef=0.03, norm_adv=False, clip_eps=0.2)
    idx = torch.arange(b.size)
    beta = 3.0
    loss, parts = ppo_loss(model, b, idx, beta, cfg)
    # Independent recomputation with torch.distributions and numpy.
    with torch.no_grad():
        mean, ls = model.policy(b.obs), model.policy.log_std
        new = torch.distributions.Normal(mean, ls.exp().expand_as(mean))
        old = torch.distributions.Normal(b.means, b.log_std.exp().expand_as(mean))
        r = torch.exp(new.log_prob(b.actions).sum(-1) - b.logprobs).numpy().astype(np.float64)
        a = b.advantages.numpy().astype(np.float64)
        l_clip = np.minimum(r * a, np.clip(r, 0.8, 1.2) * a).mean()
        kl = torch.distributions.kl_divergence(old, new).sum(-1).mean().item()
        vl = ((model.value(b.obs) - b.returns) ** 2).mean().item()
        ent = new.entropy()[0].sum().item()
    assert kl > 1e-3
    want = -l_clip + beta * kl + 0.7 * vl - 0.03 * ent
    assert loss.item() == pytest.approx(want, rel=1e-5)
    assert parts["kl"] == pytest.approx(kl, rel=1e-5) and parts["ent"] == pytest.approx(ent, rel=1e-6)


def test_bf16_update_rounds_the_batch_once_and_changes_nothing_else():
    """With bf16 trunks the update stores the normalised batch in bfloat16 once; autocast would round
    the float32 batch the same way in every forward, so losses and gradients must be bit-identical."""
    from scannav.agent.ppo import _normalised_once

    model, b = _tiny_model_and_batch()
    model.set_autocast_bf16(True)
    cfg = PPOConfig()
    idx = torch.arange(b.size)
    once = _normalised_once(model, b)
    assert once.obs.dtype == torch.bfloat16
    with torch.no_grad():
        as_float = dataclasses.replace(b, obs=model.policy.pre(b.obs))
    grads = []
    for batch in (once, as_float):
        model.zero_grad(set_to_none=True)
        loss, _ = ppo_loss(model, batch, idx, 1.0, cfg)
        loss.backward()
        grads.append((loss.detach(), [p.grad.clone() for p in model.parameters()]))
    assert torch.equal(grads[0][0], grads[1][0])
    assert all(torch.equal(g0, g1) for g0, g1 in zip(grads[0][1], grads[1][1]))
    model.set_autocast_bf16(False)
    assert _normalised_once(model, b).obs.dtype == torch.float32


def test_kl_penalty_term_pulls_policy_back_to_old():
    # With zero advantages, no value/entropy weight, the only gradient is β·KL: the update must reduce KL.
    model, b = _tiny_model_and_batch()
    b.advantages = torch.zeros(b.size)
    cfg = PPOConfig(vf_coef=0.0, ent_coef=0.0, norm_adv=False, update_epochs=5, num_minibatches=1,
                    learning_rate=1e-3, kl_beta_init=1.0)
    _, before = ppo_loss(model, b, torch.arange(b.size), 1.0, cfg)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    stats = ppo_update(model, opt, b, 1.0, cfg, np.random.default_rng(0))
    assert stats.kl < before["kl"]
    assert stats.kl_beta == adapt_kl_beta(1.0, stats.kl, cfg.kl_target, cfg.kl_beta_min, cfg.kl_beta_max)


def test_update_moves_mean_towards_positive_advantage_actions():
    model, b = _tiny_model_and_batch(n=64)
    with torch.no_grad():
        target = torch.tensor([0.8, -0.5, 0.3])
        # Advantage = how much closer than the old mean the action is to the target.
        b.advantages = (b.means - target).norm(dim=-1) - (b.actions - target).norm(dim=-1)
        d0 = (model.policy(b.obs) - target).norm(dim=-1).mean()
    cfg = PPOConfig(vf_coef=0.5, ent_coef=0.0, update_epochs=10, num_minibatches=2, learning_rate=3e-3,
                    kl_beta_init=0.01, kl_beta_min=1e-4)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    ppo_update(model, opt, b, 0.01, cfg, np.random.default_rng(0))
    with torch.no_grad():
        d1 = (model.policy(b.obs) - target).norm(dim=-1).mean()
    assert d1 < d0 - 0.05


FAKE_SEEDS = (0, 1, 2)
FAKE_UPDATES = 40


def _fly_forward_history(seed: int) -> list[dict]:
    envs = make_envs(8, size_px=16)
    # One torch thread: on the shared 2-core machine, 2 intra-op threads under contention were ~15x slower.
    cfg = TrainConfig(seed=seed, total_env_steps=8 * 32 * FAKE_UPDATES, torch_threads=1,
                      ppo=PPOConfig(horizon_steps=32, learning_rate=2e-3, num_minibatches=2, update_epochs=4),
                      network=NetworkConfig(hidden_units=64, conv1_stride=2))  # 16 px images: keep 8x8 after conv1
    history: list[dict] = []
    Trainer(envs, cfg, None).train(callback=history.append)
    assert len(history) == FAKE_UPDATES
    return history


@pytest.mark.slow
def test_learns_fly_forward_fake_env():
    """A random policy rarely reaches the goal in time (mean gas 0 → 7.5 m in 30 steps, goal 10 m away).

    The verdict must not depend on the CPU: seeded training is bit-identical on one machine but not
    across AVX2 / AVX-512 / AMX kernels, so one seed against a bar measured the CPU (seed 0 after
    20 updates: 0.53 on AMD EPYC, > 0.6 on the Xeon it was written on). So: 40 updates, 3 seeds,
    and a bar on their majority.

    Measured on a 2-core AMD EPYC (AVX2), seeds 0-5, success over the last 3 updates:
    after 20 updates 0.53 / 0.94 / 1.00 / 0.50 / 0.97 / 0.93 (the old budget was on the knee of the
    curve); after 30: 0.97-1.00; after 40: 0.97-1.00 for every seed. First 2 updates: 0.00-0.13.
    So the bar (each of >= 2 of 3 seeds above 0.8) has ~0.17 of margin per seed and one whole seed
    of slack, while the untrained start (< 0.25) sits far below it. About 13 s per seed.
    """
    passed = 0
    for seed in FAKE_SEEDS:
        t0 = time.perf_counter()
        history = _fly_forward_history(seed)
        first = np.mean([h["episode/success"] for h in history[:2]])
        last = np.mean([h["episode/success"] for h in history[-3:]])
        ret_first = np.mean([h["episode/return"] for h in history[:2]])
        ret_last = np.mean([h["episode/return"] for h in history[-3:]])
        print(f"fake-env seed {seed}: success {first:.2f} -> {last:.2f}, return {ret_first:.2f} -> {ret_last:.2f}, "
              f"{len(history)} updates in {time.perf_counter() - t0:.1f} s")
        assert first < 0.25, f"seed {seed}: the untrained policy already succeeds ({first:.2f})"
        passed += int(last > 0.8 and ret_last > ret_first + 0.8)
    assert passed >= 2, f"only {passed} of {len(FAKE_SEEDS)} seeds learned to fly forward"
