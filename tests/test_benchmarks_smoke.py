"""Smoke test of benchmarks/train_throughput.py at a tiny size (not a timing test).

It runs the whole benchmark (scannav Trainer, SB3 PPO with scannav's network, NN ceiling) on the
"tiny" course with N=2 envs and T=4 steps, and checks the JSON line: the keys exist, the rates are
positive, the derived ratios are the quotients of the rates, each method took exactly the N·T·updates
env steps it was asked for, and SB3 trains exactly as many parameters as scannav (same architecture).
The SB3 features extractor is also checked to compute exactly scannav's ObsPreprocessor + ConvTrunk
on SB3's channels-first, 0..255-float view of the same observation.
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from gymnasium import spaces

pytest.importorskip("stable_baselines3")

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "train_throughput.py"


@pytest.fixture(scope="module")
def tt():
    spec = importlib.util.spec_from_file_location("train_throughput", BENCH)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["train_throughput"] = mod  # dataclasses need the module registered
    spec.loader.exec_module(mod)
    yield mod
    sys.modules.pop("train_throughput", None)


N, T, UPDATES = 2, 4, 1


def test_train_throughput_json(tt, capsys):
    res = tt.main(["--course", "tiny", "--envs", str(N), "--horizon", str(T), "--epochs", "1",
                   "--minibatches", "2", "--updates", str(UPDATES), "--threads", "1"])
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) > 1, "human-readable lines must come before the JSON line"
    out = json.loads(lines[-1])
    assert out == json.loads(json.dumps(res))
    for key in ("scannav_steps_per_s", "sb3_steps_per_s", "nn_ceiling_steps_per_s", "ratio_vs_sb3",
                "fraction_of_ceiling", "nn_ceiling_with_act_steps_per_s", "scannav_steps_per_cpu_s",
                "sb3_steps_per_cpu_s"):
        assert isinstance(out[key], float) and np.isfinite(out[key]) and out[key] > 0, key
    assert out["ratio_vs_sb3"] == pytest.approx(out["scannav_steps_per_s"] / out["sb3_steps_per_s"])
    assert out["fraction_of_ceiling"] == pytest.approx(out["scannav_steps_per_s"] / out["nn_ceiling_steps_per_s"])
    # Charging the rollout's act calls can only lower the ceiling.
    assert out["nn_ceiling_with_act_steps_per_s"] < out["nn_ceiling_steps_per_s"]
    st = out["settings"]
    assert (st["num_envs"], st["horizon_steps"], st["update_epochs"], st["num_minibatches"]) == (N, T, 1, 2)
    assert st["minibatch_size"] == N * T // 2 and st["torch_threads"] == 1 and st["image_px"] == [64, 64]
    for name in ("scannav_detail", "sb3_detail", "nn_ceiling_detail"):
        d = out[name]
        assert d["env_steps"] == N * T * UPDATES, name
        assert d["wall_s"] > 0 and d["process_cpu_s"] > 0, name
        assert d["steps_per_s"] == pytest.approx(d["env_steps"] / d["wall_s"]), name
    sc = out["scannav_detail"]
    # The parts of the rollout are measured inside it; "other" is what is left and cannot exceed it.
    assert 0 < sc["env_step_s"] < sc["rollout_s"] and 0 < sc["policy_act_s"] < sc["rollout_s"]
    assert sc["rollout_s"] + sc["ppo_update_s"] <= sc["wall_s"] * 1.001
    assert out["scannav_num_params"] == out["sb3_num_params"] > 0
    assert "KL" in out["sb3_notes"]
    m = out["machine"]
    assert m["cpu_count"] >= 1 and m["loadavg_1min_before"] >= 0


def test_sb3_extractor_is_scannav_trunk(tt):
    from scannav.agent.config import NetworkConfig
    from scannav.agent.networks import PolicyNet

    size, range_m = 64, 10.0
    hwc = spaces.Dict({"rgb": spaces.Box(0, 255, (size, size, 3), np.uint8),
                       "depth": spaces.Box(0.0, range_m, (size, size, 1), np.float32)})
    # What SB3's VecTransposeImage makes of it: uint8 rgb channels-first, depth untouched.
    chw = spaces.Dict({"rgb": spaces.Box(0, 255, (3, size, size), np.uint8), "depth": hwc["depth"]})
    torch.manual_seed(0)
    ref = PolicyNet(hwc, 3, NetworkConfig())
    ext = tt.make_sb3_extractor_class()(chw)
    assert ext.features_dim == NetworkConfig().hidden_units
    ext.trunk.load_state_dict(ref.trunk.state_dict())  # same module structure, so the weights fit exactly
    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 256, (5, size, size, 3), dtype=np.uint8)
    depth = rng.uniform(0.0, 1.2 * range_m, (5, size, size, 1)).astype(np.float32)  # some beyond range: clamped
    want = ref.trunk(ref.pre({"rgb": torch.from_numpy(rgb), "depth": torch.from_numpy(depth)}))
    got = ext({"rgb": torch.from_numpy(rgb.transpose(0, 3, 1, 2).astype(np.float32)),
               "depth": torch.from_numpy(depth)})
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)
    # A channel mix-up would be caught: feeding rgb with swapped H/W gives different features.
    bad = ext({"rgb": torch.from_numpy(rgb.transpose(0, 3, 2, 1).astype(np.float32)),
               "depth": torch.from_numpy(depth)})
    assert not torch.allclose(bad, want, atol=1e-4)


def test_settings_reject_bad_sizes(tt):
    with pytest.raises(ValueError, match="num_minibatches"):
        tt.BenchSettings(num_envs=3, horizon_steps=5, num_minibatches=4)
    with pytest.raises(ValueError, match="num_envs"):
        tt.BenchSettings(num_envs=0)
