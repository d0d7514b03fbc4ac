"""Export a trained SCAN policy to ONNX and run the export with onnxruntime (deployment, paper §5).

The paper runs its TensorFlow network at ~40 ms per waypoint (i9 + 1080Ti) and
notes that for deployment "the weights should be extracted and loaded in C/C++
code". ONNX is that hand-off: :func:`export_onnx` writes the **policy mean
network** only (the value network is not needed to fly), with the observation
normalisation inside the graph, so a consumer feeds the env's raw observations:

* inputs, named as the observation keys, batch axis dynamic:
  ``rgb`` uint8 (B, H, W, 3) and/or ``depth`` float32 (B, H, W, 1) in metres
  (z-depth, see docs/conventions.md; the graph divides by the camera range and
  clamps to [0, 1] exactly as :class:`~scannav.agent.networks.ObsPreprocessor`);
* outputs: ``action_mean`` (B, 3), the Gaussian mean (first, as the ROS node's
  ONNX contract in :mod:`scannav.ros.policy` requires), and ``action`` (B, 3),
  the mean clipped to [-1, 1] (the deterministic action the env is given).

The file's ``metadata_props`` (keys :data:`META_PREFIX` + name, values JSON)
record the observation keys, image size, depth range, the learned log-std (so
:class:`OnnxPolicy` can act stochastically), the source checkpoint, the run and
train configs, the scannav version and the measured ONNX-vs-PyTorch parity.

Every export is checked: random and extreme inputs (uint8 0/255, depth 0, the
range, beyond the range) go through PyTorch and onnxruntime and the largest
absolute difference must be <= :data:`PARITY_TOL`, else ValueError and no file.
The file is written atomically (temp file + ``os.replace``).
"""

from __future__ import annotations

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
from ..runs import CheckpointError
from .config import NetworkConfig, TrainConfig
from .inference import ACTION_DIM, LoadedPolicy, ObsSpec, load_policy, trunk_cells
from .networks import ActorCritic, obs_to_torch

META_PREFIX = "scannav."
"""Prefix of every metadata key this module writes."""
ONNX_FORMAT = "scannav-onnx-policy"
ONNX_FORMAT_VERSION = 1
PARITY_TOL = 1e-5
"""Largest allowed |onnxruntime - PyTorch| on any output element at export time."""
OUTPUT_NAMES = ("action_mean", "action")
INPUT_DTYPES = {"rgb": np.uint8, "depth": np.float32}
ACTION_SEMANTICS = ("action = (gas, rotation, elevation), each in [-1, 1] (paper §3): 'action_mean' is the "
                    "Gaussian policy mean, 'action' the mean clipped to [-1, 1] (deterministic policy); "
                    "stochastic action = clip(mean + exp(log_std) * N(0, 1), -1, 1)")


class _PolicyMeanGraph(nn.Module):
    """The traced module: raw observations (in ``keys`` order) → (mean, clipped mean)."""

    def __init__(self, model: ActorCritic, keys: tuple[str, ...]) -> None:
        super().__init__()
        self.policy = model.policy  # includes ObsPreprocessor: the normalisation is part of the graph
        self.keys = keys
        self.register_buffer("action_low", model.action_low.detach().clone())
        self.register_buffer("action_high", model.action_high.detach().clone())

    def forward(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean = self.policy(dict(zip(self.keys, inputs)))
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
    keys = spec.keys
    graph = _PolicyMeanGraph(policy.model, keys).eval()
    example = tuple(torch.zeros((1,) + space.spaces[k].shape, dtype=torch.uint8 if k == "rgb" else torch.float32)
                    for k in keys)
    # Batch is dynamic; H and W are fixed when known (the ROS node reads the image size from the input
    # shape) and dynamic only for weights-only checkpoints, where just the trunk's feature cells are known.
    axes = {0: "batch"} if spec.height_px is not None else {0: "batch", 1: "height", 2: "width"}
    dynamic = {k: axes for k in keys} | {o: {0: "batch"} for o in OUTPUT_NAMES}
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
        # float32 → Python float is exact, and JSON writes the shortest round-tripping repr.
        "log_std": [float(v) for v in log_std],
        "action_low": [float(v) for v in policy.model.action_low],
        "action_high": [float(v) for v in policy.model.action_high],
        "action_semantics": ACTION_SEMANTICS, "outputs": list(OUTPUT_NAMES),
        "source_checkpoint": policy.source, "name": policy.name,
        "train_config": policy.train_config.to_dict() if policy.train_config is not None else None,
        "run_config": policy.run_config or {}, "counters": policy.counters or {},
    }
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
    camera range and beyond it, where the graph's clamp must act) in the first rows of the batch."""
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
    return obs


