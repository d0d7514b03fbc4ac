"""The last k observed camera frames of B envs (``EnvConfig.frame_stack``), newest first,
``EnvConfig.frame_stride`` = s actions apart.

Beyond the paper: its SCAN sees one RGB-D frame (§3), from which the direction
of a moving wall or net (0.5 m per action) cannot be told. Stacking the last k
frames, as DQN-style agents do, makes that motion observable.

The history is kept in the observation's channel layout, so building an
observation is a copy: ``rgb`` (B, H, W, 3k) uint8 with channels 3j:3j+3 the
frame j actions ago (j = 0: the current one), ``depth`` (B, H, W, k) float32
metres with channel j the frame j actions ago. The frames are the observed ones
(camera noise included), as the policy saw them.

With a stride s > 1 (beyond the paper, and beyond DQN's stack) the slots are the
frames 0, s, 2s, ..., (k-1)s actions ago: the same k-frame network remembers
(k-1)s actions back. Why: a wall sliding over the route enters the 90° view from
the side and is often out of it again in the last two frames when the drone
reaches its sweep, yet in view 3-8 actions earlier (``reports/notes.md``,
"Movers: where the navigator fails"). The history then keeps all (k-1)s + 1
frames (:attr:`FrameStack.span`) and the observation picks every s-th.

Protocol, shared by :class:`~scannav.env.core.TaskBatch` and
:class:`~scannav.env.multi_course.MultiCourseTask` so that both stack alike:

* :meth:`FrameStack.restart` on an episode reset: the env's next recorded frame
  fills every slot (there is no past yet; a zero frame would read as a wall at
  0 m);
* :meth:`FrameStack.shift` once per step, before its frames are rendered: every
  slot moves one frame older and the oldest drops out;
* :meth:`FrameStack.record` after each render: the new frames go to slot 0
  (all slots for restarted envs). A second render without a step (a re-render)
  overwrites slot 0 only, so the history never advances without a step.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

RGB_CHANNELS = 3
"""Channels of one RGB frame."""
FRAME_CHANNELS = {"rgb": 3, "depth": 1}
"""Channels of one frame per image key; a stack of k frames has k times as many."""
MAX_FRAME_STACK = 4
"""Largest ``EnvConfig.frame_stack``: 4 frames span 1.5 s at the 2 Hz action rate (DQN's stack of 4)."""
MAX_FRAME_STRIDE = 8
"""Largest ``EnvConfig.frame_stride``: frames up to 8 actions (4 s at 2 Hz) apart. On mover-only courses the mover
the shipped navigator hit was in view 4-8 actions before most of its crashes and rarely only earlier
(``reports/notes.md``, "Movers: where the navigator fails")."""
SINGLE_FRAME_KEYS = {sum(FRAME_CHANNELS[k] for k in keys): keys for keys in (("depth",), ("rgb",), ("rgb", "depth"))}
"""A network's input channels for one frame -> its image keys (1 depth, 3 rgb, 4 rgbd), rgb before depth."""


def frame_stack_of(observation_space: spaces.Dict) -> int:
    """Frames per image key of a Dict space (rgb (H, W, 3k) and/or depth (H, W, k), the same k for both);
    ValueError naming the key for a shape that is not a whole number of frames, or differing stacks."""
    stacks = {}
    for key in FRAME_CHANNELS:
        box = observation_space.spaces.get(key)
        if box is None:
            continue
        if not isinstance(box, spaces.Box) or len(box.shape) != 3:
            raise ValueError(f"observation_space['{key}'] must be a Box of shape (H, W, C), got {box}")
        c, per = int(box.shape[2]), FRAME_CHANNELS[key]
        if c < per or c % per:
            raise ValueError(f"observation_space['{key}'] must have {per} channel(s) per frame (k frames: "
                             f"{per}k), got shape {box.shape}")
        stacks[key] = c // per
    if len(set(stacks.values())) > 1:
        raise ValueError(f"observation_space: 'rgb' and 'depth' stack different numbers of frames: {stacks}")
    return next(iter(stacks.values()), 1)


def check_frame_stride(stride, k: int, what: str = "EnvConfig.frame_stride") -> int:
    """``stride`` as an int in [1, MAX_FRAME_STRIDE] (and 1 unless ``k`` >= 2 frames are stacked), or a
    ValueError naming ``what``."""
    # bool is an int subclass: True would silently mean a stride of 1.
    if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or not 1 <= stride <= MAX_FRAME_STRIDE:
        raise ValueError(f"{what} must be an int in [1, {MAX_FRAME_STRIDE}], got {stride!r}")
    if stride > 1 and k < 2:
        raise ValueError(f"{what} = {stride} needs a frame stack (frame_stack >= 2): with {k} frame there are no "
                         "older frames to space apart")
    return int(stride)


class FrameStack:
    """Rolling history of the last ``k`` frames of ``n`` envs, ``stride`` actions apart (see module doc)."""

    def __init__(self, n: int, k: int, height_px: int, width_px: int, stride: int = 1):
        if k < 2:
            raise ValueError(f"FrameStack needs k >= 2 frames (k = 1 is the plain observation), got {k}")
        self.n, self.k = n, k
        self.stride = check_frame_stride(stride, k, "FrameStack stride")
        """Actions between consecutive observed slots."""
        self.span = (k - 1) * self.stride + 1
        """Frames kept: the current one and the (k-1)·stride before it."""
        self.rgb = np.zeros((n, height_px, width_px, RGB_CHANNELS * self.span), np.uint8)
        """(n, H, W, 3·span) uint8, every kept frame, newest in channels 0:3 (the observation picks every
        stride-th)."""
        self.depth_m = np.zeros((n, height_px, width_px, self.span), np.float32)
        """(n, H, W, span) float32 metres, newest frame in channel 0."""
        slots = np.arange(k) * self.stride
        self._rgb_channels = (RGB_CHANNELS * slots[:, None] + np.arange(RGB_CHANNELS)).ravel()
        self._depth_channels = slots
        self.fresh = np.ones(n, dtype=bool)
        """Envs whose next recorded frame fills every slot (restarted, not yet recorded)."""

    def restart(self, i: int) -> None:
        """Env ``i`` began a new episode: its next recorded frame fills the whole history."""
        self.fresh[i] = True

    def shift(self) -> None:
        """One step passed in every env: each slot becomes one frame older (slot 0 awaits :meth:`record`)."""
        # numpy copies overlapping source and destination through a buffer, so this shift is exact.
        self.rgb[..., RGB_CHANNELS:] = self.rgb[..., :-RGB_CHANNELS]
        self.depth_m[..., 1:] = self.depth_m[..., :-1]

    def record(self, sel: np.ndarray | slice, depth_m: np.ndarray, rgb: np.ndarray) -> None:
        """The frames just rendered for envs ``sel``: ``depth_m`` (K, H, W) metres, ``rgb`` (K, H, W, 3) uint8,
        in ``sel`` order. They become slot 0, and every slot of envs that were restarted."""
        idx = np.arange(self.n)[sel]
        self.rgb[idx, ..., :RGB_CHANNELS] = rgb
        self.depth_m[idx, ..., 0] = depth_m
        new = idx[self.fresh[idx]]
        if len(new):
            self.rgb[new] = np.tile(self.rgb[new, ..., :RGB_CHANNELS], (1, 1, 1, self.span))
            self.depth_m[new] = np.repeat(self.depth_m[new, ..., :1], self.span, axis=-1)
            self.fresh[new] = False

    def observation(self, sel: int | slice | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rgb, depth) stacks of envs ``sel``: (.., H, W, 3k) and (.., H, W, k), the frames 0, s, .., (k-1)s
        actions ago; copies (the history changes in place at the next step)."""
        if self.stride == 1:
            return self.rgb[sel].copy(), self.depth_m[sel].copy()
        return self.rgb[sel][..., self._rgb_channels], self.depth_m[sel][..., self._depth_channels]

    # -- checkpointing -------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """The history (for a bit-identical resume)."""
        out = {"k": self.k, "rgb": self.rgb.copy(), "depth_m": self.depth_m.copy(), "fresh": self.fresh.copy()}
        if self.stride > 1:  # only then: a stride-1 state keeps exactly the keys older scannav wrote
            out["stride"] = self.stride
        return out

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict` output (same k, stride, batch and image size; ValueError otherwise)."""
        if int(state["k"]) != self.k:
            raise ValueError(f"env state holds a stack of {state['k']} frames, this env stacks "
                             f"EnvConfig.frame_stack = {self.k}")
        if int(state.get("stride", 1)) != self.stride:
            raise ValueError(f"env state holds frames {state.get('stride', 1)} action(s) apart, this env's "
                             f"EnvConfig.frame_stride is {self.stride}")
        rgb, depth = np.asarray(state["rgb"]), np.asarray(state["depth_m"])
        if rgb.shape != self.rgb.shape or depth.shape != self.depth_m.shape:
            raise ValueError(f"env state's frame stack has shapes {rgb.shape}/{depth.shape}, this env's "
                             f"{self.rgb.shape}/{self.depth_m.shape}")
        self.rgb[...] = rgb
        self.depth_m[...] = depth
        self.fresh[...] = np.asarray(state["fresh"], dtype=bool)


def check_stack_state(state: dict, stack: FrameStack | None) -> None:
    """ValueError unless ``state`` (an env state_dict) was saved with as many frames, as far apart, as
    ``stack`` holds."""
    saved = int(state["frame_stack"]["k"]) if "frame_stack" in state else 1
    here = 1 if stack is None else stack.k
    if saved != here:
        raise ValueError(f"env state was saved with EnvConfig.frame_stack = {saved}, this env has "
                         f"frame_stack = {here}")
    saved_s = int(state["frame_stack"].get("stride", 1)) if "frame_stack" in state else 1
    here_s = 1 if stack is None else stack.stride
    if saved_s != here_s:
        raise ValueError(f"env state was saved with EnvConfig.frame_stride = {saved_s}, this env has "
                         f"frame_stride = {here_s}")
