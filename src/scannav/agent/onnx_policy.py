"""Run an ONNX policy with onnxruntime: the one loader for scannav exports and for foreign graphs.

``scannav eval``/``play`` (through :func:`scannav.agent.inference.load_policy`),
the ROS node (:func:`scannav.ros.policy.load_policy`) and the benchmarks all
load ``.onnx`` files with :func:`load_onnx_policy`. What a graph must look like
(the ONNX contract, docs/ros.md):

* inputs, named as the observation keys, batch first: ``rgb`` (B, H, W, 3)
  uint8 and/or ``depth`` (B, H, W, 1) float32 in metres, raw as the env emits
  them (the normalisation lives inside the graph). An ``rgb`` input typed
  float receives the raw 0..255 values as float32;
* optionally ``goal`` (B, 4) float32, for a goal-conditioned policy (the
  navigator, issue 17): the env's observation key ``goal``
  (:mod:`scannav.env.goal`), the unit vector (x, y, z) from the drone to its
  current target in the body frame (FLU) and the distance to it in metres,
  clipped to the distance clip the policy was trained with (its normalisation
  lives inside the graph too). A graph with this input must be fed it (the
  ROS node, eval and play do); one without it is goal-blind. No other inputs;
* a frame-stacking policy (``EnvConfig.frame_stack`` = k > 1) takes the last k
  frames per key, newest first: ``rgb`` (B, H, W, 3k), ``depth`` (B, H, W, k),
  the same k for both (an export records k as ``frame_stack``; absent = 1);
* an output named ``action`` (B, 3), the deterministic action, and/or
  ``action_mean`` (B, 3), the Gaussian mean; ``action`` is used when present.
  Actions are clipped to [-1, 1] (gas, rotation, elevation; paper §3).

A scannav export (:mod:`scannav.agent.export`) also carries ``metadata_props``
(keys :data:`META_PREFIX` + name, JSON values). When present they are checked
strictly (format version; the graph's inputs and outputs must match them) and
give the depth range, the learned log-std (stochastic actions), the action
bounds, the goal input's distance clip (``goal_max_distance_m``), the run's
name and configs. A foreign graph has none: its observation keys, its goal
input and image size come from its inputs (None when dynamic), its depth range
and goal distance clip are unknown (so not checked) and it acts
deterministically only.

Latency (batch 1 is latency bound; ``benchmarks/inference_latency.py``): one
intra-op thread, no inter-op pool and no spinning, so inference does not take
the second core from the ray caster / detector; all graph optimisations (the
NCHWc convolution kernels are the largest gain). :meth:`OnnxPolicy.act` does
only a shape/dtype check in Python and one ``session.run`` on views of the
caller's arrays (no copies).

Neither torch nor onnxruntime is imported with this module, so serving an ONNX
policy needs numpy and onnxruntime only. The observation spec and its check
come from :mod:`scannav.agent.obs_spec` (shared with the torch policies); the
trunk's feature cells (:attr:`OnnxPolicy.spec` of a graph without them,
:meth:`OnnxPolicy.check_compatible`) and the errors
(:class:`~scannav.runs.CheckpointError`, a ValueError) import torch when used.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable, Mapping, NoReturn

import numpy as np

from .config import TrainConfig
from ..env.frame_stack import FRAME_CHANNELS, check_frame_stride  # numpy only
from .obs_spec import GOAL_DIM, GOAL_KEY, OBS_KEYS, ObsSpec, check_compatible, check_goal_obs, trunk_cells

ACTION_DIM = 3
"""(gas, rotation, elevation)."""
INPUT_DTYPES = {"rgb": np.uint8, "depth": np.float32, GOAL_KEY: np.float32}
"""Input dtypes of a scannav export (a foreign graph may take ``rgb`` as float32)."""
INPUT_NAMES = OBS_KEYS + (GOAL_KEY,)
"""Every input a graph may have: the image keys, and ``goal`` for a goal-conditioned policy."""
OUTPUT_NAMES = ("action_mean", "action")
"""Outputs of a scannav export, in order; a foreign graph needs one of them."""
META_PREFIX = "scannav."
"""Prefix of every metadata key a scannav export writes."""
ONNX_FORMAT = "scannav-onnx-policy"
ONNX_FORMAT_VERSION = 1

_ORT_TYPES = {"tensor(uint8)": np.uint8, "tensor(float)": np.float32}
_CHANNELS = FRAME_CHANNELS
"""Channels of one frame per image key (a stack of k frames has k times as many)."""


def _fail(msg: str) -> NoReturn:
    # CheckpointError lives in scannav.runs, which imports torch: import it only when there is an error to raise.
    from ..runs import CheckpointError

    raise CheckpointError(msg)


def onnx_session(onnx_model: bytes | str | Path, intra_op_threads: int = 1, where: str = "ONNX model"):
    """An onnxruntime CPU session tuned for batch-1 latency (see the module doc); CheckpointError if unloadable."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = int(intra_op_threads)
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    # With more than one intra-op thread, idle workers would otherwise spin between the node's 2 Hz calls.
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    src = onnx_model if isinstance(onnx_model, bytes) else str(onnx_model)
    try:
        return ort.InferenceSession(src, opts, providers=["CPUExecutionProvider"])
    except Exception as e:  # onnxruntime raises its own exception types for bad files
        first = str(e).splitlines()[0] if str(e) else ""
        _fail(f"{where}: not a loadable ONNX model ({type(e).__name__}: {first})")


