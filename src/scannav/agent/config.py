"""Frozen configuration of the SCAN agent and its training loop, one docstring per field.

The paper (§3) fixes the algorithm (PPO with the clipped surrogate, ε = 0.2,
*and* the adaptive KL penalty, an entropy bonus, a squared-error value loss and
truncated GAE) and the network shape (two conv layers with residual layers,
one hidden layer of 256 ReLU units, separate policy and value networks). It
does not give the other hyper-parameters; the defaults below are the usual
PPO ones (Schulman et al. 2017, CleanRL) and every one of them is a field.

Two rollout modes exist:

* ``"horizon"`` (default, for speed): every update uses a fixed horizon of
  ``horizon_steps`` steps from each of the N parallel envs; episodes run across
  update boundaries and GAE bootstraps from the value of the last observation.
* ``"episode"`` (Algorithm 1 of the paper: "if EPISODE finished then update"):
  all envs are reset, each runs exactly one full episode, and the update uses
  those N complete episodes. Envs that finish early keep stepping (a vector env
  steps all its envs) but those steps are masked out and never learned from.
"""

from __future__ import annotations

import math

from dataclasses import dataclass, field
from typing import Any, Mapping

from ..configio import config_from_dict, config_to_dict

ROLLOUT_MODES = ("horizon", "episode")
IMITATION_LABELS = ("route", "nearest_safe")
"""``PPOConfig.imitation_label`` values: the route follower's action, or (where the policy's action is unsafe)
the nearest safe candidate that makes progress (:func:`scannav.agent.teacher.nearest_safe_action`)."""
MOVER_ZONE_LABELS = ("follower", "hold")
"""``PPOConfig.imitation_mover_zone_label`` values: in front of a mover, the mover-aware follower's action
everywhere, or only where it holds position, and then as a hold that keeps the policy's own rotation."""
DEVICES = ("cpu", "cuda", "auto")
AMP_MODES = ("off", "bf16", "fp16")
REWARD_TERMS = ("collision", "area", "goal", "motivation")


@dataclass(frozen=True)
class NetworkConfig:
    """Shape of the policy and value networks (paper §3, Figure 2); both use the same trunk shape."""

    conv1_channels: int = 16
    """Channels of the first convolution, which is followed by a residual block."""
    conv1_kernel: int = 5
    """Kernel size (pixels) of the first convolution (padding kernel // 2)."""
    conv1_stride: int = 4
    """Stride of the first convolution. 4 (64 px → 16 px) measured ~4x cheaper per PPO update on the
    2-core CPU (0.59 s vs 2.3 s per 256-sample RGB-D 64x64 minibatch, machine under load)."""
    conv2_channels: int = 32
    """Channels of the second convolution, which is followed by a residual block."""
    conv2_kernel: int = 3
    """Kernel size (pixels) of the second convolution (padding kernel // 2)."""
    conv2_stride: int = 2
    """Stride of the second convolution."""
    hidden_units: int = 256
    """Units of the single fully connected hidden layer (ReLU), paper §3: 256."""
    init_log_std: float = -0.5
    """Initial value of the learned, state-independent log standard deviation of the action noise."""
    frame_delta: bool = False
    """With a frame stack (``EnvConfig.frame_stack`` = k > 1; beyond the paper): each older frame enters the first
    convolution as its difference from the newest frame (normalised units), not as itself. The first convolution is
    linear, so the policies this can express are the same (export folds it back into raw-frame weights); what changes
    is learning: Adam scales each weight's step by its own gradient's size, and a motion filter's gradient is the
    small frame difference, so its filters learn at the rate of the others instead of at the ratio of the difference
    to the frame (reports/notes.md, "Frame differences"). False: the older frames as they are."""
    frame_delta_gain: float = 1.0
    """Factor g on the frame differences (with ``frame_delta``): the first convolution reads g (x_0 - x_j). Adam
    steps each weight by about the learning rate whatever its gradient's scale, so g makes the motion filters'
    effective learning rate g times the others' (their weights start at 0, so g does not change a warm start)."""
    mover_head: bool = False
    """An auxiliary linear head on the policy trunk's hidden units that predicts which way the moving wall or net
    filling most of the view moves, as a unit vector in the body frame (FLU; :mod:`scannav.agent.mover_labels`).
    Trained only with ``PPOConfig.mover_aux_coef`` > 0; never used to act and not exported (beyond the paper)."""

    def __post_init__(self) -> None:
        for name in ("conv1_channels", "conv1_kernel", "conv1_stride", "conv2_channels", "conv2_kernel",
                     "conv2_stride", "hidden_units"):
            if getattr(self, name) < 1:
                raise ValueError(f"NetworkConfig.{name} must be >= 1, got {getattr(self, name)}")
        g = self.frame_delta_gain
        if isinstance(g, bool) or not isinstance(g, (int, float)) or not (math.isfinite(g) and g > 0):
            raise ValueError(f"NetworkConfig.frame_delta_gain must be a finite number > 0, got {g!r}")
        if g != 1.0 and not self.frame_delta:
            raise ValueError(f"NetworkConfig.frame_delta_gain = {g} needs frame_delta = True (it scales the "
                             "frame differences)")


