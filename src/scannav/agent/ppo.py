"""The PPO update of SCAN, exactly as paper §3 combines it (Schulman et al. 2017, eqs. 7-9).

The loss minimised on each minibatch is::

    L = -L_CLIP + β · KL[π_old || π] + c1 · (V(s) - V_targ)^2 - c2 · S[π]

* ``L_CLIP = mean(min(r A, clip(r, 1 - ε, 1 + ε) A))`` with ``r = π(a|s) / π_old(a|s)``;
* the KL penalty uses the closed-form KL of the two diagonal Gaussians;
* S is the policy entropy (state independent here, as the log-std is);
* β is fixed during an update and adapted once afterwards from the mean KL of
  the final policy over the whole rollout: doubled if KL > 1.5·d_targ, halved
  if KL < d_targ/1.5, else unchanged (Schulman et al. 2017, §4).

Beyond the paper, a batch may carry a privileged teacher's action for each state
(:mod:`scannav.agent.teacher`); with a coefficient c_im > 0 the loss gains
``c_im · imitation_loss`` (:func:`imitation_loss`). With c_im = 0 (the default)
the loss is the paper's, bit for bit. Likewise a batch may carry privileged mover
labels (:mod:`scannav.agent.mover_labels`) for a policy with a mover head; with
``PPOConfig.mover_aux_coef`` c_mv > 0 the loss gains ``c_mv · mover_aux_loss``
(:func:`mover_aux_loss`).
"""

from __future__ import annotations

import dataclasses

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import nn

from .config import PPOConfig
from .networks import ActorCritic, Normalised, gaussian_entropy, gaussian_kl, gaussian_log_prob

if TYPE_CHECKING:
    from .imitation_replay import LabelledReplay


def clipped_surrogate(ratio: torch.Tensor, advantages: torch.Tensor, clip_eps: float) -> torch.Tensor:
    """L_CLIP: mean over the batch of min(r A, clip(r, 1-ε, 1+ε) A) (to be maximised)."""
    clipped = torch.clamp(ratio, 1.0 - clip_eps, 1.0 + clip_eps)
    return torch.minimum(ratio * advantages, clipped * advantages).mean()


def adapt_kl_beta(beta: float, kl: float, kl_target: float,
                  beta_min: float = 0.0, beta_max: float = float("inf")) -> float:
    """Adaptive KL coefficient rule: ×2 if kl > 1.5·target, ÷2 if kl < target/1.5, then clamp."""
    if not kl_target > 0:
        raise ValueError(f"kl_target must be > 0, got {kl_target}")
    if kl > 1.5 * kl_target:
        beta *= 2.0
    elif kl < kl_target / 1.5:
        beta /= 2.0
    return float(min(max(beta, beta_min), beta_max))


@dataclass
class PPOBatch:
    """Flattened rollout data (B = number of valid steps)."""

    obs: dict[str, torch.Tensor]
    """Observations, (B, H, W, C) per image key and (B, 4) for ``goal``, env dtype."""
    actions: torch.Tensor
    """Raw (unclipped) sampled actions, (B, A)."""
    logprobs: torch.Tensor
    """log π_old(a|s) of the raw actions, (B,)."""
    means: torch.Tensor
    """Action means of π_old, (B, A) (for the exact KL)."""
    log_std: torch.Tensor
    """log-std of π_old, (A,)."""
    advantages: torch.Tensor
    """GAE advantages, (B,)."""
    returns: torch.Tensor
    """Value targets, (B,)."""
    values: torch.Tensor
    """V_old(s), (B,) (for explained variance)."""
    teacher_actions: torch.Tensor | None = None
    """The privileged teacher's action at each state, (B, A) in [-1, 1] (None: no teacher)."""
    teacher_weights: torch.Tensor | None = None
    """Each label's weight, (B,) (None: all 1)."""
    mover_labels: torch.Tensor | None = None
    """The body-frame direction of motion of the mover in view at each state, (B, 3) (None: no auxiliary labels)."""
    mover_weights: torch.Tensor | None = None
    """1 where a state has a mover label, else 0, (B,)."""

    @property
    def size(self) -> int:
        """B."""
        return int(self.actions.shape[0])


