"""The policy interface the ROS node serves, and loaders for checkpoints and ONNX files.

A *policy* is any object with

* ``act(obs: dict[str, np.ndarray]) -> np.ndarray`` of shape (3,): the action
  (gas, rotation, elevation) in [-1, 1] (paper §3), from one unbatched
  observation with keys ``rgb`` (H, W, 3) uint8 and/or ``depth`` (H, W, 1)
  float32 metres, exactly as :class:`scannav.env.scan_env.ScanNavEnv` emits;
* optionally ``obs_keys`` (a tuple, subset of ``("rgb", "depth")``; default
  both) and ``image_hw`` ((H, W); default the node's camera size).

The node serves the deterministic policy (the Gaussian's mean), as evaluation does.

:func:`load_policy` picks a loader by file suffix: ``.onnx`` →
:class:`OnnxPolicy` (onnxruntime); ``.pt``/``.pth``/``.ckpt`` or a run folder →
:func:`scannav.agent.inference.load_policy` (a scannav training checkpoint,
see :mod:`scannav.runs`; its ``LoadedPolicy`` already follows this protocol).
Anything else raises ValueError naming the file.

ONNX contract (what ``scannav export`` must write): inputs named ``rgb``
(N, H, W, 3) uint8 and/or ``depth`` (N, H, W, 1) float32 metres, raw as the
env emits them (normalisation lives inside the graph); the first output is the
(N, 3) action mean. An input typed float for ``rgb`` receives the raw 0..255
values as float32.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Protocol, runtime_checkable

import numpy as np

OBS_KEYS = ("rgb", "depth")
"""Observation keys a policy may read, in the env's order."""
TORCH_SUFFIXES = (".pt", ".pth", ".ckpt")
ONNX_SUFFIXES = (".onnx",)


@runtime_checkable
class Policy(Protocol):
    """Anything with ``act(obs) -> (3,) action`` (see module doc)."""

    def act(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """One unbatched observation -> action (3,) = (gas, rotation, elevation)."""
        ...


def policy_obs_keys(policy) -> tuple[str, ...]:
    """The observation keys ``policy`` reads (its ``obs_keys``, default both), validated."""
    keys = tuple(getattr(policy, "obs_keys", OBS_KEYS))
    if not keys or any(k not in OBS_KEYS for k in keys):
        raise ValueError(f"policy.obs_keys must be a non-empty subset of {OBS_KEYS}, got {keys}")
    return keys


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


class OnnxPolicy:
    """An exported policy run by onnxruntime on the CPU (see the ONNX contract in the module doc)."""

    def __init__(self, path: str | Path, intra_op_threads: int = 1):
        import onnxruntime as ort

        self.path = Path(path)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = intra_op_threads  # the node shares 2 cores with the detector
        try:
            self._sess = ort.InferenceSession(str(self.path), opts, providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own exception types for bad files
            raise ValueError(f"policy {self.path}: not a loadable ONNX model ({type(e).__name__}: {e})") from e
        inputs = {i.name: i for i in self._sess.get_inputs()}
        unknown = set(inputs) - set(OBS_KEYS)
        if unknown or not inputs:
            raise ValueError(f"policy {self.path}: ONNX inputs must be named from {OBS_KEYS}, got {sorted(inputs)}")
        self.obs_keys = tuple(k for k in OBS_KEYS if k in inputs)
        self._dtypes = {k: (np.uint8 if inputs[k].type == "tensor(uint8)" else np.float32) for k in self.obs_keys}
        shape = inputs[self.obs_keys[0]].shape
        self.image_hw = (shape[1], shape[2]) if all(isinstance(s, int) for s in shape[1:3]) else None
        self._out = self._sess.get_outputs()[0].name

    def act(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """Run the graph on one observation (a batch of 1) and return the (3,) action."""
        feed = {k: np.ascontiguousarray(obs[k], dtype=self._dtypes[k])[None] for k in self.obs_keys}
        (out,) = self._sess.run([self._out], feed)
        return np.asarray(out, dtype=np.float64).reshape(-1)  # check_action validates the shape


def smoke_test(policy, image_hw: tuple[int, int], where: str) -> None:
    """Run ``policy`` once on a blank observation of the node's input size; ValueError if it cannot.

    Deployment should fail at start-up, not hold forever at the first frame.
    """
    h, w = policy_image_hw(policy, image_hw)
    blank = {"rgb": np.zeros((h, w, 3), np.uint8), "depth": np.zeros((h, w, 1), np.float32)}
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
        policy = OnnxPolicy(p)
    elif p.is_dir() or suffix in TORCH_SUFFIXES:
        from scannav.agent.inference import load_policy as load_checkpoint

        policy = load_checkpoint(p)
    else:
        raise ValueError(f"--policy {p}: unknown policy file type {suffix!r}; expected one of "
                         f"{ONNX_SUFFIXES + TORCH_SUFFIXES} (an ONNX export or a scannav checkpoint) or a run folder")
    smoke_test(policy, image_hw, str(p))
    return policy