@dataclass(frozen=True)
class PPOConfig:
    """PPO update and rollout hyper-parameters (paper §3, Schulman et al. 2017)."""

    rollout_mode: str = "horizon"
    """"horizon": fixed T steps per env per update (default, fast); "episode": one full episode per env per update (Algorithm 1)."""
    horizon_steps: int = 128
    """T, steps collected from each env per update in "horizon" mode."""
    episode_max_steps: int = 10_000
    """Safety cap on steps per update in "episode" mode; exceeding it raises (the env must have a time limit)."""
    gamma: float = 0.99
    """Discount factor γ."""
    gae_lambda: float = 0.95
    """λ of truncated generalised advantage estimation."""
    update_epochs: int = 4
    """Passes over the rollout per update."""
    num_minibatches: int = 4
    """Minibatches per epoch; the rollout's valid steps are split into this many shuffled parts."""
    learning_rate: float = 3e-4
    """Adam learning rate (one optimiser over both networks)."""
    anneal_lr: bool = False
    """Linearly anneal the learning rate to 0 at ``TrainConfig.total_env_steps``."""
    adam_eps: float = 1e-5
    """Adam epsilon."""
    clip_eps: float = 0.2
    """ε of the clipped surrogate objective (paper §3: 0.2)."""
    kl_target: float = 0.01
    """d_targ of the adaptive KL penalty: β doubles when KL > 1.5·d_targ and halves when KL < d_targ/1.5."""
    kl_beta_init: float = 1.0
    """Initial KL penalty coefficient β."""
    kl_beta_min: float = 1e-4
    """Lower bound on β, so that a long run of tiny KLs cannot drive it to 0."""
    kl_beta_max: float = 1e4
    """Upper bound on β."""
    vf_coef: float = 0.5
    """c1, weight of the squared-error value loss (V - V_targ)^2."""
    ent_coef: float = 1e-3
    """c2, weight of the entropy bonus S."""
    max_grad_norm: float = 0.5
    """Gradient norm clip, applied to the policy and the value network separately."""
    norm_adv: bool = True
    """Normalise advantages to zero mean, unit std within each minibatch."""
    normalize_reward: bool = False
    """Scale rewards by the running std of the discounted return (statistics are checkpointed)."""
    imitation_coef: float = 0.0
    """c_im, weight of the privileged teacher's imitation term c_im · ||μ(s) - a_teacher(s)||^2 (beyond the
    paper; :mod:`scannav.agent.teacher`); 0 (default) is the paper's PPO loss exactly."""
    imitation_decay_steps: int = 0
    """Env steps over which c_im falls linearly to 0 (counted from the run's step 0); 0 keeps it constant."""
    imitation_only_unsafe: bool = False
    """Count a label only where the policy's own action, held for 3 actions, would come within the onboard
    collision distance of an obstacle (``RouteTeacher(only_when_unsafe=True)``); False: every label."""
    imitation_label: str = "route"
    """The teacher's label: ``"route"``, the route follower's action; ``"nearest_safe"`` (needs
    ``imitation_only_unsafe``), the safe candidate action nearest the policy's own that makes progress along the
    route (:func:`scannav.agent.teacher.nearest_safe_action`)."""
    imitation_stall_gain_m: float = 0.0
    """With ``imitation_label="nearest_safe"``: also count a label where the policy's own action is safe but, held
    for 3 actions, gains less than this route arc length (m) while the nearest-safe label gains at least twice
    that (a hover or a turn back where the way on is open; ``RouteTeacher(stall_gain_m=)``); 0 (default): unsafe
    actions only."""
    imitation_mover_worst_case: bool = False
    """With ``imitation_only_unsafe``: judge the policy's action, and the nearest-safe label, safe only if it stays
    clear whichever way the moving walls and nets go (``RouteTeacher(mover_worst_case=True)``; one frame does not
    show a mover's direction); False (default): the movers' true directions."""
    imitation_mover_zone_m: float = 0.0
    """With ``imitation_only_unsafe``: also count a label, the mover-aware route follower's action (stop in front
    of a moving wall or net, wait for its gap, go), at every state within this distance (m) of the box a mover
    sweeps over its travel (``RouteTeacher(mover_zone_m=)``); 0 (default): unsafe actions only."""
    imitation_mover_zone_label: str = "follower"
    """With ``imitation_mover_zone_m`` > 0, what is labelled in front of a mover (:data:`MOVER_ZONE_LABELS`):
    "follower" (default), the mover-aware follower's action at every state there; "hold", only the states where
    the follower holds position, labelled gas -1 and no climb with the policy's own rotation kept (the follower's
    pure-pursuit heading is a style the policy need not copy); elsewhere in the zone the unsafe test applies
    (``RouteTeacher(mover_zone_label=)``)."""
    imitation_replay_size: int = 0
    """Labelled states (label weight > 0) of past rollouts kept for the imitation term, oldest dropped first
    (:class:`scannav.agent.imitation_replay.LabelledReplay`); each minibatch then also adds
    c_im · ``imitation_replay_coef`` · the mean over ``imitation_replay_batch`` of them of ||μ(s) - a_teacher(s)||^2.
    0 (default): no replay, each label is learned from in its own update only."""
    imitation_replay_batch: int = 64
    """Replayed labelled states per minibatch (with ``imitation_replay_size`` > 0)."""
    imitation_replay_coef: float = 1.0
    """Weight of the replayed imitation term relative to c_im. It is a mean over labelled states only, so at 1 it
    pulls about 1/(label share) times as hard as the rollout's own term, whose mean includes the unlabelled states."""
    mover_aux_coef: float = 0.0
    """c_mv, weight of the auxiliary mover loss c_mv · mean over labelled states of ||h(s) - u(s)||^2, where h is
    the policy's ``mover_head`` and u the privileged unit direction of motion of the mover covering the most
    pixels of the current frame, within ``mover_aux_range_m`` (body frame; :mod:`scannav.agent.mover_labels`). It
    shapes the policy trunk's features to tell which way walls and nets move; 0 (default) is the paper's loss
    (needs ``NetworkConfig.mover_head``)."""
    mover_aux_range_m: float = 5.0
    """A state is labelled only where the surface of the mover in view lies within this distance of the drone
    centre, metres."""

    def __post_init__(self) -> None:
        if self.rollout_mode not in ROLLOUT_MODES:
            raise ValueError(f"PPOConfig.rollout_mode must be one of {ROLLOUT_MODES}, got {self.rollout_mode!r}")
        for name in ("horizon_steps", "episode_max_steps", "update_epochs", "num_minibatches"):
            if getattr(self, name) < 1:
                raise ValueError(f"PPOConfig.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("gamma", "gae_lambda"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"PPOConfig.{name} must be in [0, 1], got {getattr(self, name)}")
        for name in ("learning_rate", "adam_eps", "clip_eps", "kl_target", "kl_beta_min", "max_grad_norm"):
            if not getattr(self, name) > 0:
                raise ValueError(f"PPOConfig.{name} must be > 0, got {getattr(self, name)}")
        if not self.kl_beta_min <= self.kl_beta_init <= self.kl_beta_max:
            raise ValueError("PPOConfig: need kl_beta_min <= kl_beta_init <= kl_beta_max, got "
                             f"{self.kl_beta_min}, {self.kl_beta_init}, {self.kl_beta_max}")
        for name in ("vf_coef", "ent_coef", "imitation_coef", "imitation_decay_steps", "mover_aux_coef",
                     "imitation_replay_size", "imitation_replay_coef"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"PPOConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.imitation_label not in IMITATION_LABELS:
            raise ValueError(f"PPOConfig.imitation_label must be one of {IMITATION_LABELS}, got "
                             f"{self.imitation_label!r}")
        if self.imitation_label == "nearest_safe" and not self.imitation_only_unsafe:
            raise ValueError("PPOConfig.imitation_label 'nearest_safe' corrects unsafe actions only: it needs "
                             "imitation_only_unsafe=True")
        if not self.imitation_stall_gain_m >= 0 or (self.imitation_stall_gain_m > 0
                                                     and self.imitation_label != "nearest_safe"):
            raise ValueError(f"PPOConfig.imitation_stall_gain_m must be >= 0, and > 0 needs imitation_label "
                             f"'nearest_safe'; got {self.imitation_stall_gain_m} with {self.imitation_label!r}")
        if isinstance(self.imitation_mover_zone_m, bool) or not isinstance(self.imitation_mover_zone_m, (int, float)) \
                or not (math.isfinite(self.imitation_mover_zone_m) and self.imitation_mover_zone_m >= 0):
            raise ValueError(f"PPOConfig.imitation_mover_zone_m must be a finite distance >= 0 m, "
                             f"got {self.imitation_mover_zone_m!r}")
        if self.imitation_mover_zone_m > 0 and not self.imitation_only_unsafe:
            raise ValueError("PPOConfig.imitation_mover_zone_m adds labels in front of movers to the unsafe ones: "
                             "it needs imitation_only_unsafe=True")
        if self.imitation_mover_zone_label not in MOVER_ZONE_LABELS:
            raise ValueError(f"PPOConfig.imitation_mover_zone_label must be one of {MOVER_ZONE_LABELS}, got "
                             f"{self.imitation_mover_zone_label!r}")
        if self.imitation_mover_zone_label != "follower" and self.imitation_mover_zone_m <= 0:
            raise ValueError(f"PPOConfig.imitation_mover_zone_label {self.imitation_mover_zone_label!r} says what is "
                             "labelled in front of movers: it needs imitation_mover_zone_m > 0")
        if self.imitation_mover_worst_case and not self.imitation_only_unsafe:
            raise ValueError("PPOConfig.imitation_mover_worst_case judges the policy's actions: it needs "
                             "imitation_only_unsafe=True")
        if self.imitation_replay_batch < 1:
            raise ValueError(f"PPOConfig.imitation_replay_batch must be >= 1, got {self.imitation_replay_batch}")
        if self.imitation_replay_size > 0 and not self.imitation_coef > 0:
            raise ValueError(f"PPOConfig.imitation_replay_size = {self.imitation_replay_size} needs imitation_coef > 0 "
                             "(it replays the teacher's labels)")
        if not math.isfinite(self.imitation_replay_coef):
            raise ValueError(f"PPOConfig.imitation_replay_coef must be finite, got {self.imitation_replay_coef}")
        if not (math.isfinite(self.mover_aux_range_m) and self.mover_aux_range_m > 0):
            raise ValueError(f"PPOConfig.mover_aux_range_m must be a finite distance > 0, got {self.mover_aux_range_m}")


def cpu_has_native_bf16() -> bool:
    """True if oneDNN has native bfloat16 kernels on this CPU (AVX512-BF16 or AMX); emulated bf16 is slower."""
    import torch

    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


@dataclass(frozen=True)
class TrainConfig:
    """The training loop: length, seeding, threads, checkpoints and logging."""

    seed: int = 0
    """Seed of the numpy Generator (action noise, minibatches, env reset seeds) and of torch (weight init)."""
    total_env_steps: int = 1_000_000
    """Training stops once this many env steps (summed over the parallel envs) have been taken."""
    torch_threads: int = 2
    """``torch.set_num_threads`` value (2 cores on the development machine)."""
    checkpoint_every_updates: int = 10
    """Write a checkpoint every K updates (and always after the last one); 0 disables periodic ones."""
    keep_checkpoints: int = 3
    """Keep only the newest this many periodic checkpoints (0 keeps all)."""
    log_every_updates: int = 1
    """Write TensorBoard scalars every this many updates."""
    reward_terms: tuple[str, ...] = REWARD_TERMS
    """Names of the ``info["reward/<term>"]`` entries summed per episode into episodes.csv and TensorBoard."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """The PPO update."""
    network: NetworkConfig = field(default_factory=NetworkConfig)
    """The networks."""
    bf16: str = "off"
    """Run the convolutional trunks in bfloat16 autocast during training (rollout and update):
    "on", "off" or "auto" (on where the CPU has native bf16, AVX512-BF16/AMX). Weights, Adam state,
    heads, losses and exported policies stay float32; only the trunk's convolutions and fc layer
    compute in bf16. Measured 1.7x less CPU per PPO minibatch on the development Xeon (AMX).
    Off by default: on the fake-env learning test (lr 2e-3) one seed of three learned less with it
    (success 0.30 vs 0.85; the other two 0.96 / 0.90 vs 0.86 / 1.0), so it is opt-in until
    measured on the real courses."""

    device: str = "cpu"
    """Where the learner's PPO update runs: "cpu", "cuda" or "auto" (cuda where torch sees a GPU). Rollouts,
    checkpoints, export and the ROS node stay on the CPU; on CUDA the update runs on a GPU copy of the model."""
    amp: str = "off"
    """Autocast of a CUDA learner's update: "off" (float32), "bf16" or "fp16" (with loss scaling). Ignored,
    with a warning, when the learner is on the CPU (there TrainConfig.bf16 applies)."""

    def __post_init__(self) -> None:
        if self.device not in DEVICES:
            raise ValueError(f"TrainConfig.device must be one of {DEVICES}, got {self.device!r}")
        if self.amp not in AMP_MODES:
            raise ValueError(f"TrainConfig.amp must be one of {AMP_MODES}, got {self.amp!r}")
        if self.bf16 not in ("auto", "on", "off"):
            raise ValueError(f"TrainConfig.bf16 must be 'auto', 'on' or 'off', got {self.bf16!r}")
        if self.total_env_steps < 1:
            raise ValueError(f"TrainConfig.total_env_steps must be >= 1, got {self.total_env_steps}")
        if self.torch_threads < 1:
            raise ValueError(f"TrainConfig.torch_threads must be >= 1, got {self.torch_threads}")
        for name in ("checkpoint_every_updates", "keep_checkpoints"):
            if getattr(self, name) < 0:
                raise ValueError(f"TrainConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.log_every_updates < 1:
            raise ValueError(f"TrainConfig.log_every_updates must be >= 1, got {self.log_every_updates}")
        if self.ppo.mover_aux_coef > 0 and not self.network.mover_head:
            raise ValueError("PPOConfig.mover_aux_coef > 0 needs NetworkConfig.mover_head = True (the head it trains)")
        if not all(isinstance(t, str) and t for t in self.reward_terms):
            raise ValueError(f"TrainConfig.reward_terms must be non-empty strings, got {self.reward_terms!r}")

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict (tuples become lists)."""
        return config_to_dict(self)

    def use_bf16(self) -> bool:
        """Whether training runs the trunks in bf16 (resolves "auto" on this CPU)."""
        if self.bf16 == "auto":
            return cpu_has_native_bf16()
        return self.bf16 == "on"

    @staticmethod
    def from_dict(data: Mapping[str, Any], where: str = "train config") -> "TrainConfig":
        """Inverse of :meth:`to_dict`; unknown or mistyped keys raise ValueError naming the key path."""
        return config_from_dict(TrainConfig, data, where)


def resolve_device(name: str):
    """The torch device for ``TrainConfig.device`` ("auto": cuda if torch sees a GPU, else cpu)."""
    import torch

    if name not in DEVICES:
        raise ValueError(f"device must be one of {DEVICES}, got {name!r}")
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda': torch sees no CUDA device here (use 'cpu' or 'auto')")
    return torch.device(name)


@dataclass(frozen=True)
class RayConfig:
    """Where the Ray backend's rollout workers run (``scannav train --backend ray``; see agent/ray_backend.py).

    Saved in the run's config.json under ``backend``; a checkpoint continues bit-identically only on the
    same ``workers`` x ``envs_per_worker`` layout (another layout resumes with fresh episodes)."""

    workers: int = 2
    """N, rollout worker actors; each holds one vector env and a CPU copy of the policy."""
    envs_per_worker: int = 8
    """K, envs in each worker's vector env (the run steps N*K envs)."""
    address: str | None = None
    """Ray cluster to join: "auto" (the one ``ray start`` runs here), "HOST:PORT", or None to start a local one."""
    worker_cpus: float = 1.0
    """Ray CPUs each worker reserves (fractions allowed); N x this must fit the cluster, or the actors never start."""
    worker_threads: int = 1
    """torch and numba threads in each worker (NUMBA_NUM_THREADS, OMP_NUM_THREADS and torch.set_num_threads)."""
    local_cpus: int | None = None
    """CPUs of a local Ray instance started with ``address`` None (None: all of this machine's)."""
    max_worker_restarts: int = 3
    """How often one rollout may lose its worker and be collected again before training stops with an error."""
    start_timeout_s: float = 600.0
    """Seconds a worker may wait to be scheduled and to start (e.g. for free CPUs) before training stops."""

    def __post_init__(self) -> None:
        for name in ("workers", "envs_per_worker", "worker_threads", "max_worker_restarts"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < (0 if name == "max_worker_restarts" else 1):
                raise ValueError(f"RayConfig.{name} must be an integer >= "
                                 f"{0 if name == 'max_worker_restarts' else 1}, got {v!r}")
        if not self.worker_cpus > 0:
            raise ValueError(f"RayConfig.worker_cpus must be > 0, got {self.worker_cpus}")
        if self.local_cpus is not None and self.local_cpus < 1:
            raise ValueError(f"RayConfig.local_cpus must be >= 1 or None, got {self.local_cpus}")