@dataclass
class UpdateStats:
    """Diagnostics of one update (averaged over minibatches unless noted)."""

    policy_loss: float
    """-L_CLIP."""
    value_loss: float
    """(V - V_targ)^2."""
    entropy: float
    """Policy entropy S, nats."""
    kl: float
    """Mean KL[π_old || π_new] over the whole batch after all epochs (drives β)."""
    kl_beta: float
    """β after adaptation (the one the next update uses)."""
    clip_frac: float
    """Share of samples whose ratio left [1-ε, 1+ε]."""
    explained_variance: float
    """1 - Var(R - V_old)/Var(R)."""
    learning_rate: float
    """Learning rate used."""
    imitation_loss: float | None = None
    """Mean :func:`imitation_loss` over the minibatches, whatever c_im (None without teacher labels)."""
    imitation_coef: float = 0.0
    """c_im the update used."""
    mover_aux_loss: float | None = None
    """Mean :func:`mover_aux_loss` over the minibatches, whatever c_mv (None without mover labels or head)."""
    imitation_replay_loss: float | None = None
    """Mean :func:`imitation_loss` on the replayed labelled states over the minibatches (None without replay)."""


def imitation_loss(mean: torch.Tensor, teacher: torch.Tensor, low: float = -1.0, high: float = 1.0,
                   weights: torch.Tensor | None = None) -> torch.Tensor:
    """Mean over the batch of w ||μ - a_teacher||^2 (summed over action dims; w = 1 without ``weights``), where
    μ counts as clipped. The mean is over every sample, weighted or not, so a teacher that intervenes on a
    tenth of the states gives a tenth of the pull.

    The env clips actions to [low, high], so a mean beyond a bound on the side of a teacher action at
    that bound (full gas: teacher 1, μ 1.3) flies exactly the teacher's action and costs nothing; any
    other mean is pulled toward the teacher's action.
    """
    diff = mean - teacher
    saturated = ((teacher >= high) & (mean >= high)) | ((teacher <= low) & (mean <= low))
    diff = torch.where(saturated, torch.zeros_like(diff), diff)
    per_sample = (diff * diff).sum(-1)
    return (per_sample if weights is None else per_sample * weights.to(per_sample.dtype)).mean()


