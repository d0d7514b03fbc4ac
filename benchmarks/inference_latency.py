"""Inference latency: milliseconds per waypoint (one action) at batch 1 on one CPU thread (paper §5).

The paper reports ~40 ms per waypoint (Python + TensorFlow, i9 CPU + 1080Ti);
the target here is <= 0.3 ms. Measured on a randomly initialised SCAN policy
(latency does not depend on the weights) for a 64x64 RGB-D observation, the
observation normalisation included:

* ``torch``: eager PyTorch, ``torch.inference_mode``, ``torch.set_num_threads(1)``,
  the policy mean network on tensors made with ``torch.from_numpy`` (no copy);
  variants: channels-last weights, oneDNN (mkldnn) off;
* ``onnx``: the same network exported by :func:`scannav.agent.export.export_onnx`
  to a temp folder (normalisation folded into the first convolution), in the
  session :func:`scannav.agent.onnx_policy.load_onnx_policy` makes (one
  intra-op thread, sequential, all graph optimisations), called through the
  public ``InferenceSession.run``;
* ``*_act``: the full ``LoadedPolicy.act`` / ``OnnxPolicy.act`` (shape checks, numpy
  in and out, clipping), what ``scannav eval`` and the ROS node call per frame.

Each method is called in interleaved rounds (so background load on the shared
machine hits all methods alike) after a warm-up; the median and 90th percentile
of the single-call times are reported. The last line printed is one JSON object.

    python benchmarks/inference_latency.py [--quick] [--size 64] [--obs rgbd]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import tempfile
import time
import warnings
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from gymnasium import spaces  # noqa: E402

from scannav.benchinfo import cpu_model  # noqa: E402
from scannav.agent.config import NetworkConfig  # noqa: E402
from scannav.agent.export import export_onnx  # noqa: E402
from scannav.agent.inference import random_init_policy  # noqa: E402
from scannav.agent.networks import obs_to_torch  # noqa: E402
from scannav.agent.onnx_policy import load_onnx_policy  # noqa: E402

TARGET_MS = 0.3
PAPER_MS = 40.0


def make_space(obs: str, size_px: int, max_range_m: float = 10.0) -> spaces.Dict:
    """The env's observation space for ``obs`` in depth / rgb / rgbd at size_px x size_px."""
    sp: dict[str, spaces.Box] = {}
    if obs in ("rgb", "rgbd"):
        sp["rgb"] = spaces.Box(0, 255, (size_px, size_px, 3), np.uint8)
    if obs in ("depth", "rgbd"):
        sp["depth"] = spaces.Box(0.0, max_range_m, (size_px, size_px, 1), np.float32)
    return spaces.Dict(sp)


