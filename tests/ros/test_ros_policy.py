"""Policy loaders: ONNX files and scannav checkpoints, and the refusal of unknown files (no ROS needed)."""

from __future__ import annotations

import numpy as np
import pytest

from scannav.agent.onnx_policy import OnnxPolicy
from scannav.ros.policy import check_action, load_policy, policy_image_hw, policy_obs_keys


def write_onnx(path, h=64, w=64, rgb=True, depth=True, input_names=None, output="action", rgb_float=False):
    """A tiny graph: ``output`` = (mean(depth) / 10, mean(rgb) / 255, -0.5) -- easy to check by hand."""
    import onnx
    from onnx import TensorProto, helper

    inputs, nodes, parts = [], [], []
    names = input_names or {}
    if depth:
        dn = names.get("depth", "depth")
        inputs.append(helper.make_tensor_value_info(dn, TensorProto.FLOAT, [1, h, w, 1]))
        nodes += [helper.make_node("ReduceMean", [dn], ["dm"], keepdims=0),
                  helper.make_node("Div", ["dm", "ten"], ["a0"]), helper.make_node("Reshape", ["a0", "s1"], ["p0"])]
    else:
        nodes.append(helper.make_node("Reshape", ["zero", "s1"], ["p0"]))
    if rgb:
        rn = names.get("rgb", "rgb")
        inputs.append(helper.make_tensor_value_info(rn, TensorProto.FLOAT if rgb_float else TensorProto.UINT8,
                                                    [1, h, w, 3]))
        nodes += [helper.make_node("Cast", [rn], ["rf"], to=TensorProto.FLOAT),
                  helper.make_node("ReduceMean", ["rf"], ["rm"], keepdims=0),
                  helper.make_node("Div", ["rm", "c255"], ["a1"]), helper.make_node("Reshape", ["a1", "s1"], ["p1"])]
    else:
        nodes.append(helper.make_node("Reshape", ["zero", "s1"], ["p1"]))
    nodes.append(helper.make_node("Reshape", ["mhalf", "s1"], ["p2"]))
    nodes.append(helper.make_node("Concat", ["p0", "p1", "p2"], [output], axis=1))
    consts = [helper.make_tensor("ten", TensorProto.FLOAT, [], [10.0]),
              helper.make_tensor("c255", TensorProto.FLOAT, [], [255.0]),
              helper.make_tensor("zero", TensorProto.FLOAT, [], [0.0]),
              helper.make_tensor("mhalf", TensorProto.FLOAT, [], [-0.5]),
              helper.make_tensor("s1", TensorProto.INT64, [2], [1, 1])]
    out = helper.make_tensor_value_info(output, TensorProto.FLOAT, [1, 3])
    graph = helper.make_graph(nodes, "scripted", inputs, [out], initializer=consts)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.save(model, str(path))
    return path


def test_onnx_policy_runs_the_graph(tmp_path):
    pol = load_policy(write_onnx(tmp_path / "p.onnx"))
    assert isinstance(pol, OnnxPolicy)
    assert policy_obs_keys(pol) == ("rgb", "depth") and policy_image_hw(pol, (1, 1)) == (64, 64)
    rng = np.random.default_rng(0)
    obs = {"rgb": rng.integers(0, 256, (64, 64, 3), dtype=np.uint8),
           "depth": rng.uniform(0, 10, (64, 64, 1)).astype(np.float32)}
    a = check_action(pol.act(obs))
    np.testing.assert_allclose(a, [obs["depth"].mean() / 10, obs["rgb"].mean() / 255, -0.5], rtol=1e-5)


def test_depth_only_onnx_policy_reads_only_depth(tmp_path):
    pol = load_policy(write_onnx(tmp_path / "d.onnx", rgb=False, h=32, w=48))
    assert pol.obs_keys == ("depth",) and pol.image_hw == (32, 48)
    a = pol.act({"depth": np.full((32, 48, 1), 5.0, np.float32)})
    np.testing.assert_allclose(a, [0.5, 0.0, -0.5], rtol=1e-6)


def test_onnx_with_foreign_inputs_is_refused(tmp_path):
    p = write_onnx(tmp_path / "x.onnx", rgb=False, input_names={"depth": "image"})
    with pytest.raises(ValueError, match=r"inputs must be named from \('rgb', 'depth'\), got \['image'\]"):
        load_policy(p)


def test_foreign_graph_with_action_mean_and_float_rgb_input(tmp_path):
    # The contract: output 'action' or 'action_mean'; an rgb input typed float gets the raw 0..255 values.
    pol = load_policy(write_onnx(tmp_path / "m.onnx", output="action_mean", rgb_float=True))
    assert isinstance(pol, OnnxPolicy) and pol.metadata == {} and pol.max_range_m is None
    rng = np.random.default_rng(3)
    obs = {"rgb": rng.integers(0, 256, (64, 64, 3), dtype=np.uint8),
           "depth": rng.uniform(0, 10, (64, 64, 1)).astype(np.float32)}
    want = [obs["depth"].mean() / 10, obs["rgb"].mean() / 255, -0.5]
    np.testing.assert_allclose(pol.act(obs), want, rtol=1e-5)
    # A non-contiguous view (every other column of a wider frame) is fed as is, with the same result.
    wide = np.repeat(obs["depth"], 2, axis=1)[:, ::2]
    assert not wide.flags.c_contiguous
    np.testing.assert_allclose(pol.act({"rgb": obs["rgb"], "depth": wide}), want, rtol=1e-5)
    with pytest.raises(ValueError, match="stochastic actions need the log-std"):
        pol.act(obs, deterministic=False, rng=np.random.default_rng(0))


