"""Load a trained SCAN policy for evaluation, videos, the demo and ROS (paper §3, §5).

``load_policy(path)`` accepts a run folder (its newest checkpoint), a checkpoint
file (``torch.load(weights_only=True)`` through :func:`scannav.runs.load_checkpoint`)
or, once :mod:`scannav.agent.export` exists, an ``.onnx`` file. The returned
:class:`LoadedPolicy` knows which observation it was trained on (keys, image
size, depth range) and refuses an env that gives something else
(:meth:`LoadedPolicy.check_compatible`), so a depth-only policy is never fed
RGB-D frames and a 64x64 policy is never fed 32x32 ones.

Where the observation description comes from, in order:

1. ``run_config["observation_space"]`` as written by :func:`describe_observation_space`
   (exact: keys, H, W, depth range);
2. ``run_config["env"]`` holding an env config dict (``obs_mode``, ``world.camera``);
3. the network weights themselves: the first convolution's input channels give the
   keys (1 = depth, 3 = rgb, 4 = rgbd), the depth-scale buffer gives the range and
   the fully connected layer's width gives the number of feature cells after the
   two stride-2 convolutions (the image size up to that stride). Frame stacks
   (``EnvConfig.frame_stack`` = k) multiply the channels by k; where that is
   ambiguous (3 = rgb or a 3-frame depth stack, 4, 12) one frame is assumed.

Actions: deterministic = the Gaussian mean; stochastic = mean + std * noise with the
noise drawn from a passed ``numpy.random.Generator``. Both are clipped to [-1, 1].
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from gymnasium import spaces

from .. import runs
from ..env.frame_stack import MAX_FRAME_STACK, SINGLE_FRAME_KEYS, check_frame_stride  # numpy only
from ..runs import CheckpointError
from .config import NetworkConfig, TrainConfig
from .networks import OBS_KEYS, ActorCritic, obs_to_torch
from .obs_spec import GOAL_DIM, ObsSpec, check_compatible, check_goal_obs, spec_from_space, trunk_cells

PolicyFn = Callable[[dict, dict], np.ndarray]
"""(observation, info) -> action (3,), the type :func:`scannav.eval.episodes.fly_episode` flies."""

ACTION_DIM = 3
_CHANNELS_TO_KEYS = SINGLE_FRAME_KEYS


def _stacked_channels() -> dict[int, tuple[tuple[str, ...], int]]:
    """conv1 input channels -> (keys, frames) of the frame stacks (k = 2..MAX_FRAME_STACK) that no single-frame
    policy has and no other stack shares: 2, 6, 8, 9 and 16. The others are ambiguous (3 = rgb or a 3-frame depth
    stack, 4, 12): read as one frame, or refused; the run config says k exactly."""
    layouts: dict[int, list[tuple[tuple[str, ...], int]]] = {}
    for c, keys in SINGLE_FRAME_KEYS.items():
        for k in range(1, MAX_FRAME_STACK + 1):
            layouts.setdefault(c * k, []).append((keys, k))
    return {c: ls[0] for c, ls in layouts.items() if len(ls) == 1 and ls[0][1] > 1}


_STACKED_CHANNELS = _stacked_channels()


def _frame_stack_of_config(d: dict[str, Any]) -> int:
    """``frame_stack`` of a run config's observation_space or env block (absent: 1, every older run)."""
    k = d.get("frame_stack", 1)
    if isinstance(k, bool) or not isinstance(k, int) or k < 1:
        raise CheckpointError(f"run config: frame_stack must be an int >= 1, got {k!r}")
    return k


def _frame_stride_of_config(run_config: dict[str, Any], frames: int) -> int:
    """``frame_stride`` of a run config: its observation_space block's, else its env block's (absent: 1, every
    older run); CheckpointError for a bad value. No observation space shows the stride, so this is the only
    place a checkpoint records it."""
    for block in ("observation_space", "env"):
        d = run_config.get(block)
        if isinstance(d, dict) and "frame_stride" in d:
            try:
                return check_frame_stride(d["frame_stride"], frames, f"run config {block}.frame_stride")
            except ValueError as e:
                raise CheckpointError(str(e)) from None
    return 1


