"""What a policy was trained to see (:class:`ObsSpec`) and the check of an env against it.

Shared by the torch policies (:mod:`scannav.agent.inference`) and the ONNX
ones (:mod:`scannav.agent.onnx_policy`): both import this module and neither
imports the other for it. No torch at import: only :func:`trunk_cells` (the
trunk's geometry lives with the network, :func:`scannav.agent.networks.trunk_output_hw`)
and a failed check (:class:`~scannav.runs.CheckpointError`) import it.

A goal-conditioned policy (the navigator, issue 17) also reads the key
``goal`` (:mod:`scannav.env.goal`): :attr:`ObsSpec.has_goal` says so and
:attr:`ObsSpec.goal_max_distance_m` records its distance clip. The check of an
env against a policy fails when one has the goal and the other not.

A frame-stacking policy (``EnvConfig.frame_stack`` = k > 1) reads the last k
frames per image key (``rgb`` 3k channels, ``depth`` k): :attr:`ObsSpec.frame_stack`
records k, and the check fails when the env stacks another number of frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NoReturn

import numpy as np
from gymnasium import spaces

from ..env.frame_stack import FRAME_CHANNELS, check_frame_stride, frame_stack_of  # numpy only
from ..env.goal import GOAL_DIM, GOAL_KEY, goal_box_clip_m, goal_space_bounds  # numpy only
from .config import NetworkConfig

OBS_KEYS = ("rgb", "depth")
"""Image observation keys a policy may read, in the env's (and the network's) order; a goal-conditioned
policy reads :data:`GOAL_KEY` too (see :attr:`ObsSpec.input_keys`)."""


def _fail(msg: str) -> NoReturn:
    # CheckpointError lives in scannav.runs, which imports torch: import it only when there is an error to raise.
    from ..runs import CheckpointError

    raise CheckpointError(msg)


def trunk_cells(height_px: int, width_px: int, network: NetworkConfig | None = None) -> int:
    """Spatial cells after the conv trunk (see :func:`scannav.agent.networks.trunk_output_hw`; imports torch)."""
    from .networks import trunk_output_hw

    h, w = trunk_output_hw(height_px, width_px, network or NetworkConfig())
    return h * w


@dataclass(frozen=True)
class ObsSpec:
    """What a policy was trained to see."""

    keys: tuple[str, ...]
    """Observation keys in network order ("rgb" before "depth")."""
    height_px: int | None
    """Image height; None when only the trunk's feature cells are known (weights-only checkpoints)."""
    width_px: int | None
    """Image width; None like ``height_px``."""
    cells: int
    """Spatial feature cells after the convolutional trunk (always known)."""
    max_range_m: float | None
    """Depth range of the camera the policy saw (None for an RGB-only policy)."""
    has_goal: bool = False
    """The policy also reads ``goal`` (B, 4): body-frame unit vector to the target + distance (the navigator)."""
    goal_max_distance_m: float | None = None
    """The distance clip of that goal, metres (the goal Box's ``high[3]``); None without a goal, or when
    unknown (a foreign ONNX graph with a ``goal`` input), in which case it is not checked."""
    frame_stack: int = 1
    """Frames per image key, newest first (``EnvConfig.frame_stack``): ``rgb`` has 3k channels, ``depth`` k."""
    frame_stride: int = 1
    """Actions between those frames (``EnvConfig.frame_stride``). No observation space shows it (the shapes are
    the same): it comes from a run config or an export's metadata, and 1 where neither says."""

    def __post_init__(self) -> None:
        if self.goal_max_distance_m is not None and not self.has_goal:
            raise ValueError(f"ObsSpec: goal_max_distance_m={self.goal_max_distance_m} given without has_goal")
        if isinstance(self.frame_stack, bool) or not isinstance(self.frame_stack, int) or self.frame_stack < 1:
            raise ValueError(f"ObsSpec: frame_stack must be an int >= 1, got {self.frame_stack!r}")
        check_frame_stride(self.frame_stride, self.frame_stack, "ObsSpec: frame_stride")

    def channels(self, key: str) -> int:
        """Channels of image key ``key`` ("rgb" or "depth") in this spec's observations: per frame x frames."""
        return FRAME_CHANNELS[key] * self.frame_stack

    @property
    def input_keys(self) -> tuple[str, ...]:
        """Every observation key the policy reads: :attr:`keys`, then ``goal`` if :attr:`has_goal`."""
        return self.keys + ((GOAL_KEY,) if self.has_goal else ())

    @property
    def obs_mode(self) -> str:
        """The env ``obs_mode`` giving these keys."""
        return {("depth",): "depth", ("rgb",): "rgb", ("rgb", "depth"): "rgbd"}[self.keys]

    def space(self, network: NetworkConfig | None = None) -> spaces.Dict:
        """An observation space matching the spec (the exact size, or one with the same feature cells
        for the trunk of ``network``, default :class:`NetworkConfig`)."""
        h, w = self.height_px, self.width_px
        if h is None or w is None:
            # Any size with the same trunk output fits the weights; pick a square-ish one.
            net = network or NetworkConfig()
            stride = net.conv1_stride * net.conv2_stride
            side = max(d for d in range(1, int(math.isqrt(self.cells)) + 1) if self.cells % d == 0)
            h, w = stride * side, stride * (self.cells // side)
        sp: dict[str, spaces.Box] = {}
        if "rgb" in self.keys:
            sp["rgb"] = spaces.Box(0, 255, (h, w, self.channels("rgb")), np.uint8)
        if "depth" in self.keys:
            sp["depth"] = spaces.Box(0.0, np.float32(self.max_range_m or 1.0), (h, w, self.channels("depth")),
                                     np.float32)
        if self.has_goal:
            low, high = goal_space_bounds(self.goal_max_distance_m or 1.0)
            sp[GOAL_KEY] = spaces.Box(low, high, (GOAL_DIM,), np.float32)
        return spaces.Dict(sp)

    def describe(self) -> str:
        """Human-readable summary, e.g. "depth 64x64 (range 10 m)", "depth 64x64 (range 10 m) + goal (<= 10 m)",
        "rgb+depth 64x64 x 2 frames (range 10 m)"."""
        size = f"{self.height_px}x{self.width_px}" if self.height_px else f"{self.cells} feature cells"
        rng = f" (range {self.max_range_m:g} m)" if self.max_range_m else ""
        goal = ""
        if self.has_goal:
            goal = f" + goal (<= {self.goal_max_distance_m:g} m)" if self.goal_max_distance_m else " + goal"
        frames = f" x {self.frame_stack} frames" if self.frame_stack > 1 else ""
        if self.frame_stride > 1:
            frames += f" {self.frame_stride} actions apart"
        return f"{'+'.join(self.keys)} {size}{frames}{rng}{goal}"


def describe_observation_space(observation_space: spaces.Dict) -> dict[str, Any]:
    """JSON-able description for ``run_config["observation_space"]`` (read back exactly by :func:`load_policy`)."""
    return describe_spec(spec_from_space(observation_space))


def describe_spec(spec: ObsSpec) -> dict[str, Any]:
    """The ``run_config["observation_space"]`` entry of an :class:`ObsSpec` (see :func:`describe_observation_space`)."""
    out: dict[str, Any] = {"keys": list(spec.keys), "height_px": spec.height_px, "width_px": spec.width_px,
                           "max_range_m": spec.max_range_m}
    if spec.has_goal:  # only then: a goal-blind run's description stays what older scannav wrote
        out["goal_max_distance_m"] = spec.goal_max_distance_m
    if spec.frame_stack > 1:  # likewise: a single-frame run's description is unchanged
        out["frame_stack"] = spec.frame_stack
    if spec.frame_stride > 1:
        out["frame_stride"] = spec.frame_stride
    return out


def goal_max_distance_of(observation_space: spaces.Dict) -> float | None:
    """The distance clip (m) of the space's ``goal`` Box, None without one (ValueError for a malformed one)."""
    box = observation_space.spaces.get(GOAL_KEY)
    return None if box is None else goal_box_clip_m(box)


def spec_from_space(observation_space: spaces.Dict, network: NetworkConfig | None = None) -> ObsSpec:
    """The :class:`ObsSpec` of an env observation space."""
    if not isinstance(observation_space, spaces.Dict):
        raise ValueError(f"observation_space must be a gymnasium Dict space, got {type(observation_space).__name__}")
    keys = tuple(k for k in OBS_KEYS if k in observation_space.spaces)
    if not keys:
        raise ValueError(f"observation_space has neither 'rgb' nor 'depth' (keys {list(observation_space.spaces)})")
    h, w = observation_space.spaces[keys[0]].shape[:2]
    rng = float(np.max(observation_space.spaces["depth"].high)) if "depth" in keys else None
    goal_m = goal_max_distance_of(observation_space)
    return ObsSpec(keys, int(h), int(w), trunk_cells(int(h), int(w), network), rng,
                   has_goal=goal_m is not None, goal_max_distance_m=goal_m,
                   frame_stack=frame_stack_of(observation_space))


def check_compatible(spec: ObsSpec, observation_space: spaces.Dict, source: str,
                     network: NetworkConfig | None = None, allow_extra_keys: bool = False) -> None:
    """Raise :class:`~scannav.runs.CheckpointError` if ``observation_space`` is not what a policy of ``spec``
    (from ``source``, its trunk ``network``) was trained on: keys, resolution (or feature cells), depth
    range, the goal (present in both or in neither; the same distance clip where both are known) and the
    number of stacked frames (``EnvConfig.frame_stack``).

    ``allow_extra_keys``: the env may give more image keys than the policy reads (e.g. an RGB-D env
    recording a video for a depth-only policy, which is fed only its depth). It never excuses a goal
    that one of them has and the other not.
    """
    if allow_extra_keys and isinstance(observation_space, spaces.Dict) and \
            all(k in observation_space.spaces for k in spec.keys):
        keep = spec.keys + ((GOAL_KEY,) if GOAL_KEY in observation_space.spaces else ())
        observation_space = spaces.Dict({k: observation_space.spaces[k] for k in keep})
    try:
        env = spec_from_space(observation_space, network)
    except ValueError as e:  # e.g. channels that are no whole number of frames
        _fail(f"policy {source} was trained on {spec.describe()} observations, but the env's observation space "
              f"is not one a scannav policy reads: {e}")
    if env.keys != spec.keys:
        _fail(f"policy {source} was trained on {spec.describe()} observations, but the env gives "
              f"{env.describe()} (keys differ: obs_mode {spec.obs_mode!r} vs {env.obs_mode!r})")
    if spec.height_px is not None:
        same = (env.height_px, env.width_px) == (spec.height_px, spec.width_px)
    else:
        same = env.cells == spec.cells
    if not same:
        _fail(f"policy {source} was trained on {spec.describe()} images, "
              f"but the env gives {env.describe()} (resolution differs)")
    if spec.max_range_m is not None and env.max_range_m is not None and \
            not math.isclose(spec.max_range_m, env.max_range_m, rel_tol=1e-4):
        _fail(f"policy {source} was trained with a depth range of {spec.max_range_m:g} m, "
              f"but the env's camera range is {env.max_range_m:g} m")
    if env.frame_stack != spec.frame_stack:
        _fail(f"policy {source} was trained on {spec.frame_stack} stacked frame(s) per image key, but the env "
              f"gives {env.frame_stack} ({env.describe()}); build the env with "
              f"EnvConfig(frame_stack={spec.frame_stack})")
    if spec.has_goal and not env.has_goal:
        _fail(f"policy {source} is goal-conditioned (it reads the observation key 'goal', the body-frame unit "
              f"vector to the target + distance), but the env gives no 'goal'; build the env with "
              f"EnvConfig(goal_obs=True)")
    if env.has_goal and not spec.has_goal:
        _fail(f"policy {source} takes no goal, but the env gives the observation key 'goal' "
              f"(EnvConfig.goal_obs is on); fly this policy with goal_obs off")
    if spec.goal_max_distance_m is not None and env.goal_max_distance_m is not None and \
            not math.isclose(spec.goal_max_distance_m, env.goal_max_distance_m, rel_tol=1e-4):
        _fail(f"policy {source} was trained with a goal distance clip of {spec.goal_max_distance_m:g} m, "
              f"but the env's is {env.goal_max_distance_m:g} m (GoalConfig.max_distance_m)")


def check_goal_obs(obs, name: str, batched: bool, batch: int | None = None) -> None:
    """ValueError unless ``obs["goal"]`` is a (4,) vector (``batched``: (``batch``, 4)), as a goal-conditioned
    policy needs; shared by the torch (:mod:`~scannav.agent.inference`) and ONNX policies (same messages)."""
    if GOAL_KEY not in obs or obs[GOAL_KEY] is None:
        raise ValueError(f"observation lacks key 'goal' that the goal-conditioned policy {name} needs "
                         f"(has {sorted(obs)}); build the env with EnvConfig(goal_obs=True)")
    shape = tuple(np.shape(obs[GOAL_KEY]))
    want = (batch, GOAL_DIM) if batched else (GOAL_DIM,)
    if shape != want:
        b = f"({batch}, {GOAL_DIM})" if batched else f"({GOAL_DIM},)"
        raise ValueError(f"observation['goal'] has shape {shape}, policy {name} expects {b}: the unit vector "
                         f"to the target in the body frame and the distance in metres")