def torch_mean(policy: LoadedPolicy, obs: dict[str, np.ndarray]) -> np.ndarray:
    """The PyTorch policy mean (B, 3) on raw batched observations (the parity reference)."""
    with torch.inference_mode():
        return policy.model.policy(obs_to_torch(obs, policy.spec.keys)).numpy()


def check_parity(onnx_model: bytes | str | Path, policy: LoadedPolicy, tol: float = PARITY_TOL,
                 rng: np.random.Generator | None = None) -> tuple[float, int]:
    """Run parity inputs (batches of 6 and 1) through onnxruntime and PyTorch → (max |diff|, samples).

    Both outputs are compared: ``action_mean`` with the PyTorch mean and ``action`` with its clip to
    [-1, 1]. Raises ValueError if the largest difference exceeds ``tol``.
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    sess = _session(onnx_model, intra_op_threads=1, where="exported graph")
    worst, n = 0.0, 0
    for batch in (6, 1):  # 1 as well: the batch axis really is dynamic
        obs = parity_inputs(policy.spec, rng, batch, _network(policy))
        mean_ref = torch_mean(policy, obs)
        act_ref = np.clip(mean_ref, policy.model.action_low.numpy(), policy.model.action_high.numpy())
        mean_onnx, act_onnx = sess.run(list(OUTPUT_NAMES), {k: obs[k] for k in policy.spec.keys})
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


def _session(onnx_model: bytes | str | Path, intra_op_threads: int, where: str):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    # Batch-1 inference is latency bound; one thread leaves the other core to the ray caster / detector.
    opts.intra_op_num_threads = int(intra_op_threads)
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    src = onnx_model if isinstance(onnx_model, bytes) else str(onnx_model)
    try:
        return ort.InferenceSession(src, opts, providers=["CPUExecutionProvider"])
    except Exception as e:  # onnxruntime raises its own exception types for bad files
        first = str(e).splitlines()[0] if str(e) else ""
        raise CheckpointError(f"{where}: not a loadable ONNX model ({type(e).__name__}: {first})") from e


# --------------------------------------------------------------------------- loading

def read_onnx_metadata(path: str | Path) -> dict[str, Any]:
    """The scannav metadata of an exported file, JSON-decoded, keys without the prefix."""
    return _decode_metadata(_session(path, 1, str(path)), Path(path))


def _decode_metadata(sess, path: Path) -> dict[str, Any]:
    raw = sess.get_modelmeta().custom_metadata_map
    meta: dict[str, Any] = {}
    for k, v in raw.items():
        if k.startswith(META_PREFIX):
            try:
                meta[k[len(META_PREFIX):]] = json.loads(v)
            except json.JSONDecodeError as e:
                raise CheckpointError(f"ONNX file {path}: metadata {k!r} is not JSON ({e})") from None
    if meta.get("format") != ONNX_FORMAT:
        raise CheckpointError(f"ONNX file {path}: not a scannav policy export (no {META_PREFIX}format="
                              f"{ONNX_FORMAT!r} metadata); re-export it with `scannav export`")
    if meta.get("format_version") != ONNX_FORMAT_VERSION:
        raise CheckpointError(f"ONNX file {path}: export format version {meta.get('format_version')!r}, "
                              f"this scannav reads version {ONNX_FORMAT_VERSION}")
    return meta


class OnnxPolicy:
    """An exported policy run by onnxruntime, with the interface of :class:`~scannav.agent.inference.LoadedPolicy`
    (``act``, ``act_batch``, ``check_compatible``, ``policy_fn``, ``spec``, ``name``, ``obs_keys``, ``image_hw``)."""

    def __init__(self, path: str | Path, intra_op_threads: int = 1) -> None:
        self.path = Path(path)
        if intra_op_threads < 1:
            raise ValueError(f"intra_op_threads must be >= 1, got {intra_op_threads}")
        self.session = _session(self.path, intra_op_threads, f"ONNX file {self.path}")
        self.metadata = meta = _decode_metadata(self.session, self.path)
        try:
            keys = tuple(meta["obs_keys"])
            h, w = meta["height_px"], meta["width_px"]
            rng_m = meta["max_range_m"]
            self.log_std = np.asarray(meta["log_std"], dtype=np.float32)
            self.action_low = np.asarray(meta["action_low"], dtype=np.float32)
            self.action_high = np.asarray(meta["action_high"], dtype=np.float32)
            cells = int(meta["feature_cells"]) if "feature_cells" in meta else trunk_cells(h, w)
            self.spec = ObsSpec(keys, h, w, cells, None if rng_m is None else float(rng_m))
        except (KeyError, TypeError, ValueError) as e:
            raise CheckpointError(f"ONNX file {self.path}: metadata incomplete or malformed ({e!r})") from None
        if self.log_std.shape != (ACTION_DIM,):
            raise CheckpointError(f"ONNX file {self.path}: metadata log_std has shape {self.log_std.shape}, "
                                  f"expected ({ACTION_DIM},)")
        self._check_graph()
        self.source = str(self.path)
        self.name = str(meta.get("name") or self.path.stem)
        self.run_config: dict[str, Any] = meta.get("run_config") or {}
        self.counters: dict[str, int] = meta.get("counters") or {}
        self.source_checkpoint: str | None = meta.get("source_checkpoint")
        self.train_config: TrainConfig | None = None
        if isinstance(meta.get("train_config"), dict):
            try:
                self.train_config = TrainConfig.from_dict(meta["train_config"], where=f"{self.path}: train_config")
            except ValueError:
                pass  # informational only; a config from another scannav version must not block flying

    def _check_graph(self) -> None:
        inputs = {i.name: i for i in self.session.get_inputs()}
        if set(inputs) != set(self.spec.keys):
            raise CheckpointError(f"ONNX file {self.path}: graph inputs {sorted(inputs)} do not match the "
                                  f"metadata obs_keys {list(self.spec.keys)}")
        for k, i in inputs.items():
            want_t = "tensor(uint8)" if k == "rgb" else "tensor(float)"
            want_c = 3 if k == "rgb" else 1
            shape = list(i.shape)
            if i.type != want_t or len(shape) != 4 or shape[3] != want_c or (
                    self.spec.height_px is not None and shape[1:3] != [self.spec.height_px, self.spec.width_px]):
                raise CheckpointError(f"ONNX file {self.path}: input {k!r} is {i.type} {shape}, expected "
                                      f"{want_t} (B, {self.spec.height_px}, {self.spec.width_px}, {want_c})")
        outputs = [o.name for o in self.session.get_outputs()]
        if outputs[:2] != list(OUTPUT_NAMES):
            raise CheckpointError(f"ONNX file {self.path}: outputs {outputs}, expected {list(OUTPUT_NAMES)}")

    @property
    def obs_keys(self) -> tuple[str, ...]:
        """Observation keys the graph reads."""
        return self.spec.keys

    @property
    def image_hw(self) -> tuple[int, int] | None:
        """(H, W) the policy was trained on, if known."""
        return None if self.spec.height_px is None else (self.spec.height_px, int(self.spec.width_px))

    # The observation/env checks and the single-observation wrappers are LoadedPolicy's own code (they only
    # use spec, source, name, act_batch), so an ONNX file refuses exactly what its checkpoint refuses.
    check_compatible = LoadedPolicy.check_compatible
    _check_obs = LoadedPolicy._check_obs
    act = LoadedPolicy.act
    policy_fn = LoadedPolicy.policy_fn

    def act_batch(self, obs: dict[str, np.ndarray], deterministic: bool = True,
                  rng: np.random.Generator | None = None) -> np.ndarray:
        """Actions (B, 3) in [-1, 1] for a batch of observations (B, H, W, C) per key.

        Stochastic: clip(mean + exp(log_std) * noise) with noise ``rng.standard_normal((B, 3))`` in float32,
        the same draw as LoadedPolicy, so one seed gives the same actions from the checkpoint and the export.
        """
        self._check_obs(obs, batched=True)
        feed = {}
        for k in self.spec.keys:
            x = np.asarray(obs[k])
            if k == "rgb" and x.dtype != np.uint8:  # the graph takes uint8; float 0..255 values round to it
                x = np.clip(np.rint(x), 0, 255)
            feed[k] = np.ascontiguousarray(x, dtype=INPUT_DTYPES[k])
        b = feed[self.spec.keys[0]].shape[0]
        noise = None
        if not deterministic:
            if rng is None:
                raise ValueError("act: a stochastic action (deterministic=False) needs rng, a numpy Generator")
            noise = rng.standard_normal((b, ACTION_DIM)).astype(np.float32)
        if noise is None:
            (action,) = self.session.run([OUTPUT_NAMES[1]], feed)
        else:
            (mean,) = self.session.run([OUTPUT_NAMES[0]], feed)
            action = np.clip(mean + np.exp(self.log_std) * noise, self.action_low, self.action_high)
        return np.clip(np.asarray(action, dtype=np.float32), -1.0, 1.0)


def load_onnx_policy(path: str | Path, intra_op_threads: int = 1) -> OnnxPolicy:
    """Load an exported ``.onnx`` policy (CheckpointError naming the file if missing, corrupt or foreign)."""
    p = Path(path)
    if not p.is_file():
        raise CheckpointError(f"no such ONNX file: {p}")
    return OnnxPolicy(p, intra_op_threads)