def _spec_from_run_config(run_config: dict[str, Any], network: NetworkConfig | None = None) -> ObsSpec | None:
    spec = _spec_from_run_config_blocks(run_config, network)
    if spec is not None:  # read even for one frame, so that a config with a stride and no stack is refused
        stride = _frame_stride_of_config(run_config, spec.frame_stack)
        spec = spec if stride == 1 else replace(spec, frame_stride=stride)
    return spec


def _spec_from_run_config_blocks(run_config: dict[str, Any], network: NetworkConfig | None) -> ObsSpec | None:
    d = run_config.get("observation_space")
    if isinstance(d, dict) and "keys" in d:
        keys = tuple(k for k in OBS_KEYS if k in d["keys"])
        h, w = int(d["height_px"]), int(d["width_px"])
        goal_m = d.get("goal_max_distance_m")  # absent: a goal-blind policy (and every older checkpoint)
        return ObsSpec(keys, h, w, trunk_cells(h, w, network), d.get("max_range_m"), has_goal=goal_m is not None,
                       goal_max_distance_m=None if goal_m is None else float(goal_m),
                       frame_stack=_frame_stack_of_config(d))
    env = run_config.get("env")
    if isinstance(env, dict) and "obs_mode" in env:
        keys = {"depth": ("depth",), "rgb": ("rgb",), "rgbd": ("rgb", "depth")}.get(env["obs_mode"])
        cam = env.get("world", {}).get("camera", {}) if isinstance(env.get("world"), dict) else {}
        if keys is not None and {"width_px", "height_px"} <= set(cam):
            h, w = int(cam["height_px"]), int(cam["width_px"])
            cam_range_m = float(cam.get("max_range_m", 10.0))
            rng = cam_range_m if "depth" in keys else None
            goal_m = None
            if env.get("goal_obs"):  # EnvConfig.goal_obs; the clip is GoalConfig.max_distance_m or the camera range
                goal = env.get("goal") if isinstance(env.get("goal"), dict) else {}
                goal_m = float(goal["max_distance_m"]) if goal.get("max_distance_m") is not None else cam_range_m
            return ObsSpec(keys, h, w, trunk_cells(h, w, network), rng, has_goal=goal_m is not None,
                           goal_max_distance_m=goal_m, frame_stack=_frame_stack_of_config(env))
    return None


def _spec_from_weights(model_state: dict[str, Any], where: str) -> ObsSpec:
    try:
        conv1 = model_state["policy.trunk.conv1.weight"]
        fc = model_state["policy.trunk.fc.weight"]
        depth_scale = float(model_state["policy.pre.depth_scale"])
    except KeyError as e:
        raise CheckpointError(f"checkpoint {where}: model state lacks {e.args[0]!r} (not a SCAN ActorCritic)") from None
    keys, frames = _CHANNELS_TO_KEYS.get(int(conv1.shape[1])), 1
    if keys is None and int(conv1.shape[1]) in _STACKED_CHANNELS:
        keys, frames = _STACKED_CHANNELS[int(conv1.shape[1])]
    if keys is None:
        raise CheckpointError(f"checkpoint {where}: first convolution has {conv1.shape[1]} input channels; "
                              "expected 1 (depth), 3 (rgb) or 4 (rgbd) per frame, and no run config says how "
                              "many frames are stacked")
    c2 = int(model_state["policy.trunk.conv2.weight"].shape[0])
    goal_scale = model_state.get("policy.pre.goal_scale")  # only goal-conditioned networks have it
    goal_m = None
    if goal_scale is not None:
        if tuple(goal_scale.shape) != (GOAL_DIM,) or not float(goal_scale[GOAL_DIM - 1]) > 0:
            raise CheckpointError(f"checkpoint {where}: policy.pre.goal_scale is {goal_scale.tolist()}, "
                                  f"expected ({GOAL_DIM},) with a positive distance scale")
        goal_m = 1.0 / float(goal_scale[GOAL_DIM - 1])
    flat = int(fc.shape[1]) - (GOAL_DIM if goal_m is not None else 0)  # the goal joins the conv features at fc
    if flat % c2:
        raise CheckpointError(f"checkpoint {where}: fc width {flat} is not a multiple of conv2 channels {c2}")
    rng = 1.0 / depth_scale if "depth" in keys and depth_scale > 0 else None
    return ObsSpec(keys, None, None, flat // c2, rng, has_goal=goal_m is not None, goal_max_distance_m=goal_m,
                   frame_stack=frames)


