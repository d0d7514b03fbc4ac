"""Export a trained SCAN policy to ONNX (deployment, paper §5); :mod:`scannav.agent.onnx_policy` runs it.

The paper runs its TensorFlow network at ~40 ms per waypoint (i9 + 1080Ti) and
notes that for deployment "the weights should be extracted and loaded in C/C++
code". ONNX is that hand-off: :func:`export_onnx` writes the **policy mean
network** only (the value network is not needed to fly), with the observation
normalisation inside the graph, so a consumer feeds the env's raw observations:

* inputs, named as the observation keys, batch axis dynamic:
  ``rgb`` uint8 (B, H, W, 3) and/or ``depth`` float32 (B, H, W, 1) in metres
  (z-depth, see docs/conventions.md); the graph normalises them as
  :class:`~scannav.agent.networks.ObsPreprocessor` does (RGB / 255, depth /
  range clamped to [0, 1]), with the scale factors folded into the first
  convolution's weights (see :class:`_PolicyMeanGraph`);
  a frame-stacking policy (``EnvConfig.frame_stack`` = k > 1) takes ``rgb``
  (B, H, W, 3k) and ``depth`` (B, H, W, k), newest frame first, and its
  metadata records ``frame_stack`` (absent: one frame); a ``NetworkConfig.frame_delta``
  policy, which trains on frame differences, is folded back into raw-frame
  weights (:func:`~scannav.agent.networks.delta_to_raw_conv1`), so its graph
  takes the same inputs;
* for a goal-conditioned policy (the navigator, issue 17) one more input,
  ``goal`` float32 (B, 4): the env's goal vector, the body-frame unit vector
  to the current target and the distance in metres, raw (the graph divides
  the distance by its clip and clamps every entry to [-1, 1], as
  :class:`~scannav.agent.networks.ObsPreprocessor` does);
* outputs: ``action_mean`` (B, 3), the Gaussian mean, and ``action`` (B, 3),
  the mean clipped to [-1, 1] (the deterministic action the env is given), as
  the ONNX contract of :mod:`scannav.agent.onnx_policy` names them.

The file's ``metadata_props`` (keys :data:`META_PREFIX` + name, values JSON)
record the observation keys, image size, depth range, the goal input
(``goal_max_distance_m``: its distance clip, null without one; ``inputs``: every
input name in order), the learned log-std (so
:class:`OnnxPolicy` can act stochastically), the source checkpoint, the run and
train configs, the scannav version and the measured ONNX-vs-PyTorch parity.

Every export is checked: random and extreme inputs (uint8 0/255, depth 0, the
range, beyond the range; goal entries beyond [-1, 1] and distances beyond the
clip) go through PyTorch and onnxruntime and the largest
absolute difference must be <= :data:`PARITY_TOL`, else ValueError and no file.
The file is written atomically (temp file + ``os.replace``).
"""

from __future__ import annotations

import copy
import io
import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from .. import __version__ as SCANNAV_VERSION
from .. import runs
from .config import NetworkConfig
from .inference import LoadedPolicy, load_policy
from .networks import ActorCritic, delta_to_raw_conv1, obs_to_torch
from .obs_spec import GOAL_DIM, GOAL_KEY, ObsSpec
# The reader of these files; re-exported so that ``export.load_onnx_policy`` etc. keep working.
from .onnx_policy import (INPUT_DTYPES, META_PREFIX, ONNX_FORMAT, ONNX_FORMAT_VERSION,  # noqa: F401
                          OUTPUT_NAMES, OnnxPolicy, load_onnx_policy, onnx_session, read_onnx_metadata)

PARITY_TOL = 1e-5
"""Largest allowed |onnxruntime - PyTorch| on any output element at export time."""
ACTION_SEMANTICS = ("action = (gas, rotation, elevation), each in [-1, 1] (paper §3): 'action_mean' is the "
                    "Gaussian policy mean, 'action' the mean clipped to [-1, 1] (deterministic policy); "
                    "stochastic action = clip(mean + exp(log_std) * N(0, 1), -1, 1)")


