"""ONNX export of the policy mean network: parity with PyTorch, the ONNX loader, metadata, errors, CLI."""

from __future__ import annotations

import json
import os

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from fake_env import FlyForwardEnv, make_envs
from scannav import __version__, runs
from scannav.agent import export as E
from scannav.agent.config import NetworkConfig, PPOConfig, TrainConfig
from scannav.agent.inference import load_policy
from scannav.agent.obs_spec import describe_observation_space
from scannav.agent.onnx_policy import OnnxPolicy
from scannav.agent.trainer import Trainer
from scannav.cli import main as cli_main
from scannav.runs import CheckpointError

SIZE, RANGE_M = 16, 10.0
CFG = TrainConfig(seed=3, total_env_steps=10_000, torch_threads=1, checkpoint_every_updates=0,
                  ppo=PPOConfig(horizon_steps=8, num_minibatches=2, update_epochs=1),
                  network=NetworkConfig(conv1_channels=4, conv2_channels=8, hidden_units=32))
LOG_STD = [-0.3, -1.1, 0.25]
MODES = ("depth", "rgb", "rgbd")


def _make_checkpoint(path, obs_mode: str, describe_space: bool = True, cfg: TrainConfig = CFG):
    """A tiny-trained checkpoint written by Trainer.save_checkpoint, with the mean head rescaled so that each
    mean has zero mean and std 1.5 over random inputs: O(1), often beyond [-1, 1] (a fresh head's 0.01 gain
    would make any parity test trivially pass)."""
    envs = make_envs(2, obs_mode=obs_mode, size_px=SIZE, max_range_m=RANGE_M)
    space = envs.single_observation_space
    rc = {"observation_space": describe_observation_space(space)} if describe_space else {}
    tr = Trainer(envs, cfg, None, run_config=rc)
    tr.train(num_updates=1)
    net = tr.model.policy
    with torch.no_grad():
        sample = _inputs(space, np.random.default_rng(0), 32)
        feats = net.trunk(net.pre({k: torch.from_numpy(v) for k, v in sample.items()}))
        out = net.mean_head(feats)
        net.mean_head.weight.mul_((1.5 / out.std(0).clamp_min(1e-12))[:, None])
        net.mean_head.bias.copy_(-(feats @ net.mean_head.weight.T).mean(0))
        net.log_std.copy_(torch.tensor(LOG_STD))
    return tr.save_checkpoint(path), space


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """{mode: (checkpoint, onnx path, observation space)}."""
    root = tmp_path_factory.mktemp("export")
    out = {}
    for mode in MODES:
        ckpt, space = _make_checkpoint(root / mode / "checkpoints" / "ckpt_000001.pt", mode)
        out[mode] = (ckpt, E.export_onnx(ckpt, root / f"{mode}.onnx"), space)
    return out


def _inputs(space, rng, batch):
    """Random raw observations with the extremes in the first rows: uint8 0 / 255, depth 0 / range / 2x range."""
    obs = {}
    if "rgb" in space.spaces:
        x = rng.integers(0, 256, (batch, SIZE, SIZE, 3), dtype=np.uint8)
        x[0], x[1] = 0, 255
        obs["rgb"] = x
    if "depth" in space.spaces:
        x = rng.uniform(0.0, RANGE_M, (batch, SIZE, SIZE, 1)).astype(np.float32)
        x[0], x[1], x[2] = 0.0, RANGE_M, 2 * RANGE_M
        obs["depth"] = x
    return obs


def _mean_by_hand(policy, obs):
    """The policy mean with the normalisation written out here (RGB / 255, clip(depth / range, 0, 1), RGB
    channels first), bypassing ObsPreprocessor, so the graph's folded-in normalisation is checked independently."""
    parts = []
    if "rgb" in obs:
        parts.append(obs["rgb"].astype(np.float64) / 255.0)
    if "depth" in obs:
        parts.append(np.clip(obs["depth"].astype(np.float64) / RANGE_M, 0.0, 1.0))
    x = torch.from_numpy(np.concatenate(parts, axis=-1).transpose(0, 3, 1, 2).astype(np.float32))
    net = policy.model.policy
    with torch.no_grad():
        return net.mean_head(net.trunk(x)).numpy()


