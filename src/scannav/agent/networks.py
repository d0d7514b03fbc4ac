"""Policy and value networks of SCAN (paper §3, Figure 2).

Both networks have the same shape and no shared weights (the paper keeps them
separate): a convolutional trunk of two convolutions, each "enhanced by" a
residual block, then one hidden layer of 256 ReLU units. The policy head gives
the 3 action means (gas, rotation, elevation); actions are the means plus
Gaussian noise whose log-std is a learned, state-independent parameter. The
value head gives one state value.

Inputs are the env's Dict observation: ``rgb`` uint8 (H, W, 3) and/or
``depth`` float32 (H, W, 1) in metres. Each network normalises its own input:
RGB by 1/255 and depth by the camera range read from the observation space's
``high`` (so a depth of ``max_range_m`` maps to 1). The scales are registered
buffers, so they are part of the ``state_dict`` and travel with checkpoints.
Channel order is RGB first, then depth (RGB-D).

Goal-conditioned policies (the "navigator", beyond the paper; issue 17): when
the observation space also has the key ``goal`` (:mod:`scannav.env.goal`:
``Box((4,), float32)``, the body-frame unit vector to the current target plus
the distance in metres, clipped to ``D`` = the Box's ``high[3]``), both networks
normalise it (distance / D, every entry clamped to [-1, 1]; ``goal_scale`` is a
buffer too) and concatenate it with the flattened conv features as the input of
the 256-unit layer. The conv trunks are the paper's. A space without ``goal``
gives exactly the paper's networks: the same parameters, buffers, shapes and
draws from torch's RNG at initialisation, so older checkpoints load unchanged.

Frame stacks (``EnvConfig.frame_stack`` = k, beyond the paper): ``rgb`` then
has 3k channels and ``depth`` k (the last k frames, newest first), the same k
for both keys; only the first convolution's input channels change (4k for
RGB-D, rgb channels first, then depth, as for one frame). k = 1 gives exactly
the networks above. With ``NetworkConfig.frame_delta`` the preprocessor hands
the first convolution each older frame as its difference from the newest one
(normalised units) times the gain g (``NetworkConfig.frame_delta_gain``),
x_j -> g (x_0 - x_j) for j >= 1; the network then also holds g as the buffer
``pre.frame_delta_gain`` (only then, so that other networks keep their
``state_dict`` keys, and a delta network's weights cannot be loaded as raw-frame
ones). :func:`delta_to_raw_conv1` and :func:`raw_to_delta_conv1` convert the
first convolution's weights between the two encodings exactly.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from gymnasium import spaces
from torch import nn

from ..env.frame_stack import FRAME_CHANNELS, frame_stack_of  # numpy only
from ..env.goal import GOAL_DIM, GOAL_KEY, goal_box_clip_m  # numpy only
from .config import NetworkConfig
from .mover_labels import MOVER_LABEL_DIM  # numpy only

OBS_KEYS = ("rgb", "depth")

LOG_2PI = math.log(2.0 * math.pi)

MOVER_HEAD_GAIN = 10.0
"""The auxiliary mover head's output is this times its linear map (``NetworkConfig.mover_head``). Adam steps each
weight by about the learning rate, and a fine-tune's rate (3e-5) would take hundreds of updates to fit a fresh
head; the gain makes the head learn 10x as fast as the trunk it reads, as ``frame_delta_gain`` does for motion
filters."""


Normalised = torch.Tensor | tuple[torch.Tensor, torch.Tensor]
"""What :class:`ObsPreprocessor` gives: the image tensor (B, C, H, W), or (image, goal (B, 4)) with a goal."""


class ObsPreprocessor(nn.Module):
    """Dict of (B, H, W, C) arrays → normalised float tensor (B, C, H, W); RGB channels first, then depth.

    With a ``goal`` key in the space the output is the pair (image tensor, normalised goal (B, 4)).
    """

    def __init__(self, observation_space: spaces.Dict, frame_delta: bool = False, frame_delta_gain: float = 1.0
                 ) -> None:
        super().__init__()
        if not isinstance(observation_space, spaces.Dict):
            raise ValueError(f"observation_space must be a gymnasium.spaces.Dict, got {type(observation_space).__name__}")
        keys = [k for k in OBS_KEYS if k in observation_space.spaces]
        if not keys:
            raise ValueError(f"observation_space must contain 'rgb' and/or 'depth', got keys {list(observation_space.spaces)}")
        self.keys: tuple[str, ...] = tuple(keys)
        hw = None
        channels = 0
        rgb_scale, depth_scale = 1.0 / 255.0, 1.0
        self.frame_stack = frame_stack_of(observation_space)
        """Frames per image key (1: the paper's single frame)."""
        if frame_delta and self.frame_stack < 2:
            raise ValueError("NetworkConfig.frame_delta needs a frame stack (EnvConfig.frame_stack >= 2): with "
                             f"{self.frame_stack} frame there is no older frame to difference")
        self.frame_delta = bool(frame_delta)
        """Older frames enter as their difference from the newest (``NetworkConfig.frame_delta``)."""
        if self.frame_delta:  # in the state_dict only then, so that other networks keep their keys
            # A buffer, so that a checkpoint carries the gain its weights were trained with.
            self.register_buffer("frame_delta_gain", torch.tensor(float(frame_delta_gain), dtype=torch.float32))
        for key in self.keys:
            box = observation_space.spaces[key]
            if hw is not None and box.shape[:2] != hw:
                raise ValueError(f"observation_space: 'rgb' and 'depth' sizes differ: {hw} vs {box.shape[:2]}")
            hw = box.shape[:2]
            channels += box.shape[2]
            if key == "depth":
                max_range_m = float(np.max(box.high))
                if not (math.isfinite(max_range_m) and max_range_m > 0):
                    raise ValueError(f"observation_space['depth'].high must be a finite positive range, got {max_range_m}")
                depth_scale = 1.0 / max_range_m
        assert hw is not None
        self.height_px, self.width_px = int(hw[0]), int(hw[1])
        self.in_channels = channels
        # Buffers, not constants: they are saved in the state_dict (normalisation stats travel with checkpoints).
        self.register_buffer("rgb_scale", torch.tensor(rgb_scale, dtype=torch.float32))
        self.register_buffer("depth_scale", torch.tensor(depth_scale, dtype=torch.float32))
        self.goal_dim = 0
        """Entries of the goal vector the networks read (0: no goal, the paper's networks)."""
        if GOAL_KEY in observation_space.spaces:
            goal_max_m = goal_box_clip_m(observation_space.spaces[GOAL_KEY])
            # Registered only with a goal, so that the paper's networks keep exactly their state_dict keys.
            # (1, 1, 1, 1 / D): the unit vector as it is, the distance over its clip D.
            self.register_buffer("goal_scale", torch.tensor([1.0, 1.0, 1.0, 1.0 / goal_max_m], dtype=torch.float32))
            self.goal_dim = GOAL_DIM
        self.input_keys: tuple[str, ...] = self.keys + ((GOAL_KEY,) if self.goal_dim else ())
        """Every observation key read: the image keys, then ``goal`` if present."""

    def forward(self, obs: dict[str, torch.Tensor]) -> Normalised:
        image = self._image(obs)
        if not self.goal_dim:
            return image
        if GOAL_KEY not in obs:
            raise ValueError(f"obs lacks key 'goal' that this goal-conditioned network reads (has {sorted(obs)})")
        g = obs[GOAL_KEY]
        if g.dim() != 2 or g.shape[1] != GOAL_DIM or g.shape[0] != image.shape[0]:
            raise ValueError(f"obs['goal'] must be (B, {GOAL_DIM}) with the images' batch {image.shape[0]}, "
                             f"got shape {tuple(g.shape)}")
        # Distance / D; clamped like depth, so that noise beyond the clip cannot leave [-1, 1].
        return image, torch.clamp(g.to(torch.float32) * self.goal_scale, -1.0, 1.0)

    def _image(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        parts = []
        for key in self.keys:
            x = obs[key]
            if x.dim() != 4:
                raise ValueError(f"obs['{key}'] must be batched (B, H, W, C), got shape {tuple(x.shape)}")
            x = x.to(torch.float32)
            if key == "rgb":
                x = x * self.rgb_scale
            else:
                # Clamp so that a noisy reading beyond the range cannot leave [0, 1].
                x = torch.clamp(x * self.depth_scale, 0.0, 1.0)
            x = x.permute(0, 3, 1, 2)
            if self.frame_delta:
                x = frame_differences(x, FRAME_CHANNELS[key], self.frame_delta_gain)
            parts.append(x)
        return torch.cat(parts, dim=1) if len(parts) > 1 else parts[0]


def frame_differences(x: torch.Tensor, per_frame: int, gain: torch.Tensor | float = 1.0) -> torch.Tensor:
    """(B, per_frame k, H, W), newest frame first -> the newest frame, then gain (x_0 - x_j) for each older frame j."""
    newest = x[:, :per_frame]
    k = x.shape[1] // per_frame
    return torch.cat([newest, gain * (newest.repeat(1, k - 1, 1, 1) - x[:, per_frame:])], dim=1)


def delta_to_raw_conv1(weight: torch.Tensor, keys: tuple[str, ...], k: int, gain: float = 1.0) -> torch.Tensor:
    """First-convolution weights (C, Cin k, kh, kw) of a ``frame_delta`` trunk with gain g -> the raw-frame weights
    that act the same: W_a x_0 + sum_j D_j g (x_0 - x_j) = (W_a + g sum_j D_j) x_0 - sum_j g D_j x_j (the
    convolution is linear; the bias is unchanged). Layout per key, rgb then depth: k frames of its per-frame
    channels, newest first."""
    return _move_older_frames(weight, keys, k, scale_in=gain, scale_out=1.0)


def raw_to_delta_conv1(weight: torch.Tensor, keys: tuple[str, ...], k: int, gain: float = 1.0) -> torch.Tensor:
    """The inverse of :func:`delta_to_raw_conv1`: raw-frame weights W -> the ``frame_delta`` weights with gain g
    that act the same (D_j = -W_j / g, W_a = W_0 + sum_j W_j)."""
    if not gain > 0:
        raise ValueError(f"frame-delta gain must be > 0, got {gain}")
    return _move_older_frames(weight, keys, k, scale_in=1.0, scale_out=1.0 / gain)


def _move_older_frames(weight: torch.Tensor, keys: tuple[str, ...], k: int, scale_in: float, scale_out: float
                       ) -> torch.Tensor:
    """Both conversions: with a_j = scale_in w_j for each older frame j, the newest frame's weights become
    w_0 + sum_j a_j and frame j's become -scale_out a_j, per image key in the layout of :func:`delta_to_raw_conv1`."""
    w, at = weight.clone(), 0
    for key in keys:
        per = FRAME_CHANNELS[key]
        older = weight[:, at + per:at + per * k] * scale_in
        w[:, at:at + per] = weight[:, at:at + per] + older.reshape(older.shape[0], k - 1, per, *older.shape[2:]).sum(1)
        w[:, at + per:at + per * k] = -older * scale_out
        at += per * k
    return w


class ResidualBlock(nn.Module):
    """x + conv3x3(relu(conv3x3(relu(x)))), channel- and size-preserving (He et al. 2016, pre-activation)."""

    def __init__(self, channels: int, input_is_relu: bool = False) -> None:
        super().__init__()
        self.conv_a = nn.Conv2d(channels, channels, 3, padding=1)
        self.conv_b = nn.Conv2d(channels, channels, 3, padding=1)
        self.input_is_relu = input_is_relu
        """The input is already a ReLU output, so the block's first ReLU is the identity and is skipped
        (same values and gradients: relu(relu(x)) = relu(x); saves a pass over the activations)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = x if self.input_is_relu else torch.relu(x)
        return x + self.conv_b(torch.relu(self.conv_a(h)))


class ConvTrunk(nn.Module):
    """conv → residual → conv → residual → flatten → fc(hidden) + ReLU (paper §3: two convolutional
    layers enhanced by residual layers, one hidden layer of 256 ReLU units). Default 5x5/4 then 3x3/2.

    ``goal_dim`` > 0 (the navigator): the normalised goal vector is concatenated with the flattened
    conv features, so ``fc`` takes ``flat_dim + goal_dim`` inputs; 0 gives the paper's trunk exactly.
    """

    def __init__(self, in_channels: int, height_px: int, width_px: int, cfg: NetworkConfig,
                 goal_dim: int = 0) -> None:
        super().__init__()
        k1, s1, k2, s2 = cfg.conv1_kernel, cfg.conv1_stride, cfg.conv2_kernel, cfg.conv2_stride
        self.conv1 = nn.Conv2d(in_channels, cfg.conv1_channels, k1, stride=s1, padding=k1 // 2)
        self.res1 = ResidualBlock(cfg.conv1_channels, input_is_relu=True)
        self.conv2 = nn.Conv2d(cfg.conv1_channels, cfg.conv2_channels, k2, stride=s2, padding=k2 // 2)
        self.res2 = ResidualBlock(cfg.conv2_channels, input_is_relu=True)
        h2, w2 = trunk_output_hw(height_px, width_px, cfg)
        self.out_hw = (h2, w2)
        self.flat_dim = cfg.conv2_channels * h2 * w2
        self.goal_dim = int(goal_dim)
        """Goal entries concatenated before ``fc`` (0: none)."""
        self.fc = nn.Linear(self.flat_dim + self.goal_dim, cfg.hidden_units)
        self.autocast_bf16 = False
        """Compute in bfloat16 autocast (the trainer's TrainConfig.bf16); a runtime switch, not saved."""

    def forward(self, x: torch.Tensor, goal: torch.Tensor | None = None) -> torch.Tensor:
        """``x`` the normalised image (B, C, H, W); ``goal`` the normalised goal (B, goal_dim), needed iff goal_dim."""
        if (goal is None) != (self.goal_dim == 0):
            raise ValueError(f"ConvTrunk: goal_dim is {self.goal_dim} but a goal was "
                             f"{'not ' if goal is None else ''}given")
        if self.autocast_bf16:
            # Only the trunk: the heads, the value regression target and the log-probs stay float32
            # (bf16 keeps ~3 digits, too coarse for a value of ~20 or a likelihood ratio).
            with torch.autocast("cpu", dtype=torch.bfloat16):
                return self._features(x, goal).float()
        return self._features(x, goal)

    def _features(self, x: torch.Tensor, goal: torch.Tensor | None) -> torch.Tensor:
        x = self.res1(torch.relu(self.conv1(x)))
        x = torch.flatten(torch.relu(self.res2(torch.relu(self.conv2(x)))), 1)
        if goal is not None:
            # Goal-conditioned SCAN (issue 17): the goal joins the image features before the 256-unit layer.
            x = torch.cat([x, goal.to(x.dtype)], dim=1)
        return torch.relu(self.fc(x))


def trunk_output_hw(height_px: int, width_px: int, cfg: NetworkConfig) -> tuple[int, int]:
    """Feature-map size (rows, cols) after the trunk's two convolutions (padding kernel // 2)."""
    k1, s1, k2, s2 = cfg.conv1_kernel, cfg.conv1_stride, cfg.conv2_kernel, cfg.conv2_stride
    return (_conv_out(_conv_out(height_px, k1, s1, k1 // 2), k2, s2, k2 // 2),
            _conv_out(_conv_out(width_px, k1, s1, k1 // 2), k2, s2, k2 // 2))


def _conv_out(n: int, k: int, s: int, p: int) -> int:
    out = (n + 2 * p - k) // s + 1
    if out < 1:
        raise ValueError(f"image of {n} px is too small for the conv trunk")
    return out


def _init_linear(layer: nn.Linear, gain: float) -> None:
    # Orthogonal init with small policy-head gain (CleanRL, Andrychowicz et al. 2021): initial means ≈ 0.
    nn.init.orthogonal_(layer.weight, gain)
    nn.init.zeros_(layer.bias)


def _trunk_features(pre: ObsPreprocessor, trunk: ConvTrunk, obs) -> torch.Tensor:
    """Features of a raw obs dict, or of ``pre``'s output (a tensor, or the (image, goal) pair)."""
    x = obs if isinstance(obs, (torch.Tensor, tuple)) else pre(obs)
    return trunk(*x) if isinstance(x, tuple) else trunk(x)


class PolicyNet(nn.Module):
    """obs → action means (B, A); ``log_std`` (A,) is a learned parameter independent of the state."""

    def __init__(self, observation_space: spaces.Dict, action_dim: int, cfg: NetworkConfig) -> None:
        super().__init__()
        self.pre = ObsPreprocessor(observation_space, cfg.frame_delta, cfg.frame_delta_gain)
        self.trunk = ConvTrunk(self.pre.in_channels, self.pre.height_px, self.pre.width_px, cfg, self.pre.goal_dim)
        self.mean_head = nn.Linear(cfg.hidden_units, action_dim)
        _init_linear(self.mean_head, 0.01)
        self.log_std = nn.Parameter(torch.full((action_dim,), float(cfg.init_log_std)))
        self.mover_head: nn.Linear | None = None
        """``NetworkConfig.mover_head``: hidden units -> the body-frame direction of motion (3) of the mover in view,
        an auxiliary prediction (:mod:`scannav.agent.mover_labels`); None (and absent from the state_dict) otherwise.
        Initialised inside a forked RNG, so that every other layer's initialisation draws are unchanged. Its
        prediction is :data:`MOVER_HEAD_GAIN` times its linear map, initialised 1 / that smaller."""
        if cfg.mover_head:
            with torch.random.fork_rng(devices=[]):
                self.mover_head = nn.Linear(cfg.hidden_units, MOVER_LABEL_DIM)
                _init_linear(self.mover_head, 1.0 / MOVER_HEAD_GAIN)

    def forward(self, obs: dict[str, torch.Tensor] | Normalised) -> torch.Tensor:
        """``obs`` is the raw dict, or :attr:`pre`'s output (the PPO update normalises once)."""
        return self.mean_head(_trunk_features(self.pre, self.trunk, obs))

    def mean_and_mover(self, obs: dict[str, torch.Tensor] | Normalised) -> tuple[torch.Tensor, torch.Tensor]:
        """(action means (B, A), mover-direction predictions (B, 3)) from one pass of the trunk (needs the head)."""
        if self.mover_head is None:
            raise ValueError("PolicyNet.mean_and_mover: this network has no mover head (NetworkConfig.mover_head)")
        features = _trunk_features(self.pre, self.trunk, obs)
        return self.mean_head(features), MOVER_HEAD_GAIN * self.mover_head(features)


class ValueNet(nn.Module):
    """obs → state value (B,)."""

    def __init__(self, observation_space: spaces.Dict, cfg: NetworkConfig) -> None:
        super().__init__()
        self.pre = ObsPreprocessor(observation_space, cfg.frame_delta, cfg.frame_delta_gain)
        self.trunk = ConvTrunk(self.pre.in_channels, self.pre.height_px, self.pre.width_px, cfg, self.pre.goal_dim)
        self.value_head = nn.Linear(cfg.hidden_units, 1)
        _init_linear(self.value_head, 1.0)

    def forward(self, obs: dict[str, torch.Tensor] | Normalised) -> torch.Tensor:
        """``obs`` is the raw dict, or :attr:`pre`'s output."""
        return self.value_head(_trunk_features(self.pre, self.trunk, obs)).squeeze(-1)


def gaussian_log_prob(actions: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """Log-density of a diagonal Gaussian, summed over the action dimensions → (B,)."""
    z = (actions - mean) * torch.exp(-log_std)
    return (-0.5 * z * z - log_std - 0.5 * LOG_2PI).sum(-1)


def gaussian_entropy(log_std: torch.Tensor) -> torch.Tensor:
    """Entropy of a diagonal Gaussian with the given log-stds (A,) → scalar (nats)."""
    return (log_std + 0.5 * (1.0 + LOG_2PI)).sum(-1)


def gaussian_kl(mean_p: torch.Tensor, log_std_p: torch.Tensor,
                mean_q: torch.Tensor, log_std_q: torch.Tensor) -> torch.Tensor:
    """KL(p || q) of diagonal Gaussians in closed form, summed over action dimensions → (B,)."""
    var_p, var_q = torch.exp(2 * log_std_p), torch.exp(2 * log_std_q)
    return (log_std_q - log_std_p + (var_p + (mean_p - mean_q) ** 2) / (2 * var_q) - 0.5).sum(-1)


class ActorCritic(nn.Module):
    """The pair of separate networks PPO trains, plus action sampling."""

    def __init__(self, observation_space: spaces.Dict, action_space: spaces.Box, cfg: NetworkConfig) -> None:
        super().__init__()
        if not isinstance(action_space, spaces.Box) or len(action_space.shape) != 1:
            raise ValueError(f"action_space must be a 1-D Box, got {action_space}")
        self.action_dim = int(action_space.shape[0])
        self.policy = PolicyNet(observation_space, self.action_dim, cfg)
        self.value = ValueNet(observation_space, cfg)
        self.register_buffer("action_low", torch.as_tensor(action_space.low, dtype=torch.float32))
        self.register_buffer("action_high", torch.as_tensor(action_space.high, dtype=torch.float32))

    def set_autocast_bf16(self, on: bool) -> "ActorCritic":
        """Switch both trunks to bf16 autocast (training) or float32 (default; evaluation, export)."""
        self.policy.trunk.autocast_bf16 = bool(on)
        self.value.trunk.autocast_bf16 = bool(on)
        return self

    @property
    def obs_keys(self) -> tuple[str, ...]:
        """Observation keys the networks read (the image keys, then ``goal`` for a goal-conditioned policy)."""
        return self.policy.pre.input_keys

    @property
    def has_goal(self) -> bool:
        """Whether the networks read the goal vector (the navigator)."""
        return self.policy.pre.goal_dim > 0

    @torch.no_grad()
    def act(self, obs: dict[str, torch.Tensor], noise: torch.Tensor | None = None
            ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sample ``mean + std * noise`` (noise None → the mean, i.e. the deterministic policy).

        Returns (raw action (B, A), log-prob of the raw action (B,), mean (B, A), value (B,)).
        The raw, unclipped sample is what PPO's ratio uses; the env gets :meth:`clip_action` of it.
        """
        mean = self.policy(obs)
        log_std = self.policy.log_std.expand_as(mean)
        action = mean if noise is None else mean + torch.exp(log_std) * noise
        return action, gaussian_log_prob(action, mean, log_std), mean, self.value(obs)

    def clip_action(self, action: torch.Tensor) -> torch.Tensor:
        """Clip to the action space bounds ([-1, 1] for scannav)."""
        return torch.maximum(torch.minimum(action, self.action_high), self.action_low)


def obs_to_torch(obs: dict[str, np.ndarray], keys: tuple[str, ...]) -> dict[str, torch.Tensor]:
    """Batched numpy observation dict → dict of tensors (dtype kept: uint8 RGB stays uint8)."""
    out = {}
    for key in keys:
        if key not in obs:
            raise ValueError(f"observation is missing key '{key}' (has {list(obs)})")
        out[key] = torch.from_numpy(np.ascontiguousarray(obs[key]))
    return out