class _PolicyMeanGraph(nn.Module):
    """The traced module: raw observations (in ``keys`` order) → (mean, clipped mean).

    The same function as ``model.policy`` (ObsPreprocessor, trunk, mean head)
    up to float rounding, which the parity check bounds, but with the
    normalisation folded into the first convolution: since
    ``clamp(d / r, 0, 1) = clamp(d, 0, r) / r``, the graph feeds the raw RGB
    (as float) and the depth clamped to [0, r] to a copy of ``conv1`` whose
    weights are scaled per input channel by 1/255 or 1/r. That drops two
    full-image multiplies; onnxruntime measured ~25% faster at batch 1
    (0.25 -> 0.18 ms median, 64x64 RGB-D, loaded 2-core VM).

    A goal-conditioned network takes ``goal`` (B, 4) as its last input, scaled by
    ``goal_scale`` and clamped to [-1, 1] here (four numbers: nothing to fold).
    """

    def __init__(self, model: ActorCritic, keys: tuple[str, ...]) -> None:
        super().__init__()
        pre = model.policy.pre
        if tuple(keys) != tuple(pre.input_keys):
            raise ValueError(f"export: observation keys {keys} differ from the network's {pre.input_keys}")
        self.keys = keys
        if pre.goal_dim:
            self.register_buffer("goal_scale", pre.goal_scale.detach().clone())
        else:
            self.goal_scale = None
        self.trunk = copy.deepcopy(model.policy.trunk)  # conv1 rescaled below; the model itself is untouched
        self.mean_head = model.policy.mean_head
        k = pre.frame_stack  # k stacked frames: 3k rgb channels, then k depth channels
        scale = [float(pre.rgb_scale)] * 3 * k if "rgb" in keys else []
        scale += [float(pre.depth_scale)] * k if "depth" in keys else []  # channel order of ObsPreprocessor
        with torch.no_grad():
            if pre.frame_delta:  # folded back into raw-frame weights: the graph takes the frames as the env gives them
                self.trunk.conv1.weight.copy_(delta_to_raw_conv1(self.trunk.conv1.weight, pre.keys, k,
                                                                  float(pre.frame_delta_gain)))
            self.trunk.conv1.weight.mul_(torch.tensor(scale, dtype=torch.float32)[None, :, None, None])
        self.max_range_m = 1.0 / float(pre.depth_scale)
        self.register_buffer("action_low", model.action_low.detach().clone())
        self.register_buffer("action_high", model.action_high.detach().clone())

    def forward(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        parts, goal = [], None
        for key, x in zip(self.keys, inputs):
            x = x.to(torch.float32)
            if key == GOAL_KEY:
                goal = torch.clamp(x * self.goal_scale, -1.0, 1.0)  # distance / its clip, as in training
                continue
            if key == "depth":
                x = torch.clamp(x, 0.0, self.max_range_m)  # beyond the range reads as the range, as in training
            parts.append(x.permute(0, 3, 1, 2))
        x = torch.cat(parts, dim=1) if len(parts) > 1 else parts[0]
        mean = self.mean_head(self.trunk(x, goal))
        return mean, torch.maximum(torch.minimum(mean, self.action_high), self.action_low)


@dataclass(frozen=True)
class ExportReport:
    """What :func:`export_policy_onnx` wrote and how closely onnxruntime reproduces PyTorch."""

    path: Path
    """The .onnx file written."""
    max_abs_diff: float
    """Largest |onnxruntime - PyTorch| over both outputs and all parity inputs."""
    parity_samples: int
    """Observations the parity check ran."""
    metadata: dict[str, str] = field(default_factory=dict)
    """The metadata_props written (raw strings, JSON values)."""


# --------------------------------------------------------------------------- export

def export_onnx(checkpoint_or_run: str | Path | LoadedPolicy, out_path: str | Path, opset: int = 17) -> Path:
    """Export a checkpoint file, run folder (its newest checkpoint) or loaded policy to ``out_path`` (.onnx).

    Raises CheckpointError (a ValueError) for a missing/corrupt checkpoint, ValueError for a bad
    ``out_path`` or a failed parity check; no file (partial or temp) is left behind on error.
    """
    return export_policy_onnx(checkpoint_or_run, out_path, opset).path


def export_policy_onnx(checkpoint_or_run: str | Path | LoadedPolicy, out_path: str | Path, opset: int = 17,
                       tol: float = PARITY_TOL, rng: np.random.Generator | None = None) -> ExportReport:
    """:func:`export_onnx` returning the parity figure; ``rng`` draws the parity inputs (default seed 0)."""
    out = _check_out_path(out_path)
    if not (isinstance(opset, int) and 13 <= opset <= 21):
        raise ValueError(f"opset must be an int in [13, 21], got {opset!r}")
    if isinstance(checkpoint_or_run, LoadedPolicy):
        policy = checkpoint_or_run
    else:
        src = Path(checkpoint_or_run)
        if src.suffix == ".onnx":
            raise ValueError(f"checkpoint_or_run {src}: is already an ONNX file; give a checkpoint or run folder")
        policy = load_policy(src)  # CheckpointError naming the file for missing/corrupt/foreign input
    model_proto = _export_graph(policy, opset)
    meta = _metadata(policy)
    _set_metadata(model_proto, meta)
    data = model_proto.SerializeToString()
    diff, n = check_parity(data, policy, tol, rng if rng is not None else np.random.default_rng(0))
    # Metadata does not touch the graph, so the parity just measured holds for the bytes written.
    meta[META_PREFIX + "parity_max_abs_diff"] = json.dumps(diff)
    _set_metadata(model_proto, meta)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        runs.atomic_write_bytes(out, model_proto.SerializeToString())
    except OSError as e:
        raise ValueError(f"out_path {out}: cannot write ({type(e).__name__}: {e.strerror or e})") from e
    return ExportReport(out, diff, n, dict(meta))


def _check_out_path(out_path: str | Path) -> Path:
    out = Path(out_path)
    if out.suffix != ".onnx":
        # load_policy / the ROS node pick the loader by suffix, so anything else could never be loaded.
        raise ValueError(f"out_path {out}: must end in .onnx")
    if out.is_dir():
        raise ValueError(f"out_path {out}: is a folder")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ValueError(f"out_path {out}: {parent} is not a folder")
            break
    return out


def _network(policy) -> NetworkConfig | None:
    """The trunk config a policy was trained with (sizes images for weights-only specs)."""
    tc = getattr(policy, "train_config", None)
    return tc.network if tc is not None else None


def _export_graph(policy: LoadedPolicy, opset: int):
    import onnx

    spec = policy.spec
    space = spec.space(_network(policy))
    keys = spec.input_keys  # the image keys, then "goal" for a goal-conditioned policy
    graph = _PolicyMeanGraph(policy.model, keys).eval()
    example = tuple(torch.zeros((1,) + space.spaces[k].shape, dtype=torch.uint8 if k == "rgb" else torch.float32)
                    for k in keys)
    # Batch is dynamic; H and W are fixed when known (the ROS node reads the image size from the input
    # shape) and dynamic only for weights-only checkpoints, where just the trunk's feature cells are known.
    axes = {0: "batch"} if spec.height_px is not None else {0: "batch", 1: "height", 2: "width"}
    dynamic = {k: ({0: "batch"} if k == GOAL_KEY else axes) for k in keys} | {o: {0: "batch"} for o in OUTPUT_NAMES}
    buf = io.BytesIO()
    with warnings.catch_warnings(), torch.inference_mode(False), torch.no_grad():
        # The TorchScript exporter: torch.export's (dynamo) needs onnxscript, which is not installed.
        warnings.simplefilter("ignore")
        torch.onnx.export(graph, example, buf, input_names=list(keys), output_names=list(OUTPUT_NAMES),
                          dynamic_axes=dynamic, opset_version=opset, do_constant_folding=True, dynamo=False)
    model = onnx.load_from_string(buf.getvalue())
    model.doc_string = (f"SCAN policy mean network ({spec.describe()}), raw observations in, "
                        f"normalisation inside. {ACTION_SEMANTICS}")
    onnx.checker.check_model(model)
    return model


def _json_default(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, torch.Tensor):
        return x.tolist()
    if isinstance(x, (tuple, set)):
        return list(x)
    raise TypeError(f"{type(x).__name__} is not JSON-able")


def _metadata(policy: LoadedPolicy) -> dict[str, str]:
    spec = policy.spec
    log_std = policy.model.policy.log_std.detach().cpu().numpy().astype(np.float32)
    values: dict[str, Any] = {
        "format": ONNX_FORMAT, "format_version": ONNX_FORMAT_VERSION, "version": SCANNAV_VERSION,
        "obs_keys": list(spec.keys), "height_px": spec.height_px, "width_px": spec.width_px,
        "feature_cells": spec.cells, "max_range_m": spec.max_range_m,
        "goal_max_distance_m": spec.goal_max_distance_m if spec.has_goal else None, "inputs": list(spec.input_keys),
        # float32 → Python float is exact, and JSON writes the shortest round-tripping repr.
        "log_std": [float(v) for v in log_std],
        "action_low": [float(v) for v in policy.model.action_low],
        "action_high": [float(v) for v in policy.model.action_high],
        "action_semantics": ACTION_SEMANTICS, "outputs": list(OUTPUT_NAMES),
        "source_checkpoint": policy.source, "name": policy.name,
        "train_config": policy.train_config.to_dict() if policy.train_config is not None else None,
        "run_config": policy.run_config or {}, "counters": policy.counters or {},
    }
    if spec.frame_stack > 1:  # only then: a single-frame export's metadata stays what older scannav wrote
        values["frame_stack"] = spec.frame_stack
    if spec.frame_stride > 1:  # likewise: consecutive frames keep the metadata older scannav wrote
        values["frame_stride"] = spec.frame_stride
    try:
        return {META_PREFIX + k: json.dumps(v, default=_json_default, sort_keys=True) for k, v in values.items()}
    except (TypeError, ValueError) as e:
        raise ValueError(f"policy {policy.source}: run/train config cannot be stored as ONNX metadata ({e})") from e


def _set_metadata(model, meta: dict[str, str]) -> None:
    import onnx

    del model.metadata_props[:]
    onnx.helper.set_model_props(model, meta)


# --------------------------------------------------------------------------- parity

def parity_inputs(spec: ObsSpec, rng: np.random.Generator, batch: int = 6,
                  network: NetworkConfig | None = None) -> dict[str, np.ndarray]:
    """Raw observations for the parity check: random, plus the extremes (uint8 0 and 255; depth 0, the
    camera range and beyond it, where the graph's clamp must act) in the first rows of the batch.

    A goal (B, 4) is drawn uniform in [-1.2, 1.2] per direction entry and [-0.1, 1.5] x the clip for the
    distance, so the clamp acts there too; rows 0-2 hold the distances 0, the clip and twice it."""
    space = spec.space(network)
    obs: dict[str, np.ndarray] = {}
    for k in spec.keys:
        shape = (batch,) + space.spaces[k].shape
        if k == "rgb":
            x = rng.integers(0, 256, shape, dtype=np.uint8)
            if batch >= 3:
                x[0], x[1] = 0, 255
        else:
            rng_m = float(spec.max_range_m or 1.0)
            x = rng.uniform(-0.05 * rng_m, 1.2 * rng_m, shape).astype(np.float32)
            if batch >= 3:
                x[0], x[1], x[2] = 0.0, rng_m, 2.0 * rng_m
        obs[k] = x
    if spec.has_goal:
        d = float(spec.goal_max_distance_m or 1.0)
        g = np.empty((batch, GOAL_DIM), np.float32)
        g[:, :3] = rng.uniform(-1.2, 1.2, (batch, 3))
        g[:, 3] = rng.uniform(-0.1 * d, 1.5 * d, batch)
        if batch >= 3:
            g[0, 3], g[1, 3], g[2, 3] = 0.0, d, 2.0 * d
        obs[GOAL_KEY] = g
    return obs


def torch_mean(policy: LoadedPolicy, obs: dict[str, np.ndarray]) -> np.ndarray:
    """The PyTorch policy mean (B, 3) on raw batched observations (the parity reference)."""
    with torch.inference_mode():
        return policy.model.policy(obs_to_torch(obs, policy.spec.input_keys)).numpy()


def check_parity(onnx_model: bytes | str | Path, policy: LoadedPolicy, tol: float = PARITY_TOL,
                 rng: np.random.Generator | None = None) -> tuple[float, int]:
    """Run parity inputs (batches of 6 and 1) through onnxruntime and PyTorch → (max |diff|, samples).

    Both outputs are compared: ``action_mean`` with the PyTorch mean and ``action`` with its clip to
    [-1, 1]. Raises ValueError if the largest difference exceeds ``tol``.
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    sess = onnx_session(onnx_model, intra_op_threads=1, where="exported graph")
    worst, n = 0.0, 0
    for batch in (6, 1):  # 1 as well: the batch axis really is dynamic
        obs = parity_inputs(policy.spec, rng, batch, _network(policy))
        mean_ref = torch_mean(policy, obs)
        act_ref = np.clip(mean_ref, policy.model.action_low.numpy(), policy.model.action_high.numpy())
        mean_onnx, act_onnx = sess.run(list(OUTPUT_NAMES), {k: obs[k] for k in policy.spec.input_keys})
        for got, want, name in ((mean_onnx, mean_ref, "action_mean"), (act_onnx, act_ref, "action")):
            if got.shape != want.shape:
                raise ValueError(f"ONNX parity: output {name!r} has shape {got.shape}, PyTorch gives {want.shape}")
            d = float(np.max(np.abs(got.astype(np.float64) - want.astype(np.float64))))
            if not math.isfinite(d):
                raise ValueError(f"ONNX parity: output {name!r} is not finite")
            worst = max(worst, d)
        n += batch
    if worst > tol:
        raise ValueError(f"ONNX parity check failed for {policy.source}: max |onnxruntime - PyTorch| = "
                         f"{worst:.3g} > {tol:g}")
    return worst, n
