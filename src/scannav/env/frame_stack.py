"""The last k observed camera frames of B envs (``EnvConfig.frame_stack``), newest first.

Beyond the paper: its SCAN sees one RGB-D frame (§3), from which the direction
of a moving wall or net (0.5 m per action) cannot be told. Stacking the last k
frames, as DQN-style agents do, makes that motion observable.

The history is kept in the observation's channel layout, so building an
observation is a copy: ``rgb`` (B, H, W, 3k) uint8 with channels 3j:3j+3 the
frame j actions ago (j = 0: the current one), ``depth`` (B, H, W, k) float32
metres with channel j the frame j actions ago. The frames are the observed ones
(camera noise included), as the policy saw them.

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


class FrameStack:
    """Rolling history of the last ``k`` frames of ``n`` envs (see module doc)."""

    def __init__(self, n: int, k: int, height_px: int, width_px: int):
        if k < 2:
            raise ValueError(f"FrameStack needs k >= 2 frames (k = 1 is the plain observation), got {k}")
        self.n, self.k = n, k
        self.rgb = np.zeros((n, height_px, width_px, RGB_CHANNELS * k), np.uint8)
        """(n, H, W, 3k) uint8, newest frame in channels 0:3."""
        self.depth_m = np.zeros((n, height_px, width_px, k), np.float32)
        """(n, H, W, k) float32 metres, newest frame in channel 0."""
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
            self.rgb[new] = np.tile(self.rgb[new, ..., :RGB_CHANNELS], (1, 1, 1, self.k))
            self.depth_m[new] = np.repeat(self.depth_m[new, ..., :1], self.k, axis=-1)
            self.fresh[new] = False

    def observation(self, sel: int | slice | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rgb, depth) stacks of envs ``sel``, copies (the history changes in place at the next step)."""
        return self.rgb[sel].copy(), self.depth_m[sel].copy()

    # -- checkpointing -------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """The history (for a bit-identical resume)."""
        return {"k": self.k, "rgb": self.rgb.copy(), "depth_m": self.depth_m.copy(), "fresh": self.fresh.copy()}

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict` output (same k, batch and image size; ValueError otherwise)."""
        if int(state["k"]) != self.k:
            raise ValueError(f"env state holds a stack of {state['k']} frames, this env stacks "
                             f"EnvConfig.frame_stack = {self.k}")
        rgb, depth = np.asarray(state["rgb"]), np.asarray(state["depth_m"])
        if rgb.shape != self.rgb.shape or depth.shape != self.depth_m.shape:
            raise ValueError(f"env state's frame stack has shapes {rgb.shape}/{depth.shape}, this env's "
                             f"{self.rgb.shape}/{self.depth_m.shape}")
        self.rgb[...] = rgb
        self.depth_m[...] = depth
        self.fresh[...] = np.asarray(state["fresh"], dtype=bool)


def check_stack_state(state: dict, stack: FrameStack | None) -> None:
    """ValueError unless ``state`` (an env state_dict) was saved with as many frames as ``stack`` holds."""
    saved = int(state["frame_stack"]["k"]) if "frame_stack" in state else 1
    here = 1 if stack is None else stack.k
    if saved != here:
        raise ValueError(f"env state was saved with EnvConfig.frame_stack = {saved}, this env has "
                         f"frame_stack = {here}")