def _scannav_metadata(sess, where: str) -> dict[str, Any] | None:
    """The JSON-decoded scannav metadata (keys without the prefix), None if the graph has none (foreign)."""
    raw = sess.get_modelmeta().custom_metadata_map
    meta: dict[str, Any] = {}
    for k, v in raw.items():
        if k.startswith(META_PREFIX):
            try:
                meta[k[len(META_PREFIX):]] = json.loads(v)
            except json.JSONDecodeError as e:
                _fail(f"{where}: metadata {k!r} is not JSON ({e})")
    if not meta:
        return None
    if meta.get("format") != ONNX_FORMAT:
        _fail(f"{where}: has {META_PREFIX}* metadata but not {META_PREFIX}format={ONNX_FORMAT!r}; "
              f"re-export it with `scannav export`")
    if meta.get("format_version") != ONNX_FORMAT_VERSION:
        _fail(f"{where}: export format version {meta.get('format_version')!r}, "
              f"this scannav reads version {ONNX_FORMAT_VERSION}")
    return meta


def read_onnx_metadata(path: str | Path) -> dict[str, Any]:
    """The scannav metadata of an exported file, JSON-decoded, keys without the prefix (CheckpointError if none)."""
    where = f"ONNX file {path}"
    meta = _scannav_metadata(onnx_session(path, 1, where), where)
    if meta is None:
        _fail(f"{where}: not a scannav policy export (no {META_PREFIX}format={ONNX_FORMAT!r} metadata)")
    return meta