@pytest.mark.parametrize("mode", MODES)
def test_onnx_graph_matches_pytorch_on_raw_inputs(exported, mode):
    ckpt, path, space = exported[mode]
    policy = load_policy(ckpt)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [i.name for i in sess.get_inputs()] == list(policy.spec.keys)
    assert {i.name: i.type for i in sess.get_inputs()} == \
        {k: ("tensor(uint8)" if k == "rgb" else "tensor(float)") for k in policy.spec.keys}
    assert [o.name for o in sess.get_outputs()] == ["action_mean", "action"]
    rng = np.random.default_rng(11)
    beyond = 0
    for batch in (1, 3, 7):  # dynamic batch axis
        obs = {k: v[:batch] for k, v in _inputs(space, rng, max(batch, 3)).items()}
        mean, action = sess.run(None, obs)
        want = _mean_by_hand(policy, obs)
        assert mean.shape == action.shape == (batch, 3)
        np.testing.assert_allclose(mean, want, atol=1e-5, rtol=0)
        np.testing.assert_array_equal(action, np.clip(mean, -1.0, 1.0))
        beyond += int((np.abs(mean) > 1.0).sum())
    assert beyond > 0, "test weights must drive some means beyond the clip bounds"
    if "depth" in space.spaces:
        # Depth beyond the range is clamped inside the graph: row 2 (2x range) equals row 1 (the range).
        obs = _inputs(space, rng, 3)
        obs["depth"][2] = 2 * RANGE_M
        obs["depth"][1] = RANGE_M
        if "rgb" in obs:
            obs["rgb"][2] = obs["rgb"][1]
        mean, _ = sess.run(None, obs)
        np.testing.assert_array_equal(mean[1], mean[2])


@pytest.mark.parametrize("mode", MODES)
def test_onnx_policy_acts_like_the_checkpoint(exported, mode):
    ckpt, path, space = exported[mode]
    torch_pol, onnx_pol = load_policy(ckpt), E.load_onnx_policy(path)
    via_hook = load_policy(path)  # inference.load_policy routes .onnx here
    assert isinstance(via_hook, OnnxPolicy) and isinstance(onnx_pol, OnnxPolicy)
    assert onnx_pol.spec == torch_pol.spec and onnx_pol.obs_keys == torch_pol.obs_keys
    assert onnx_pol.image_hw == torch_pol.image_hw == (SIZE, SIZE)
    assert onnx_pol.name == torch_pol.name == mode  # the run folder's name
    rng = np.random.default_rng(5)
    obs = _inputs(space, rng, 6)
    for i in range(6):
        one = {k: v[i] for k, v in obs.items()}
        a_t, a_o = torch_pol.act(one), onnx_pol.act(one)
        assert a_o.shape == (3,) and a_o.dtype == np.float32
        np.testing.assert_allclose(a_o, a_t, atol=1e-5, rtol=0)
        np.testing.assert_allclose(via_hook.act(one), a_t, atol=1e-5, rtol=0)
    np.testing.assert_allclose(onnx_pol.act_batch(obs), torch_pol.act_batch(obs), atol=1e-5, rtol=0)
    # Stochastic: same Generator seed → same noise → same actions, using the log-std from the metadata.
    s_t = torch_pol.act_batch(obs, deterministic=False, rng=np.random.default_rng(9))
    s_o = onnx_pol.act_batch(obs, deterministic=False, rng=np.random.default_rng(9))
    np.testing.assert_allclose(s_o, s_t, atol=1e-5, rtol=0)
    assert not np.allclose(s_o, onnx_pol.act_batch(obs))
    with pytest.raises(ValueError, match="needs rng"):
        onnx_pol.act_batch(obs, deterministic=False)
    fn = onnx_pol.policy_fn()
    env = FlyForwardEnv(obs_mode=mode, size_px=SIZE, max_range_m=RANGE_M)
    o, _ = env.reset(seed=1)
    np.testing.assert_allclose(fn(o, {}), torch_pol.act(o), atol=1e-5, rtol=0)
    onnx_pol.check_compatible(env.observation_space)
    with pytest.raises(ValueError, match="shape"):
        onnx_pol.act({k: v[0, :8] for k, v in obs.items()})


