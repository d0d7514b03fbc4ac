"""The policy interface the ROS node serves, and loaders for checkpoints and ONNX files.

A *policy* is any object with

* ``act(obs: dict[str, np.ndarray]) -> np.ndarray`` of shape (3,): the action
  (gas, rotation, elevation) in [-1, 1] (paper §3), from one unbatched
  observation with keys ``rgb`` (H, W, 3) uint8 and/or ``depth`` (H, W, 1)
  float32 metres, exactly as :class:`scannav.env.scan_env.ScanNavEnv` emits;
* optionally ``obs_keys`` (a tuple, subset of ``("rgb", "depth", "goal")``;
  default ``("rgb", "depth")``), ``image_hw`` ((H, W); default the node's
  camera size) and ``frame_stack`` (k, default 1; or ``spec.frame_stack``, as
  scannav's loaded checkpoints have): a policy trained on the last k frames
  (``EnvConfig.frame_stack``) gets ``rgb`` (H, W, 3k) and ``depth`` (H, W, k),
  newest first, from the node's rolling buffer of the frames it decided on.

A *navigator* also reads ``goal``: the (4,) float32 body-frame unit vector to
its current target plus the distance (:mod:`scannav.env.goal`). It is
recognised by ``"goal"`` in ``obs_keys`` or by an input named ``goal`` of its
onnxruntime session (:func:`policy_wants_goal`); the node then feeds the
vector from its goal/path topics (:mod:`scannav.ros.goal_input`).

The node serves the deterministic policy (the Gaussian's mean), as evaluation does.

:func:`load_policy` picks a loader by file suffix: ``.onnx`` →
:func:`scannav.agent.onnx_policy.load_onnx_policy` (onnxruntime; a
``scannav export`` file or any graph that follows the ONNX contract described
there and in docs/ros.md); ``.pt``/``.pth``/``.ckpt`` or a run folder →
:func:`scannav.agent.inference.load_policy` (a scannav training checkpoint,
see :mod:`scannav.runs`). Both return objects that follow this protocol.
Anything else raises ValueError naming the file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Protocol, runtime_checkable

import numpy as np

# torch-free: serving an ONNX policy needs numpy and onnxruntime only.
from scannav.agent.onnx_policy import load_onnx_policy
from scannav.env.frame_stack import check_frame_stride
from scannav.env.goal import GOAL_KEY

IMAGE_KEYS = ("rgb", "depth")
"""The image observation keys."""
POLICY_KEYS = IMAGE_KEYS + (GOAL_KEY,)
"""Every observation key the node can feed, in the env's order."""

TORCH_SUFFIXES = (".pt", ".pth", ".ckpt")
ONNX_SUFFIXES = (".onnx",)