@dataclass
class LoadedPolicy:
    """A policy network ready to act, with what it was trained to see."""

    model: ActorCritic
    """The networks (eval mode, CPU)."""
    spec: ObsSpec
    """The observation the policy expects."""
    source: str
    """Where it came from: a checkpoint path or "untrained(seed=...)"."""
    name: str
    """Short name for tables and folders (run name, checkpoint stem or "untrained")."""
    train_config: TrainConfig | None = None
    """The run's training config, if known."""
    run_config: dict[str, Any] = field(default_factory=dict)
    """The caller's extra run config saved with the checkpoint."""
    counters: dict[str, int] = field(default_factory=dict)
    """{"update", "global_step", "episodes"} at the checkpoint."""

    @property
    def obs_keys(self) -> tuple[str, ...]:
        """Image observation keys the networks read ("rgb" and/or "depth"; see :attr:`input_keys`)."""
        return self.spec.keys

    @property
    def has_goal(self) -> bool:
        """Whether the policy also reads ``goal`` (4,): body-frame unit vector to the target + distance, m."""
        return self.spec.has_goal

    @property
    def input_keys(self) -> tuple[str, ...]:
        """Every observation key the policy reads: :attr:`obs_keys`, then ``goal`` if :attr:`has_goal`."""
        return self.spec.input_keys

    @property
    def image_hw(self) -> tuple[int, int] | None:
        """(H, W) the policy was trained on, if known (the ROS node's policy protocol)."""
        return None if self.spec.height_px is None else (self.spec.height_px, int(self.spec.width_px))

    def check_compatible(self, observation_space: spaces.Dict, allow_extra_keys: bool = False) -> None:
        """Raise CheckpointError if the env's observations are not what the policy was trained on.

        ``allow_extra_keys``: the env may give more keys than the policy reads (e.g. an RGB-D env
        recording a video for a depth-only policy, which is fed only its depth).
        """
        check_compatible(self.spec, observation_space, self.source,
                         self.train_config.network if self.train_config else None, allow_extra_keys)

    def _check_obs(self, obs: dict[str, np.ndarray], batched: bool) -> None:
        for k in self.spec.keys:
            if k not in obs or obs[k] is None:
                raise ValueError(f"observation lacks key {k!r} that policy {self.name} needs (has {sorted(obs)})")
            shape = np.shape(obs[k])
            hwc = shape[1:] if batched else shape
            want_c = self.spec.channels(k)
            if len(hwc) != 3 or hwc[2] != want_c or (
                    self.spec.height_px is not None and hwc[:2] != (self.spec.height_px, self.spec.width_px)):
                want = f"({self.spec.height_px}, {self.spec.width_px}, {want_c})" if self.spec.height_px \
                    else f"(H, W, {want_c})"
                raise ValueError(f"observation[{k!r}] has shape {shape}, policy {self.name} expects "
                                 f"{'(B, ) + ' if batched else ''}{want}")
        if self.spec.has_goal:
            check_goal_obs(obs, self.name, batched, int(np.shape(obs[self.spec.keys[0]])[0]) if batched else None)

    def act_batch(self, obs: dict[str, np.ndarray], deterministic: bool = True,
                  rng: np.random.Generator | None = None) -> np.ndarray:
        """Actions (B, 3) in [-1, 1] for a batch of observations (B, H, W, C) per key."""
        self._check_obs(obs, batched=True)
        b = int(np.shape(obs[self.spec.keys[0]])[0])
        noise = None
        if not deterministic:
            if rng is None:
                raise ValueError("act: a stochastic action (deterministic=False) needs rng, a numpy Generator")
            noise = torch.from_numpy(rng.standard_normal((b, self.model.action_dim)).astype(np.float32))
        with torch.no_grad():
            # The policy network alone (ActorCritic.act would also run the value network): same mean and noise.
            mean = self.model.policy(obs_to_torch(obs, self.spec.input_keys))
            action = mean if noise is None else mean + torch.exp(self.model.policy.log_std) * noise
            action = self.model.clip_action(action)
        return np.clip(action.numpy().astype(np.float32), -1.0, 1.0)

    def act(self, obs: dict[str, np.ndarray], deterministic: bool = True,
            rng: np.random.Generator | None = None) -> np.ndarray:
        """Action (3,) in [-1, 1] for one observation (per key one (H, W, C) array)."""
        self._check_obs(obs, batched=False)
        return self.act_batch({k: np.asarray(obs[k])[None] for k in self.spec.input_keys}, deterministic, rng)[0]

    def policy_fn(self, deterministic: bool = True, rng: np.random.Generator | None = None) -> PolicyFn:
        """(obs, info) -> action, for :func:`scannav.eval.episodes.fly_episode`."""
        if not deterministic and rng is None:
            raise ValueError("policy_fn: deterministic=False needs rng, a numpy Generator")
        return lambda obs, info: self.act(obs, deterministic, rng)