def test_onnx_without_an_action_output_is_refused(tmp_path):
    with pytest.raises(ValueError, match=r"outputs \['y'\] include neither 'action' nor 'action_mean'"):
        load_policy(write_onnx(tmp_path / "y.onnx", output="y"))


def test_serving_an_onnx_policy_does_not_import_torch(tmp_path):
    import subprocess
    import sys

    path = write_onnx(tmp_path / "p.onnx", rgb=False)
    code = ("import sys, numpy as np; from scannav.ros.policy import load_policy; "
            f"p = load_policy({str(path)!r}); a = p.act({{'depth': np.ones((64, 64, 1), np.float32)}}); "
            "print(a.tolist(), 'torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[-1] == "False", out.stdout


def test_unknown_missing_and_corrupt_files_are_refused(tmp_path):
    with pytest.raises(ValueError, match="no such file"):
        load_policy(tmp_path / "none.onnx")
    (tmp_path / "w.h5").write_bytes(b"\0")
    with pytest.raises(ValueError, match=r"unknown policy file type '\.h5'"):
        load_policy(tmp_path / "w.h5")
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    with pytest.raises(ValueError, match="not a loadable ONNX model"):
        load_policy(tmp_path / "junk.onnx")


def test_a_policy_that_cannot_run_is_refused_at_load_time(tmp_path):
    from scannav.ros.policy import smoke_test

    class Needs32:
        obs_keys = ("depth",)

        def act(self, obs):
            if obs["depth"].shape != (32, 32, 1):
                raise ValueError(f"bad shape {obs['depth'].shape}")
            return np.zeros(3)

    smoke_test(Needs32(), (32, 32), "needs32")
    with pytest.raises(ValueError, match=r"policy needs32: does not run on a 64x64 observation \(ValueError: bad"):
        smoke_test(Needs32(), (64, 64), "needs32")


def test_check_action_validates():
    np.testing.assert_array_equal(check_action([[2.0, -3.0, 0.5]]), [1.0, -1.0, 0.5])
    with pytest.raises(ValueError, match="shape"):
        check_action(np.zeros(2))
    with pytest.raises(ValueError, match="non-finite"):
        check_action([np.inf, 0, 0])


def _save_checkpoint(path, model, obs_space):
    from scannav import runs
    from scannav.agent.config import TrainConfig
    from scannav.agent.obs_spec import describe_observation_space

    run_config = {"observation_space": describe_observation_space(obs_space)}
    runs.save_checkpoint(path, {"train_config": TrainConfig().to_dict(), "run_config": run_config,
                                "model": model.state_dict(),
                                "optimizer": {}, "kl_beta": 1.0, "counters": {}, "rng": {}, "rollout": {},
                                "extra": {}})


def test_checkpoint_policy_is_the_action_mean(tmp_path):
    import torch
    from gymnasium import spaces

    from scannav.agent.config import NetworkConfig
    from scannav.agent.networks import ActorCritic

    torch.manual_seed(0)
    obs_space = spaces.Dict({"rgb": spaces.Box(0, 255, (64, 64, 3), np.uint8),
                             "depth": spaces.Box(0.0, 10.0, (64, 64, 1), np.float32)})
    model = ActorCritic(obs_space, spaces.Box(-1.0, 1.0, (3,), np.float32), NetworkConfig())
    with torch.no_grad():  # make the head non-trivial so a wrong input would change the output
        model.policy.mean_head.weight.mul_(100.0)
    _save_checkpoint(tmp_path / "c.pt", model, obs_space)
    pol = load_policy(tmp_path / "c.pt")
    assert pol.obs_keys == ("rgb", "depth") and pol.image_hw == (64, 64)
    rng = np.random.default_rng(1)
    obs = {"rgb": rng.integers(0, 256, (64, 64, 3), dtype=np.uint8),
           "depth": rng.uniform(0, 10, (64, 64, 1)).astype(np.float32)}
    with torch.no_grad():
        ref = model.policy({k: torch.from_numpy(v[None]) for k, v in obs.items()})[0].numpy()
    np.testing.assert_allclose(pol.act(obs), ref, rtol=1e-6)
    assert np.abs(ref).max() > 1e-3
    # The checkpoint records its 64x64 input, which wins over the node's default size.
    assert load_policy(tmp_path / "c.pt", image_hw=(32, 32)).image_hw == (64, 64)
    # A run folder serves its newest checkpoint.
    _save_checkpoint(tmp_path / "run" / "checkpoints" / "ckpt_000007.pt", model, obs_space)
    np.testing.assert_allclose(load_policy(tmp_path / "run").act(obs), ref, rtol=1e-6)