def test_check_compatible_refuses_what_the_checkpoint_refuses(exported):
    pol = E.load_onnx_policy(exported["depth"][1])
    for bad, msg in ((FlyForwardEnv("rgbd", SIZE, RANGE_M), "keys differ"),
                     (FlyForwardEnv("depth", 32, RANGE_M), "resolution differs"),
                     (FlyForwardEnv("depth", SIZE, 20.0), "depth range")):
        with pytest.raises(CheckpointError, match=msg):
            pol.check_compatible(bad.observation_space)
    pol.check_compatible(FlyForwardEnv("rgbd", SIZE, RANGE_M).observation_space, allow_extra_keys=True)


def test_metadata_round_trips(exported):
    ckpt, path, _ = exported["rgbd"]
    data = runs.load_checkpoint(ckpt)
    # Read with onnx itself (independent of the loader) ...
    props = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    assert json.loads(props["scannav.obs_keys"]) == ["rgb", "depth"]
    # ... and through read_onnx_metadata.
    meta = E.read_onnx_metadata(path)
    assert meta["format"] == E.ONNX_FORMAT and meta["version"] == __version__
    assert (meta["height_px"], meta["width_px"], meta["max_range_m"]) == (SIZE, SIZE, RANGE_M)
    assert meta["source_checkpoint"] == str(ckpt)
    assert meta["log_std"] == [float(np.float32(v)) for v in LOG_STD]
    np.testing.assert_array_equal(np.float32(meta["log_std"]), data["model"]["policy.log_std"].numpy())
    assert meta["counters"] == data["counters"] and meta["run_config"] == data["run_config"]
    assert meta["train_config"] == data["train_config"]
    assert 0.0 <= meta["parity_max_abs_diff"] <= E.PARITY_TOL
    assert "gas, rotation, elevation" in meta["action_semantics"]
    pol = E.load_onnx_policy(path)
    assert pol.train_config == CFG and pol.counters == data["counters"]


def test_parity_check_catches_a_different_network(exported, tmp_path):
    ckpt_a, path_a, _ = exported["depth"]
    other, _ = _make_checkpoint(tmp_path / "b.pt", "depth")
    pol_b = load_policy(other)
    with torch.no_grad():
        pol_b.model.policy.mean_head.bias.add_(1e-3)  # a tiny change must be caught
    data = path_a.read_bytes()
    diff, n = E.check_parity(data, load_policy(ckpt_a))
    assert diff <= E.PARITY_TOL and n == 7
    with pytest.raises(ValueError, match="parity check failed"):
        E.check_parity(data, pol_b)


def test_weights_only_checkpoint_exports_with_dynamic_image_size(tmp_path):
    # A 16 px rgbd env with conv1 stride 2: the weights alone fix only the trunk cells (4x4).
    cfg = TrainConfig.from_dict({**CFG.to_dict(), "network": {**CFG.to_dict()["network"], "conv1_stride": 2}})
    ckpt, space = _make_checkpoint(tmp_path / "w.pt", "rgbd", describe_space=False, cfg=cfg)
    torch_pol = load_policy(ckpt)
    assert torch_pol.spec.height_px is None
    pol = E.load_onnx_policy(E.export_onnx(ckpt, tmp_path / "w.onnx"))
    assert pol.image_hw is None and pol.spec == torch_pol.spec
    obs = _inputs(space, np.random.default_rng(2), 4)  # 16x16 has the same trunk cells as the spec
    np.testing.assert_allclose(pol.act_batch(obs), torch_pol.act_batch(obs), atol=1e-5, rtol=0)


def test_ros_node_loader_runs_the_export(exported):
    from scannav.ros.policy import check_action
    from scannav.ros.policy import load_policy as ros_load

    ckpt, path, space = exported["rgbd"]
    pol = ros_load(path, image_hw=(SIZE, SIZE))
    assert isinstance(pol, OnnxPolicy)  # one loader for eval and the node
    assert pol.image_hw == (SIZE, SIZE) and pol.obs_keys == ("rgb", "depth")
    obs = {k: v[3] for k, v in _inputs(space, np.random.default_rng(4), 4).items()}
    np.testing.assert_allclose(check_action(pol.act(obs)), load_policy(ckpt).act(obs), atol=1e-5)


def _files(folder):
    return sorted(p.name for p in folder.rglob("*") if p.is_file())