def random_init_policy(observation_space: spaces.Dict, action_space: spaces.Box | None = None, seed: int = 0,
                       network: NetworkConfig | None = None) -> LoadedPolicy:
    """An untrained ActorCritic (fresh initialisation from ``seed``), to compare "untrained vs trained" (Figs 11-16)."""
    action_space = action_space or spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)
    spec = spec_from_space(observation_space)
    # Seed torch's init inside a forked RNG so the caller's global torch state is untouched.
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed))
        model = ActorCritic(observation_space, action_space, network or NetworkConfig())
    model.eval()
    return LoadedPolicy(model, spec, source=f"untrained(seed={seed})", name="untrained")


def resolve_checkpoint(path: str | Path) -> Path:
    """A checkpoint file from a run folder (its newest checkpoint), a checkpoints/ folder or a file."""
    p = Path(path)
    if p.is_dir():
        run_dir = p.parent if p.name == "checkpoints" and not (p / "checkpoints").is_dir() else p
        return runs.latest_checkpoint(run_dir)
    if p.is_file():
        return p
    raise CheckpointError(f"no such run folder or checkpoint file: {p}")


def _policy_name(ckpt: Path) -> str:
    if ckpt.parent.name == "checkpoints":
        return ckpt.parent.parent.name or ckpt.stem
    return ckpt.stem


def _load_onnx(path: Path):
    # Imported here: only .onnx files need it.
    from .onnx_policy import load_onnx_policy

    return load_onnx_policy(path)


def load_policy(path: str | Path) -> LoadedPolicy:
    """Load a run folder (newest checkpoint), a checkpoint file or an ``.onnx`` file.

    Raises :class:`~scannav.runs.CheckpointError` (a ValueError) naming the path and the problem
    for a missing run, a run without checkpoints, a corrupt or foreign file, or weights that do not fit.
    """
    p = Path(path)
    if p.suffix == ".onnx":
        if not p.is_file():
            raise CheckpointError(f"no such ONNX file: {p}")
        return _load_onnx(p)
    ckpt = resolve_checkpoint(p)
    data = runs.load_checkpoint(ckpt)
    try:
        train_config = TrainConfig.from_dict(data["train_config"], where=f"{ckpt}: train_config")
    except ValueError as e:
        raise CheckpointError(str(e)) from e
    run_config = data["run_config"] if isinstance(data["run_config"], dict) else {}
    state = data["model"]
    if not isinstance(state, dict):
        raise CheckpointError(f"checkpoint {ckpt}: 'model' is not a state dict")
    spec = _spec_from_run_config(run_config, train_config.network) or _spec_from_weights(state, str(ckpt))
    action_space = spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)
    try:
        model = ActorCritic(spec.space(train_config.network), action_space, train_config.network)
        model.load_state_dict(state)
    except (RuntimeError, ValueError, KeyError) as e:
        first = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise CheckpointError(f"checkpoint {ckpt}: weights do not fit a {spec.describe()} policy "
                              f"with {train_config.network} ({first})") from e
    model.eval()
    counters = {k: int(v) for k, v in data.get("counters", {}).items()}
    return LoadedPolicy(model, spec, str(ckpt), _policy_name(ckpt), train_config, run_config, counters)


def load_policy_fn(path: str | Path, env, deterministic: bool = True, rng: np.random.Generator | None = None,
                   allow_extra_keys: bool = False) -> PolicyFn:
    """Load ``path`` and check it against ``env.observation_space``; returns (obs, info) -> action.

    ``allow_extra_keys``: accept an env giving more keys than the policy reads (it is fed only its own).
    """
    policy = load_policy(path)
    policy.check_compatible(env.observation_space, allow_extra_keys=allow_extra_keys)
    return policy.policy_fn(deterministic, rng)