class OnnxPolicy:
    """A policy graph run by onnxruntime, with the interface of :class:`~scannav.agent.inference.LoadedPolicy`
    (``act``, ``act_batch``, ``check_compatible``, ``policy_fn``, ``spec``, ``name``, ``obs_keys``, ``image_hw``)
    and of the ROS node's policy protocol. See the module doc for what a graph must look like."""

    def __init__(self, path: str | Path, intra_op_threads: int = 1) -> None:
        self.path = Path(path)
        if intra_op_threads < 1:
            raise ValueError(f"intra_op_threads must be >= 1, got {intra_op_threads}")
        where = f"ONNX file {self.path}"
        self.session = onnx_session(self.path, intra_op_threads, where)
        """The onnxruntime session (the benchmark times it directly)."""
        meta = _scannav_metadata(self.session, where)
        self.metadata: dict[str, Any] = meta or {}
        """The scannav metadata, keys without the prefix (empty for a foreign graph)."""
        inputs = {i.name: i for i in self.session.get_inputs()}
        keys = tuple(k for k in OBS_KEYS if k in inputs)
        if not keys or set(inputs) - set(INPUT_NAMES):
            _fail(f"{where}: ONNX inputs must be named from {OBS_KEYS}, got {sorted(inputs)} (plus, optionally, "
                  f"'goal' (B, {GOAL_DIM}) for a goal-conditioned policy)")
        self._feed_dtypes = {k: self._input_dtype(inputs[k], where) for k in keys}
        hw = self._input_hw(inputs, keys, where)
        self.frame_stack: int = self._input_frames(inputs, keys, where)
        """Frames per image key, newest first (an export's metadata, else the graph's channels; 1 if dynamic)."""
        self.has_goal: bool = GOAL_KEY in inputs
        """The graph takes the ``goal`` input (B, 4): a goal-conditioned policy."""
        if self.has_goal:
            self._check_goal_input(inputs[GOAL_KEY], where)
            self._feed_dtypes[GOAL_KEY] = np.float32
        outputs = [o.name for o in self.session.get_outputs()]
        self._mean_output = "action_mean" if "action_mean" in outputs else None
        self._action_output = "action" if "action" in outputs else self._mean_output
        if self._action_output is None and meta is None:  # an export's outputs are checked by _check_graph
            _fail(f"{where}: not a scannav policy export, and its outputs {outputs} include neither 'action' nor "
                  f"'action_mean' (B, 3), as the ONNX contract asks (docs/ros.md)")
        self.obs_keys: tuple[str, ...] = keys
        """Observation keys the graph reads, in the env's order."""
        self.image_hw: tuple[int, int] | None = hw
        """(H, W) the graph (or the export's metadata) fixes; None if dynamic."""
        self.source = str(self.path)
        self.name = self.path.stem
        self.log_std: np.ndarray | None = None
        """Learned log-std of the action noise (exports only; None: deterministic only)."""
        self.action_low = np.full(ACTION_DIM, -1.0, np.float32)
        self.action_high = np.full(ACTION_DIM, 1.0, np.float32)
        self.max_range_m: float | None = None
        """Depth range the policy was trained with, m (None: unknown or RGB only)."""
        self.goal_max_distance_m: float | None = None
        """Distance clip of the goal the policy was trained with, m (None: no goal, or a foreign graph's: unknown)."""
        self.run_config: dict[str, Any] = {}
        self.counters: dict[str, int] = {}
        self.source_checkpoint: str | None = None
        self.train_config: TrainConfig | None = None
        self._cells: int | None = None
        self._meta_frames = 1
        self.frame_stride: int = 1
        """Actions between the stacked frames (an export's metadata ``frame_stride``; 1 where absent: a graph's
        inputs cannot show it)."""
        if meta is not None:
            self._read_metadata(meta, where)
            self._check_graph(keys, inputs, hw, outputs, where)
        self._channels = {k: _CHANNELS[k] * self.frame_stack for k in self.obs_keys}
        """Channels fed per image key: per frame x :attr:`frame_stack`."""
        # Per-call work, precomputed: (key, expected unbatched shape or None, dtype the graph takes).
        self._inputs = tuple((k, None if self.image_hw is None else (*self.image_hw, self._channels[k]),
                              np.dtype(self._feed_dtypes[k])) for k in self.obs_keys)
        if self.has_goal:
            self._inputs += ((GOAL_KEY, (GOAL_DIM,), np.dtype(np.float32)),)
        self._run_outputs = [self._action_output]
        if self._action_output == "action":
            self._clip_lo, self._clip_hi = -1.0, 1.0
        else:  # action_mean only: clip to the action bounds (and [-1, 1]) here
            self._clip_lo, self._clip_hi = np.maximum(self.action_low, -1.0), np.minimum(self.action_high, 1.0)
        # An export's 'action' is already clipped in the graph to [action_low, action_high], inside [-1, 1];
        # clipping 3 numbers again costs more (np.clip ~5-10 us) than the whole Python side of act() otherwise.
        self._clipped_in_graph = bool(meta is not None and self._action_output == "action"
                                      and self.action_low.min() >= -1.0 and self.action_high.max() <= 1.0)
        # InferenceSession.run only adds a Python check that every input is fed (act checks that) before it calls
        # the C++ session, which checks names, dtypes and shapes itself; act calls that directly (~10 us less).
        sess = getattr(self.session, "_sess", None)
        self._run = sess.run if callable(getattr(sess, "run", None)) else (
            lambda names, feed, run_options: self.session.run(names, feed, run_options))
        self._spec: ObsSpec | None = None

    # ----- loading -----------------------------------------------------------------------------
    @staticmethod
    def _input_dtype(info, where: str):
        dtype = _ORT_TYPES.get(info.type)
        if dtype is None or (info.name == "depth" and dtype is not np.float32):
            want = "uint8 or float" if info.name == "rgb" else "float"
            _fail(f"{where}: input {info.name!r} is {info.type}, expected {want}")
        return dtype

    @staticmethod
    def _check_goal_input(info, where: str) -> None:
        """A ``goal`` input must be float (B, 4) (the batch and, in a foreign graph, the 4 may be symbolic)."""
        shape = list(info.shape)
        if info.type != "tensor(float)" or len(shape) != 2 or (isinstance(shape[1], int) and shape[1] != GOAL_DIM):
            _fail(f"{where}: input 'goal' is {info.type} {shape}, expected tensor(float) (B, {GOAL_DIM}): the unit "
                  f"vector to the target in the body frame and the distance in metres")

    @property
    def input_keys(self) -> tuple[str, ...]:
        """Every input the graph is fed: :attr:`obs_keys`, then ``goal`` if :attr:`has_goal`."""
        return self.obs_keys + ((GOAL_KEY,) if self.has_goal else ())

    @staticmethod
    def _input_hw(inputs, keys: tuple[str, ...], where: str) -> tuple[int, int] | None:
        """The (H, W) the inputs fix (None if dynamic), after checking their rank and channels."""
        hws = set()
        for k in keys:
            shape = list(inputs[k].shape)
            c = _CHANNELS[k]
            if len(shape) != 4 or (isinstance(shape[3], int) and (shape[3] < c or shape[3] % c)):
                _fail(f"{where}: input {k!r} has shape {shape}, expected (B, H, W, {c}) (k stacked frames: "
                      f"(B, H, W, {c}k))")
            hws.add(tuple(shape[1:3]) if all(isinstance(s, int) for s in shape[1:3]) else None)
        if len(hws) > 1:
            _fail(f"{where}: inputs 'rgb' and 'depth' have different image sizes {sorted(map(str, hws))}")
        hw = hws.pop()
        return None if hw is None else (int(hw[0]), int(hw[1]))

    @staticmethod
    def _input_frames(inputs, keys: tuple[str, ...], where: str) -> int:
        """Frames per image key the inputs' channels give (1 where the channel axis is dynamic); the keys
        must agree. An export's metadata ``frame_stack`` is checked against this in :meth:`_check_graph`."""
        frames = {k: inputs[k].shape[3] // _CHANNELS[k] for k in keys if isinstance(inputs[k].shape[3], int)}
        if len(set(frames.values())) > 1:
            _fail(f"{where}: inputs 'rgb' and 'depth' stack different numbers of frames {frames}")
        return next(iter(frames.values()), 1)

    def _read_metadata(self, meta: dict[str, Any], where: str) -> None:
        try:
            self.obs_keys = tuple(meta["obs_keys"])
            h, w = meta["height_px"], meta["width_px"]
            self.image_hw = None if h is None else (int(h), int(w))
            rng_m = meta["max_range_m"]
            self.max_range_m = None if rng_m is None else float(rng_m)
            self.log_std = np.asarray(meta["log_std"], dtype=np.float32)
            self.action_low = np.asarray(meta["action_low"], dtype=np.float32)
            self.action_high = np.asarray(meta["action_high"], dtype=np.float32)
            self._cells = int(meta["feature_cells"]) if "feature_cells" in meta else None
            goal_m = meta.get("goal_max_distance_m")  # absent in exports older than the goal: goal-blind
            self.goal_max_distance_m = None if goal_m is None else float(goal_m)
            frames = meta.get("frame_stack", 1)  # absent in single-frame exports (and older ones)
            if isinstance(frames, bool) or not isinstance(frames, int) or frames < 1:
                raise ValueError(f"frame_stack {frames!r} is not an int >= 1")
            self._meta_frames = frames
            self.frame_stride = check_frame_stride(meta.get("frame_stride", 1), frames, "frame_stride")
        except (KeyError, TypeError, ValueError) as e:
            _fail(f"{where}: metadata incomplete or malformed ({e!r})")
        if self.log_std.shape != (ACTION_DIM,):
            _fail(f"{where}: metadata log_std has shape {self.log_std.shape}, expected ({ACTION_DIM},)")
        self.name = str(meta.get("name") or self.path.stem)
        self.run_config = meta.get("run_config") or {}
        self.counters = meta.get("counters") or {}
        self.source_checkpoint = meta.get("source_checkpoint")
        if isinstance(meta.get("train_config"), dict):
            try:
                self.train_config = TrainConfig.from_dict(meta["train_config"], where=f"{self.path}: train_config")
            except ValueError:
                pass  # informational only; a config from another scannav version must not block flying

    def _check_graph(self, keys, inputs, hw, outputs, where: str) -> None:
        """A scannav export's graph must be exactly what its metadata says."""
        if keys != self.obs_keys:
            _fail(f"{where}: graph inputs {sorted(inputs)} do not match the metadata obs_keys {list(self.obs_keys)}")
        if self.frame_stack != self._meta_frames:
            _fail(f"{where}: graph inputs carry {self.frame_stack} frame(s) per key but the metadata "
                  f"frame_stack is {self._meta_frames}")
        if self.has_goal != (self.goal_max_distance_m is not None):
            _fail(f"{where}: the graph {'has' if self.has_goal else 'has no'} 'goal' input but the metadata "
                  f"goal_max_distance_m is {self.goal_max_distance_m!r}")
        for k in keys:
            if self._feed_dtypes[k] is not INPUT_DTYPES[k] or (self.image_hw is not None and hw != self.image_hw):
                h, w = self.image_hw or (None, None)
                _fail(f"{where}: input {k!r} is {inputs[k].type} {list(inputs[k].shape)}, expected "
                      f"{'tensor(uint8)' if k == 'rgb' else 'tensor(float)'} (B, {h}, {w}, "
                      f"{_CHANNELS[k] * self.frame_stack})")
        if outputs[:2] != list(OUTPUT_NAMES):
            _fail(f"{where}: outputs {outputs}, expected {list(OUTPUT_NAMES)}")

    # ----- what it was trained on -----------------------------------------------------------------
    @property
    def spec(self) -> ObsSpec:
        """The observation the policy expects, as :class:`~scannav.agent.obs_spec.ObsSpec`.

        ``cells`` is the metadata's (or derived from the image size); 0 for a
        foreign graph of dynamic image size, which records none.
        """
        if self._spec is None:
            h, w = self.image_hw or (None, None)
            cells = self._cells if self._cells is not None else (trunk_cells(h, w) if h is not None else 0)
            self._spec = ObsSpec(self.obs_keys, h, w, cells, self.max_range_m, has_goal=self.has_goal,
                                 goal_max_distance_m=self.goal_max_distance_m, frame_stack=self.frame_stack,
                                 frame_stride=self.frame_stride)
        return self._spec

    def check_compatible(self, observation_space, allow_extra_keys: bool = False) -> None:
        """Raise CheckpointError if the env's observations are not what the policy expects.

        The checks are :func:`scannav.agent.obs_spec.check_compatible`, as for
        :meth:`~scannav.agent.inference.LoadedPolicy.check_compatible`, so an
        export refuses exactly what its checkpoint refuses. A foreign graph of
        dynamic image size records no size (nor range), so only its keys are checked.
        """
        if self.image_hw is None and not self.metadata:
            env_keys = getattr(observation_space, "spaces", {})
            have = tuple(k for k in OBS_KEYS if k in env_keys)
            if not (set(self.obs_keys) <= set(have) if allow_extra_keys else have == self.obs_keys):
                _fail(f"policy {self.source} reads {list(self.obs_keys)}, but the env gives {list(have)}")
            if self.has_goal != (GOAL_KEY in env_keys):
                _fail(f"policy {self.source} {'reads' if self.has_goal else 'takes no'} 'goal', but the env "
                      f"{'gives none (EnvConfig.goal_obs is off)' if self.has_goal else 'gives one (goal_obs on)'}")
            return
        check_compatible(self.spec, observation_space, self.source,
                         self.train_config.network if self.train_config else None, allow_extra_keys)

    # ----- acting ----------------------------------------------------------------------------------
    def _shape_error(self, k: str, obs: Mapping[str, np.ndarray], batched: bool,
                     batch: int | None = None) -> NoReturn:
        """LoadedPolicy._check_obs's messages."""
        if k == GOAL_KEY:
            check_goal_obs(obs, self.name, batched, batch)
            raise ValueError(f"observation['goal'] is not float32-convertible for policy {self.name}")
        if k not in obs or obs[k] is None:
            raise ValueError(f"observation lacks key {k!r} that policy {self.name} needs (has {sorted(obs)})")
        h, w = self.image_hw or (None, None)
        want = f"({h}, {w}, {self._channels[k]})" if h is not None else f"(H, W, {self._channels[k]})"
        raise ValueError(f"observation[{k!r}] has shape {np.shape(obs[k])}, policy {self.name} expects "
                         f"{'(B, ) + ' if batched else ''}{want}")

    def _feed(self, k: str, x: np.ndarray, dtype) -> np.ndarray:
        if x.dtype == dtype:
            return x
        if dtype == np.uint8:  # the graph takes uint8; float 0..255 values round to it
            return np.clip(np.rint(x), 0, 255).astype(np.uint8)
        return x.astype(dtype)

    def act(self, obs: Mapping[str, np.ndarray], deterministic: bool = True,
            rng: np.random.Generator | None = None) -> np.ndarray:
        """Action (3,) float32 in [-1, 1] for one observation (per key one (H, W, C) array).

        The deterministic path is the per-frame call of the ROS node and of
        evaluation, so it does the least Python work that still checks the
        input: one shape/dtype test per key, batch-1 views, one ``session.run``.
        """
        if not deterministic:
            # A missing key goes on as None, so that act_batch names it (no KeyError).
            return self.act_batch({k: None if obs.get(k) is None else np.asarray(obs[k])[None]
                                   for k, _, _ in self._inputs}, False, rng)[0]
        feed = {}
        for k, shape, dtype in self._inputs:
            x = obs.get(k)
            if not isinstance(x, np.ndarray):
                x = self._checked_array(k, obs)
            if x.shape != shape and not (shape is None and x.ndim == 3 and x.shape[2] == self._channels[k]):
                self._shape_error(k, obs, batched=False)
            feed[k] = (x if x.dtype is dtype else self._feed(k, x, dtype))[None]
        (out,) = self._run(self._run_outputs, feed, None)
        if out.shape != (1, ACTION_DIM):
            raise ValueError(f"policy {self.name}: output {self._action_output!r} has shape {out.shape}, "
                             f"expected (1, {ACTION_DIM})")
        return out[0] if self._clipped_in_graph else out[0].clip(self._clip_lo, self._clip_hi)

    def _checked_array(self, k: str, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        if k not in obs or obs[k] is None:
            self._shape_error(k, obs, batched=False)
        return np.asarray(obs[k])

    def act_batch(self, obs: Mapping[str, np.ndarray], deterministic: bool = True,
                  rng: np.random.Generator | None = None) -> np.ndarray:
        """Actions (B, 3) float32 in [-1, 1] for a batch of observations (B, H, W, C) per key.

        Stochastic (exports only): clip(mean + exp(log_std) * noise) with noise
        ``rng.standard_normal((B, 3))`` in float32, the same draw as LoadedPolicy,
        so one seed gives the same actions from the checkpoint and the export.
        """
        feed = {}
        for k, shape, dtype in self._inputs:
            if k not in obs or obs[k] is None:
                self._shape_error(k, obs, batched=True, batch=feed[self.obs_keys[0]].shape[0] if feed else None)
            x = np.asarray(obs[k])
            if k == GOAL_KEY:  # after the images, so their batch is known
                if x.shape != (feed[self.obs_keys[0]].shape[0], GOAL_DIM):
                    self._shape_error(k, obs, batched=True, batch=feed[self.obs_keys[0]].shape[0])
            elif x.ndim != 4 or x.shape[3] != self._channels[k] or (shape is not None and x.shape[1:] != shape):
                self._shape_error(k, obs, batched=True)
            feed[k] = self._feed(k, x, dtype)
        b = feed[self.obs_keys[0]].shape[0]
        if deterministic:
            (action,) = self.session.run(self._run_outputs, feed)
            lo, hi = self._clip_lo, self._clip_hi
        else:
            if rng is None:
                raise ValueError("act: a stochastic action (deterministic=False) needs rng, a numpy Generator")
            if self.log_std is None or self._mean_output is None:
                raise ValueError(f"policy {self.name}: stochastic actions need the log-std and the 'action_mean' "
                                 f"output of a scannav export; this graph acts deterministically only")
            noise = rng.standard_normal((b, ACTION_DIM)).astype(np.float32)
            (mean,) = self.session.run([self._mean_output], feed)
            action = mean + np.exp(self.log_std) * noise
            lo, hi = np.maximum(self.action_low, -1.0), np.minimum(self.action_high, 1.0)
        action = np.asarray(action, dtype=np.float32)
        if action.shape != (b, ACTION_DIM):
            raise ValueError(f"policy {self.name}: output has shape {action.shape}, expected ({b}, {ACTION_DIM})")
        return np.clip(action, lo, hi)

    def policy_fn(self, deterministic: bool = True,
                  rng: np.random.Generator | None = None) -> Callable[[dict, dict], np.ndarray]:
        """(obs, info) -> action, for :func:`scannav.eval.episodes.fly_episode`."""
        if not deterministic and rng is None:
            raise ValueError("policy_fn: deterministic=False needs rng, a numpy Generator")
        return lambda obs, info: self.act(obs, deterministic, rng)


def load_onnx_policy(path: str | Path, intra_op_threads: int = 1) -> OnnxPolicy:
    """Load an ``.onnx`` policy (CheckpointError naming the file if missing, unloadable or off-contract)."""
    p = Path(path)
    if not p.is_file():
        _fail(f"no such ONNX file: {p}")
    return OnnxPolicy(p, intra_op_threads)