def mover_aux_loss(prediction: torch.Tensor, labels: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Mean over the labelled states (weight 1) of ||prediction - label||^2 (summed over the 3 entries); 0 where
    none is labelled. A mean over labelled states only, so the pull does not shrink with how rarely movers are
    near (unlike :func:`imitation_loss`, whose labels ask the policy to act)."""
    w = weights.to(prediction.dtype)
    per_sample = ((prediction - labels.to(prediction.dtype)) ** 2).sum(-1)
    return (per_sample * w).sum() / torch.clamp(w.sum(), min=1.0)


def _index_obs(obs: dict[str, torch.Tensor] | Normalised, idx: torch.Tensor):
    if isinstance(obs, torch.Tensor):
        return obs[idx]
    if isinstance(obs, tuple):  # (image, goal) of a goal-conditioned network, normalised once
        return tuple(v[idx] for v in obs)
    return {k: v[idx] for k, v in obs.items()}


def _normalised_once(model: ActorCritic, batch: PPOBatch) -> PPOBatch:
    """The batch with its observations normalised once, instead of in every forward pass.

    Both networks normalise identically (same space, same buffers), so one tensor
    serves every epoch, both networks and the KL pass (~20% of the update's CPU).
    """
    pp, pv = model.policy.pre, model.value.pre
    if pp.input_keys != pv.input_keys or not (torch.equal(pp.rgb_scale, pv.rgb_scale)
                                              and torch.equal(pp.depth_scale, pv.depth_scale)):
        return batch
    if pp.goal_dim and not torch.equal(pp.goal_scale, pv.goal_scale):
        return batch
    with torch.no_grad():
        out = pp(batch.obs)
        x, goal = out if isinstance(out, tuple) else (out, None)
        x = x.contiguous(memory_format=torch.channels_last)
        if model.policy.trunk.autocast_bf16 and model.value.trunk.autocast_bf16:
            # Autocast would round this input to bfloat16 in each forward of each network; rounding it
            # once gives the same bits and saves those casts (~12% of a bf16 minibatch's CPU).
            x = x.to(torch.bfloat16)
    # The goal (B, 4) stays float32: it is cast where the trunk concatenates it.
    return dataclasses.replace(batch, obs=x if goal is None else (x, goal))


def ppo_loss(model: ActorCritic, batch: PPOBatch, idx: torch.Tensor, kl_beta: float,
             cfg: PPOConfig, imitation_coef: float = 0.0,
             replayed: tuple[dict[str, torch.Tensor], torch.Tensor] | None = None
             ) -> tuple[torch.Tensor, dict[str, float]]:
    """The minibatch loss -L_CLIP + β·KL + c1·L_VF - c2·S (+ c_im·L_IM with teacher labels and
    ``imitation_coef`` > 0) on ``batch[idx]``, and its parts as floats.

    ``replayed``: (raw observations, teacher labels) of labelled states from past rollouts
    (:class:`~scannav.agent.imitation_replay.LabelledReplay`); adds c_im · ``cfg.imitation_replay_coef`` · their
    mean :func:`imitation_loss`, logged as ``"imr"``."""
    obs = _index_obs(batch.obs, idx)
    aux = batch.mover_labels is not None and model.policy.mover_head is not None
    if aux:
        mean, mover_pred = model.policy.mean_and_mover(obs)
    else:
        mean = model.policy(obs)
    log_std = model.policy.log_std.expand_as(mean)
    # The ratio uses the raw (unclipped) sampled actions: clipping happens only in the env.
    ratio = torch.exp(gaussian_log_prob(batch.actions[idx], mean, log_std) - batch.logprobs[idx])
    adv = batch.advantages[idx]
    if cfg.norm_adv and adv.numel() > 1:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    l_clip = clipped_surrogate(ratio, adv, cfg.clip_eps)
    kl = gaussian_kl(batch.means[idx], batch.log_std.expand_as(mean), mean, log_std).mean()
    value_loss = ((model.value(obs) - batch.returns[idx]) ** 2).mean()
    entropy = gaussian_entropy(model.policy.log_std)
    loss = -l_clip + kl_beta * kl + cfg.vf_coef * value_loss - cfg.ent_coef * entropy
    im = None
    if batch.teacher_actions is not None:  # logged even at c_im = 0 (a decayed schedule): how far from the teacher
        l_im = imitation_loss(mean, batch.teacher_actions[idx].to(mean.dtype),
                              float(model.action_low.min()), float(model.action_high.max()),
                              None if batch.teacher_weights is None else batch.teacher_weights[idx])
        if imitation_coef > 0:
            loss = loss + imitation_coef * l_im
        im = float(l_im.detach())
    imr = None
    if replayed is not None:
        r_obs, r_labels = replayed
        r_mean = model.policy(r_obs)
        l_imr = imitation_loss(r_mean, r_labels.to(r_mean.dtype), float(model.action_low.min()),
                               float(model.action_high.max()))
        if imitation_coef > 0 and cfg.imitation_replay_coef > 0:
            loss = loss + imitation_coef * cfg.imitation_replay_coef * l_imr
        imr = float(l_imr.detach())
    mv = None
    if aux:  # logged even at c_mv = 0: how well the trunk tells which way movers go
        l_mv = mover_aux_loss(mover_pred, batch.mover_labels[idx], batch.mover_weights[idx])
        if cfg.mover_aux_coef > 0:
            loss = loss + cfg.mover_aux_coef * l_mv
        mv = float(l_mv.detach())
    with torch.no_grad():
        parts = {"pl": float(-l_clip), "vl": float(value_loss), "ent": float(entropy), "kl": float(kl),
                 "cf": float(((ratio - 1.0).abs() > cfg.clip_eps).float().mean()), "im": im, "mv": mv, "imr": imr}
    return loss, parts


def ppo_update(model: ActorCritic, optimizer: torch.optim.Optimizer, batch: PPOBatch, kl_beta: float,
               cfg: PPOConfig, rng: np.random.Generator, grad_scaler: torch.amp.GradScaler | None = None,
               imitation_coef: float = 0.0, replay: "LabelledReplay | None" = None) -> UpdateStats:
    """Run ``cfg.update_epochs`` epochs of minibatch Adam steps; returns the stats, with the adapted β.

    Minibatches are shuffled with ``rng`` (the only randomness). ``grad_scaler``: loss scaling for
    float16 autocast on CUDA (the caller opens the autocast context); None for float32/bfloat16.
    ``imitation_coef``: c_im of this update (the trainer's schedule of ``cfg.imitation_coef``).
    ``replay``: labelled states of past rollouts; while it holds any, each minibatch also regresses the policy
    mean on ``cfg.imitation_replay_batch`` of them, drawn with ``rng`` (:func:`ppo_loss`'s ``replayed``).
    """
    n = batch.size
    if n == 0:
        raise ValueError("ppo_update: the batch is empty")
    n_mb = min(cfg.num_minibatches, n)
    batch = _normalised_once(model, batch)
    policy_params = list(model.policy.parameters())
    value_params = list(model.value.parameters())
    sums = {"pl": 0.0, "vl": 0.0, "ent": 0.0, "kl": 0.0, "cf": 0.0}
    im_sum: float | None = None
    mv_sum: float | None = None
    imr_sum: float | None = None
    device = next(model.policy.parameters()).device
    count = 0
    for _ in range(cfg.update_epochs):
        perm = torch.from_numpy(rng.permutation(n))
        for mb in torch.tensor_split(perm, n_mb):
            replayed = None
            if replay is not None and len(replay) > 0:
                r_obs, r_labels = replay.sample(cfg.imitation_replay_batch, rng)
                replayed = ({k: v.to(device) for k, v in r_obs.items()}, r_labels.to(device))
            loss, parts = ppo_loss(model, batch, mb, kl_beta, cfg, imitation_coef, replayed)
            optimizer.zero_grad(set_to_none=True)
            if grad_scaler is None:
                loss.backward()
            else:
                grad_scaler.scale(loss).backward()
                grad_scaler.unscale_(optimizer)  # clip the true gradients, not the scaled ones
            # The networks are separate (paper §3), so each gets its own norm budget.
            nn.utils.clip_grad_norm_(policy_params, cfg.max_grad_norm)
            nn.utils.clip_grad_norm_(value_params, cfg.max_grad_norm)
            if grad_scaler is None:
                optimizer.step()
            else:
                grad_scaler.step(optimizer)
                grad_scaler.update()
            for k in sums:
                sums[k] += parts[k]
            if parts["im"] is not None:
                im_sum = (im_sum or 0.0) + parts["im"]
            if parts["mv"] is not None:
                mv_sum = (mv_sum or 0.0) + parts["mv"]
            if parts["imr"] is not None:
                imr_sum = (imr_sum or 0.0) + parts["imr"]
            count += 1
    with torch.no_grad():
        kl_mean = _batch_kl(model, batch)
        var_r = float(batch.returns.var()) if n > 1 else 0.0
        ev = float("nan") if var_r == 0 else 1.0 - float((batch.returns - batch.values).var()) / var_r
    new_beta = adapt_kl_beta(kl_beta, kl_mean, cfg.kl_target, cfg.kl_beta_min, cfg.kl_beta_max)
    return UpdateStats(
        policy_loss=sums["pl"] / count, value_loss=sums["vl"] / count, entropy=sums["ent"] / count,
        kl=kl_mean, kl_beta=new_beta, clip_frac=sums["cf"] / count, explained_variance=ev,
        learning_rate=float(optimizer.param_groups[0]["lr"]),
        imitation_loss=None if im_sum is None else im_sum / count, imitation_coef=float(imitation_coef),
        mover_aux_loss=None if mv_sum is None else mv_sum / count,
        imitation_replay_loss=None if imr_sum is None else imr_sum / count,
    )


def _batch_kl(model: ActorCritic, batch: PPOBatch, chunk: int = 1024) -> float:
    """Mean KL[π_old || π] over the whole batch, evaluated in chunks to bound memory."""
    total = 0.0
    for start in range(0, batch.size, chunk):
        idx = torch.arange(start, min(start + chunk, batch.size))
        mean = model.policy(_index_obs(batch.obs, idx))
        log_std = model.policy.log_std.expand_as(mean)
        total += float(gaussian_kl(batch.means[idx], batch.log_std.expand_as(mean), mean, log_std).sum())
    return total / batch.size