@runtime_checkable
class Policy(Protocol):
    """Anything with ``act(obs) -> (3,) action`` (see module doc)."""

    def act(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """One unbatched observation -> action (3,) = (gas, rotation, elevation)."""
        ...


def policy_wants_goal(policy) -> bool:
    """True for a navigator: an ONNX session with an input named ``goal``; else ``"goal"`` in its
    ``obs_keys``/``input_keys``, or a true ``has_goal`` (scannav's loaded checkpoints)."""
    session = getattr(policy, "session", None)
    if session is not None and callable(getattr(session, "get_inputs", None)):
        # Decided by the graph alone: OnnxPolicy's spec-based properties may import torch for a foreign graph.
        return any(i.name == GOAL_KEY for i in session.get_inputs())
    if GOAL_KEY in tuple(getattr(policy, "obs_keys", ())) or GOAL_KEY in tuple(getattr(policy, "input_keys", ())):
        return True
    return getattr(policy, "has_goal", False) is True


def policy_goal_max_distance_m(policy) -> float | None:
    """The goal distance clip a navigator was trained with, metres, where the policy records it (else None).

    Looked up, without importing torch, as ``policy.goal_max_distance_m``, the
    scannav ONNX metadata's ``goal_max_distance_m`` and a checkpoint's
    ``spec.goal_max_distance_m``.
    """
    candidates = [getattr(policy, "goal_max_distance_m", None)]
    meta = getattr(policy, "metadata", None)
    if isinstance(meta, dict):
        candidates.append(meta.get("goal_max_distance_m"))
        if isinstance(meta.get("observation_space"), dict):
            candidates.append(meta["observation_space"].get("goal_max_distance_m"))
    spec = vars(policy).get("spec") if hasattr(policy, "__dict__") else None  # a field, never a property
    candidates.append(getattr(spec, "goal_max_distance_m", None))
    for c in candidates:
        if isinstance(c, (int, float)) and c > 0 and np.isfinite(c):
            return float(c)
    return None


def policy_obs_keys(policy) -> tuple[str, ...]:
    """The observation keys ``policy`` reads (its ``obs_keys``, default rgb + depth; plus ``goal`` for a
    navigator, :func:`policy_wants_goal`), validated, in :data:`POLICY_KEYS` order."""
    keys = tuple(getattr(policy, "obs_keys", IMAGE_KEYS))
    if not keys or any(k not in POLICY_KEYS for k in keys):
        raise ValueError(f"policy.obs_keys must be a non-empty subset of {POLICY_KEYS}, got {keys}")
    if GOAL_KEY not in keys and policy_wants_goal(policy):
        keys += (GOAL_KEY,)
    return tuple(k for k in POLICY_KEYS if k in keys)


def policy_frame_stack(policy) -> int:
    """Frames per image key ``policy`` reads: its ``frame_stack``, else its ``spec.frame_stack``, else 1."""
    k = getattr(policy, "frame_stack", None)
    if k is None:
        spec = vars(policy).get("spec") if hasattr(policy, "__dict__") else None  # a field, never a property
        k = getattr(spec, "frame_stack", 1)
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise ValueError(f"policy.frame_stack must be an int >= 1, got {k!r}")
    return int(k)


def policy_frame_stride(policy) -> int:
    """Actions between the stacked frames ``policy`` reads: its ``frame_stride``, else its
    ``spec.frame_stride``, else 1 (ValueError for a bad value or a stride without a stack)."""
    s = getattr(policy, "frame_stride", None)
    if s is None:
        spec = vars(policy).get("spec") if hasattr(policy, "__dict__") else None  # a field, never a property
        s = getattr(spec, "frame_stride", 1)
    return check_frame_stride(s, policy_frame_stack(policy), "policy.frame_stride")


def policy_image_hw(policy, default_hw: tuple[int, int]) -> tuple[int, int]:
    """The (H, W) the policy expects (its ``image_hw``, else ``default_hw``)."""
    hw = getattr(policy, "image_hw", None)
    if hw is None:
        return (int(default_hw[0]), int(default_hw[1]))
    h, w = (int(x) for x in hw)
    if h < 1 or w < 1:
        raise ValueError(f"policy.image_hw must be positive, got {hw}")
    return h, w


def check_action(action) -> np.ndarray:
    """A policy's output as a finite (3,) float64 array clipped to [-1, 1], or ValueError."""
    a = np.asarray(action, dtype=np.float64)
    if a.shape == (1, 3):
        a = a[0]
    if a.shape != (3,):
        raise ValueError(f"policy returned an action of shape {a.shape}, expected (3,)")
    if not np.isfinite(a).all():
        raise ValueError(f"policy returned a non-finite action {a}")
    return np.clip(a, -1.0, 1.0)


def smoke_test(policy, image_hw: tuple[int, int], where: str) -> None:
    """Run ``policy`` once on a blank observation of the node's input size; ValueError if it cannot.

    Deployment should fail at start-up, not hold forever at the first frame.
    """
    h, w = policy_image_hw(policy, image_hw)
    k = policy_frame_stack(policy)
    blank = {"rgb": np.zeros((h, w, 3 * k), np.uint8), "depth": np.zeros((h, w, k), np.float32),
             GOAL_KEY: np.array([1.0, 0.0, 0.0, 1.0], np.float32)}  # ahead, 1 m
    try:
        check_action(policy.act({k: blank[k] for k in policy_obs_keys(policy)}))
    except Exception as e:  # any failure here means the node could never fly this policy
        first = str(e).splitlines()[0] if str(e) else ""
        raise ValueError(f"policy {where}: does not run on a {w}x{h} observation "
                         f"({type(e).__name__}: {first}); set --width/--height to its training size") from e


def load_policy(path: str | Path, image_hw: tuple[int, int] = (64, 64)) -> Policy:
    """Load a policy: an ``.onnx`` file, a checkpoint (``.pt``/``.pth``/``.ckpt``) or a run folder.

    ``image_hw`` is the node's input size, used when the policy does not record
    its own; the policy is run once on a blank observation of that size
    (:func:`smoke_test`). Raises ValueError naming the file for a missing file,
    an unknown type or a policy that cannot run.
    """
    p = Path(path)
    if not p.exists():
        raise ValueError(f"--policy {p}: no such file")
    suffix = p.suffix.lower()
    if suffix in ONNX_SUFFIXES:
        policy = load_onnx_policy(p)
    elif p.is_dir() or suffix in TORCH_SUFFIXES:
        from scannav.agent.inference import load_policy as load_checkpoint

        policy = load_checkpoint(p)
    else:
        raise ValueError(f"--policy {p}: unknown policy file type {suffix!r}; expected one of "
                         f"{ONNX_SUFFIXES + TORCH_SUFFIXES} (an ONNX export or a scannav checkpoint) or a run folder")
    smoke_test(policy, image_hw, str(p))
    return policy