def test_bad_input_gives_clear_errors_and_no_file(exported, tmp_path, monkeypatch):
    ckpt = exported["depth"][0]
    out = tmp_path / "o"
    out.mkdir()
    with pytest.raises(CheckpointError, match="no such run folder or checkpoint file"):
        E.export_onnx(tmp_path / "missing.pt", out / "a.onnx")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="junk.pt"):
        E.export_onnx(junk, out / "a.onnx")
    trunc = tmp_path / "trunc.pt"
    trunc.write_bytes(ckpt.read_bytes()[: ckpt.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="trunc.pt.*corrupt"):
        E.export_onnx(trunc, out / "a.onnx")
    with pytest.raises(ValueError, match="must end in .onnx"):
        E.export_onnx(ckpt, out / "a.pt")
    (tmp_path / "afile").write_text("x")
    with pytest.raises(ValueError, match="not a folder"):
        E.export_onnx(ckpt, tmp_path / "afile" / "a.onnx")
    with pytest.raises(ValueError, match="already an ONNX file"):
        E.export_onnx(exported["depth"][1], out / "a.onnx")

    def fail_replace(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", fail_replace)
    with pytest.raises(ValueError, match="cannot write.*No space"):
        E.export_onnx(ckpt, out / "a.onnx")
    assert _files(out) == []  # neither the file nor its temp


def test_loader_refuses_corrupt_and_foreign_onnx(tmp_path):
    with pytest.raises(CheckpointError, match="no such ONNX file"):
        E.load_onnx_policy(tmp_path / "none.onnx")
    (tmp_path / "junk.onnx").write_bytes(b"\x00garbage")
    with pytest.raises(CheckpointError, match="junk.onnx.*not a loadable ONNX model"):
        E.load_onnx_policy(tmp_path / "junk.onnx")
    x = onnx.helper.make_tensor_value_info("depth", onnx.TensorProto.FLOAT, [1, SIZE, SIZE, 1])
    y = onnx.helper.make_tensor_value_info("y", onnx.TensorProto.FLOAT, [1, SIZE, SIZE, 1])
    g = onnx.helper.make_graph([onnx.helper.make_node("Identity", ["depth"], ["y"])], "g", [x], [y])
    onnx.save(onnx.helper.make_model(g, opset_imports=[onnx.helper.make_opsetid("", 17)]), tmp_path / "f.onnx")
    with pytest.raises(CheckpointError, match="not a scannav policy export"):
        load_policy(tmp_path / "f.onnx")


def _foreign_depth_graph(path, hw=(SIZE, SIZE), metadata=None):
    """action = clip(mean(depth), -1, 1) * (1, -1, 0.5), a graph that only follows the documented contract."""
    from onnx import TensorProto, helper

    x = helper.make_tensor_value_info("depth", TensorProto.FLOAT, ["b", *hw, 1])
    y = helper.make_tensor_value_info("action", TensorProto.FLOAT, ["b", 3])
    nodes = [helper.make_node("ReduceMean", ["depth"], ["m"], axes=[1, 2, 3], keepdims=0),
             helper.make_node("Unsqueeze", ["m", "one"], ["m1"]), helper.make_node("Mul", ["m1", "k"], ["action"])]
    g = helper.make_graph(nodes, "foreign", [x], [y],
                          initializer=[helper.make_tensor("one", TensorProto.INT64, [1], [1]),
                                       helper.make_tensor("k", TensorProto.FLOAT, [1, 3], [1.0, -1.0, 0.5])])
    model = helper.make_model(g, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    if metadata:
        helper.set_model_props(model, metadata)
    onnx.save(model, str(path))
    return path


def test_foreign_graph_following_the_contract_loads_for_eval(tmp_path):
    pol = load_policy(_foreign_depth_graph(tmp_path / "foreign.onnx"))  # the eval/play loader
    assert isinstance(pol, OnnxPolicy) and pol.metadata == {} and pol.log_std is None
    assert pol.obs_keys == ("depth",) and pol.image_hw == (SIZE, SIZE) and pol.name == "foreign"
    assert pol.spec.keys == ("depth",) and pol.spec.max_range_m is None
    obs = {"depth": np.full((SIZE, SIZE, 1), 0.4, np.float32)}
    np.testing.assert_allclose(pol.act(obs), [0.4, -0.4, 0.2], rtol=1e-6)
    big = {"depth": np.full((2, SIZE, SIZE, 1), 3.0, np.float32)}
    np.testing.assert_array_equal(pol.act_batch(big), [[1.0, -1.0, 1.0]] * 2)  # clipped to [-1, 1]
    with pytest.raises(ValueError, match="deterministically only"):
        pol.act_batch(big, deterministic=False, rng=np.random.default_rng(0))
    pol.check_compatible(FlyForwardEnv("depth", SIZE, RANGE_M).observation_space)
    pol.check_compatible(FlyForwardEnv("depth", SIZE, 99.0).observation_space)  # range unknown: not checked
    with pytest.raises(CheckpointError, match="resolution differs"):
        pol.check_compatible(FlyForwardEnv("depth", 32, RANGE_M).observation_space)
    # Dynamic image size: any size runs; only the keys can be checked.
    dyn = load_policy(_foreign_depth_graph(tmp_path / "dyn.onnx", hw=("h", "w")))
    assert dyn.image_hw is None
    np.testing.assert_allclose(dyn.act({"depth": np.full((8, 12, 1), 0.5, np.float32)}), [0.5, -0.5, 0.25])
    dyn.check_compatible(FlyForwardEnv("depth", 32, RANGE_M).observation_space)
    with pytest.raises(CheckpointError, match=r"reads \['depth'\], but the env gives \['rgb'\]"):
        dyn.check_compatible(FlyForwardEnv("rgb", SIZE, RANGE_M).observation_space)


def test_scannav_metadata_is_checked_strictly(tmp_path):
    # Any scannav.* key makes it an export: a wrong format or version is refused, not served as a foreign graph.
    bad_version = {"scannav.format": json.dumps(E.ONNX_FORMAT), "scannav.format_version": "2"}
    with pytest.raises(CheckpointError, match="export format version 2"):
        E.load_onnx_policy(_foreign_depth_graph(tmp_path / "v2.onnx", metadata=bad_version))
    with pytest.raises(CheckpointError, match="not scannav.format"):
        E.load_onnx_policy(_foreign_depth_graph(tmp_path / "x.onnx", metadata={"scannav.name": '"x"'}))
    with pytest.raises(CheckpointError, match="metadata incomplete"):
        E.load_onnx_policy(_foreign_depth_graph(tmp_path / "m.onnx", metadata={
            "scannav.format": json.dumps(E.ONNX_FORMAT), "scannav.format_version": "1"}))
    with pytest.raises(CheckpointError, match="not a scannav policy export"):
        E.read_onnx_metadata(_foreign_depth_graph(tmp_path / "f.onnx"))


def test_cli_export(exported, tmp_path, monkeypatch, capsys):
    ckpt = exported["depth"][0]
    out = tmp_path / "cli" / "p.onnx"
    assert cli_main(["export", str(ckpt), "--format", "onnx", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert str(out) in text and "parity: max |onnxruntime - pytorch|" in text
    np.testing.assert_allclose(E.load_onnx_policy(out).act({"depth": np.ones((SIZE, SIZE, 1), np.float32)}),
                               load_policy(ckpt).act({"depth": np.ones((SIZE, SIZE, 1), np.float32)}), atol=1e-5)
    # Defaults: a run folder → out/export/<run>.onnx (relative to the cwd); a file → next to it.
    monkeypatch.chdir(tmp_path)
    run_dir = ckpt.parent.parent
    assert cli_main(["export", str(run_dir)]) == 0
    assert (tmp_path / "out" / "export" / f"{run_dir.name}.onnx").is_file()
    assert cli_main(["export", str(ckpt)]) == 0
    assert ckpt.with_suffix(".onnx").is_file()
    capsys.readouterr()
    # Bad input exits 2 with a message, and writes nothing.
    assert cli_main(["export", str(tmp_path / "nope"), "--out", str(tmp_path / "bad.onnx")]) == 2
    assert "no such run or checkpoint" in capsys.readouterr().err
    assert not (tmp_path / "bad.onnx").exists()
    with pytest.raises(SystemExit) as e:
        cli_main(["export", str(ckpt), "--format", "tflite"])
    assert e.value.code == 2
    with pytest.raises(SystemExit) as e:
        cli_main(["export", "--help"])
    assert e.value.code == 0
    help_text = capsys.readouterr().out
    for opt in ("CKPT_OR_RUN", "--format", "--out", "--opset", "--runs-dir"):
        assert opt in help_text