def time_calls(fns: dict[str, callable], calls: int, warmup: int, rounds: int) -> dict[str, np.ndarray]:
    """Single-call times (ms) of each fn, ``calls`` each, in ``rounds`` interleaved blocks after warm-up."""
    for fn in fns.values():
        for _ in range(warmup):
            fn()
    samples: dict[str, list[float]] = {k: [] for k in fns}
    per_round = max(1, calls // rounds)
    clock = time.perf_counter_ns
    for _ in range(rounds):
        for name, fn in fns.items():
            out = samples[name]
            for _ in range(per_round):
                t0 = clock()
                fn()
                out.append((clock() - t0) * 1e-6)
    return {k: np.asarray(v) for k, v in samples.items()}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer calls (finishes in well under 30 s)")
    ap.add_argument("--size", type=int, default=64, help="image side in pixels (default: 64)")
    ap.add_argument("--obs", choices=("depth", "rgb", "rgbd"), default="rgbd", help="observation (default: rgbd)")
    ap.add_argument("--calls", type=int, help="timed calls per method (default: 400 quick, 4000 full)")
    ap.add_argument("--seed", type=int, default=0, help="weight init and observation seed (default: 0)")
    args = ap.parse_args(argv)
    calls = args.calls or (400 if args.quick else 4000)
    warmup = 50 if args.quick else 300

    torch.set_num_threads(1)
    # torch.backends.mkldnn.flags() warns about TF32 on Intel GPUs on every call; irrelevant on a CPU.
    warnings.filterwarnings("ignore", message="TF32 acceleration")
    rng = np.random.default_rng(args.seed)
    space = make_space(args.obs, args.size)
    net_cfg = NetworkConfig()  # the default SCAN network (paper §3)
    policy = random_init_policy(space, seed=args.seed, network=net_cfg)
    obs1 = {}
    if "rgb" in space.spaces:
        obs1["rgb"] = rng.integers(0, 256, (args.size, args.size, 3), dtype=np.uint8)
    if "depth" in space.spaces:
        obs1["depth"] = rng.uniform(0.0, 10.0, (args.size, args.size, 1)).astype(np.float32)
    batch = {k: v[None] for k, v in obs1.items()}
    keys = policy.spec.keys
    net = policy.model.policy

    with tempfile.TemporaryDirectory() as tmp:
        path = export_onnx(policy, Path(tmp) / "policy.onnx")
        onnx_policy = load_onnx_policy(path, intra_op_threads=1)
    sess = onnx_policy.session
    feed = {k: np.ascontiguousarray(batch[k]) for k in keys}

    def torch_eager():
        with torch.inference_mode():
            return net(obs_to_torch(batch, keys))

    net_cl = random_init_policy(space, seed=args.seed, network=net_cfg).model.policy
    net_cl = net_cl.to(memory_format=torch.channels_last)

    def torch_channels_last():
        with torch.inference_mode():
            return net_cl(obs_to_torch(batch, keys))

    def torch_no_mkldnn():
        with torch.backends.mkldnn.flags(enabled=False), torch.inference_mode():
            return net(obs_to_torch(batch, keys))

    def onnx_run():
        return sess.run(["action"], feed)

    fns = {"torch": torch_eager, "torch_channels_last": torch_channels_last, "torch_no_mkldnn": torch_no_mkldnn,
           "onnx": onnx_run, "torch_act": lambda: policy.act(obs1), "onnx_act": lambda: onnx_policy.act(obs1)}
    # Same numbers from every path, so the timings compare like with like.
    ref = torch_eager().numpy()
    for name in ("torch_channels_last", "torch_no_mkldnn"):
        np.testing.assert_allclose(fns[name]().numpy(), ref, atol=1e-5, err_msg=name)
    np.testing.assert_allclose(onnx_run()[0], np.clip(ref, -1, 1), atol=1e-5, err_msg="onnx")

    t0 = time.perf_counter()
    samples = time_calls(fns, calls, warmup, rounds=10)
    wall_s = time.perf_counter() - t0
    stats = {k: {"median_ms": float(np.median(v)), "p90_ms": float(np.percentile(v, 90)),
                 "min_ms": float(np.min(v))} for k, v in samples.items()}
    for k, s in stats.items():
        print(f"{k:>20}: median {s['median_ms']:.4f} ms  p90 {s['p90_ms']:.4f} ms  min {s['min_ms']:.4f} ms")
    torch_variants = {k: stats[k] for k in ("torch", "torch_channels_last", "torch_no_mkldnn")}
    best = min(torch_variants, key=lambda k: torch_variants[k]["median_ms"])
    result = {
        "benchmark": "inference_latency", "obs": args.obs, "size_px": args.size, "batch": 1, "threads": 1,
        "torch_ms": stats["torch"]["median_ms"], "torch_p90_ms": stats["torch"]["p90_ms"],
        "onnx_ms": stats["onnx"]["median_ms"], "onnx_p90_ms": stats["onnx"]["p90_ms"],
        "torch_best_variant": best, "torch_best_ms": torch_variants[best]["median_ms"],
        "torch_act_ms": stats["torch_act"]["median_ms"], "onnx_act_ms": stats["onnx_act"]["median_ms"],
        "methods": stats, "calls_per_method": int(len(samples["torch"])), "warmup_calls": warmup,
        "target_ms": TARGET_MS, "paper_ms": PAPER_MS,
        "meets_target": {"torch": stats["torch"]["median_ms"] <= TARGET_MS,
                         "onnx": stats["onnx"]["median_ms"] <= TARGET_MS},
        "cpu": cpu_model(), "cpu_count": os.cpu_count(), "loadavg_1min": os.getloadavg()[0],
        "torch_version": torch.__version__, "onnxruntime_version": __import__("onnxruntime").__version__,
        "mkldnn_available": torch.backends.mkldnn.is_available(), "quick": bool(args.quick),
        "network": dataclasses.asdict(net_cfg),
        "wall_s": wall_s,
    }
    print(json.dumps(result, sort_keys=True))
    return result


if __name__ == "__main__":
    main()
