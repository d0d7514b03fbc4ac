"""Frame-difference networks (``NetworkConfig.frame_delta``): the same function class as raw frame stacks.

Independent truth: the first convolution is linear, so a delta network must give exactly the actions
and values of a raw-frame network whose first convolution holds the hand-converted weights
(W_0 + sum_j D_j on the newest frame, -D_j on frame j); the preprocessor's output must be the newest
frame and x_0 - x_j, computed here by hand; warm starts between the encodings and from one frame must
act as the source; the ONNX graph must take raw frames and match PyTorch; a run trained with
``--frame-delta`` must resume, export and load.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from scannav import runs
from scannav.agent import export as E
from scannav.agent.config import NetworkConfig
from scannav.agent.inference import load_policy
from scannav.agent.networks import ActorCritic, ObsPreprocessor, delta_to_raw_conv1, obs_to_torch, raw_to_delta_conv1
from scannav.agent.warm_start import warm_start_state
from scannav.cli import main as cli_main
from test_frame_stack_agent import _model as _stack_model
from test_frame_stack_agent import _obs, _space

SMALL = NetworkConfig(conv1_channels=4, conv2_channels=8, hidden_units=32)
DELTA = NetworkConfig(conv1_channels=4, conv2_channels=8, hidden_units=32, frame_delta=True)
GAIN4 = NetworkConfig(conv1_channels=4, conv2_channels=8, hidden_units=32, frame_delta=True, frame_delta_gain=4.0)


def _model(k: int, net: NetworkConfig, obs_mode: str = "rgbd", seed: int = 0) -> ActorCritic:
    return _stack_model(k, obs_mode, seed, net)


def _act(model: ActorCritic, obs: dict):
    with torch.no_grad():
        return model.act(obs_to_torch(obs, model.obs_keys), noise=torch.full((len(next(iter(obs.values()))), 3), 0.2))


@pytest.mark.parametrize("gain", [1.0, 2.5])
def test_preprocessor_gives_the_newest_frame_then_its_differences(gain):
    space = _space(3)[0]
    pre, raw = ObsPreprocessor(space, frame_delta=True, frame_delta_gain=gain), ObsPreprocessor(space)
    obs = obs_to_torch(_obs(space, n=2), ("rgb", "depth"))
    got, x = pre(obs), raw(obs)
    # Layout: rgb frames 0, 1, 2 (3 channels each), then depth frames 0, 1, 2.
    want = torch.cat([x[:, 0:3], gain * (x[:, 0:3] - x[:, 3:6]), gain * (x[:, 0:3] - x[:, 6:9]),
                      x[:, 9:10], gain * (x[:, 9:10] - x[:, 10:11]), gain * (x[:, 9:10] - x[:, 11:12])], 1)
    torch.testing.assert_close(got, want)
    assert float(dict(pre.named_buffers())["frame_delta_gain"]) == gain
    assert "frame_delta_gain" not in dict(raw.named_buffers())


def test_frame_delta_needs_a_stack_and_a_positive_gain():
    with pytest.raises(ValueError, match="frame_delta needs a frame stack"):
        _model(1, DELTA)
    for bad in (0.0, -1.0, float("nan"), float("inf"), True):
        with pytest.raises(ValueError, match="frame_delta_gain must be a finite number > 0"):
            NetworkConfig(frame_delta=True, frame_delta_gain=bad)
    with pytest.raises(ValueError, match="needs frame_delta = True"):
        NetworkConfig(frame_delta_gain=2.0)


@pytest.mark.parametrize("gain", [1.0, 4.0])
def test_conversions_invert_each_other_and_match_the_hand_conversion(gain):
    w = torch.randn(4, 8, 5, 5)
    r = delta_to_raw_conv1(w, ("rgb", "depth"), 2, gain)
    torch.testing.assert_close(r[:, 0:3], w[:, 0:3] + gain * w[:, 3:6])
    torch.testing.assert_close(r[:, 3:6], -gain * w[:, 3:6])
    torch.testing.assert_close(r[:, 6:7], w[:, 6:7] + gain * w[:, 7:8])
    torch.testing.assert_close(r[:, 7:8], -gain * w[:, 7:8])
    torch.testing.assert_close(raw_to_delta_conv1(r, ("rgb", "depth"), 2, gain), w)
    torch.testing.assert_close(delta_to_raw_conv1(raw_to_delta_conv1(w, ("depth",), 8, gain), ("depth",), 8, gain), w)


@pytest.mark.parametrize("obs_mode,k,net", [("rgbd", 2, DELTA), ("depth", 3, DELTA), ("rgb", 4, DELTA),
                                            ("rgbd", 2, GAIN4)])
def test_a_delta_network_acts_as_the_raw_network_with_converted_weights(obs_mode, k, net):
    delta, raw = _model(k, net, obs_mode, seed=0), _model(k, SMALL, obs_mode, seed=5)
    keys = delta.policy.pre.keys
    state = {n: v for n, v in delta.state_dict().items() if "frame_delta_gain" not in n}
    for net_name in ("policy", "value"):
        name = f"{net_name}.trunk.conv1.weight"
        state[name] = delta_to_raw_conv1(state[name], keys, k, net.frame_delta_gain)
    raw.load_state_dict(state)
    obs = _obs(_space(k, obs_mode)[0], n=6, seed=2)
    for x, y in zip(_act(delta, obs), _act(raw, obs)):
        torch.testing.assert_close(x, y, rtol=1e-4, atol=1e-5)
    # Not vacuous: the delta network's older-frame filters change its output.
    changed = {key: v.copy() for key, v in obs.items()}
    for key, v in changed.items():
        per = 3 if key == "rgb" else 1
        v[..., per:] = np.roll(v[..., per:], 1, axis=0)
    assert float((_act(delta, changed)[3] - _act(delta, obs)[3]).abs().max()) > 1e-4


@pytest.mark.parametrize("src_net,dst_net", [(SMALL, DELTA), (DELTA, SMALL), (DELTA, GAIN4), (GAIN4, SMALL)])
def test_warm_start_converts_between_encodings_exactly(src_net, dst_net):
    src, dst = _model(2, src_net, seed=0), _model(2, dst_net, seed=1)
    with torch.no_grad():  # strong older-frame filters, so that a wrong conversion shows
        src.policy.trunk.conv1.weight[:, 3:8].mul_(10.0)
    with pytest.raises(ValueError, match="frame layout"):
        warm_start_state(dst.state_dict(), src.state_dict(), "x.pt")
    state, report = warm_start_state(dst.state_dict(), src.state_dict(), "x.pt", layout=(("rgb", "depth"), 2))
    assert sorted(report["swapped"]) == ["policy.trunk.conv1.weight", "value.trunk.conv1.weight"]
    gains = ["policy.pre.frame_delta_gain", "value.pre.frame_delta_gain"]
    assert sorted(report["kept"]) == (gains if dst_net.frame_delta else [])
    assert sorted(report["dropped"]) == (gains if src_net.frame_delta and not dst_net.frame_delta else [])
    assert float(state["policy.trunk.conv1.bias"].sum()) == float(src.state_dict()["policy.trunk.conv1.bias"].sum())
    if dst_net.frame_delta:
        assert float(state["policy.pre.frame_delta_gain"]) == dst_net.frame_delta_gain
    dst.load_state_dict(state)
    obs = _obs(_space(2)[0], n=6, seed=3)
    for x, y in zip(_act(src, obs), _act(dst, obs)):
        torch.testing.assert_close(x, y, rtol=1e-4, atol=1e-5)


def test_warm_start_from_one_frame_into_deltas_acts_as_the_source():
    src, dst = _model(1, SMALL, seed=0), _model(2, DELTA, seed=1)
    state, report = warm_start_state(dst.state_dict(), src.state_dict(), layout=(("rgb", "depth"), 2))
    assert len(report["stacked"]) == 2 and len(report["kept"]) == 2
    dst.load_state_dict(state)
    one = _obs(_space(1)[0], n=4, seed=2)
    stacked = _obs(_space(2)[0], n=4, seed=3)
    for key, x in one.items():
        stacked[key][..., :x.shape[-1]] = x
    for x, y in zip(_act(src, one), _act(dst, stacked)):
        torch.testing.assert_close(x, y, rtol=1e-4, atol=1e-5)


def test_delta_weights_do_not_load_as_raw_frames():
    with pytest.raises(RuntimeError, match="frame_delta_gain"):
        _model(2, SMALL).load_state_dict(_model(2, DELTA).state_dict())


def test_onnx_export_takes_raw_frames_and_matches_pytorch(tmp_path):
    from scannav.agent.inference import LoadedPolicy
    from scannav.agent.obs_spec import spec_from_space

    space = _space(2)[0]
    model = _model(2, NetworkConfig(frame_delta=True, frame_delta_gain=3.0), seed=4)
    with torch.no_grad():
        model.policy.mean_head.weight.mul_(300.0)
        model.policy.trunk.conv1.weight[:, 3:6].mul_(20.0)  # strong motion filters: the fold must carry them
    model.eval()
    pol = LoadedPolicy(model, spec_from_space(space), source="test", name="delta")
    report = E.export_policy_onnx(pol, tmp_path / "d.onnx")
    assert report.max_abs_diff <= E.PARITY_TOL
    onx = load_policy(tmp_path / "d.onnx")
    obs = _obs(space, n=4, seed=7)
    want = torch.clamp(model.policy(obs_to_torch(obs, pol.spec.input_keys)), -1, 1).detach().numpy()
    assert np.abs(want).max() > 0.05
    np.testing.assert_allclose(onx.act_batch(obs), want, rtol=1e-4, atol=1e-4)


def test_cli_train_frame_delta_resume_export(tmp_path, capsys):
    rd = str(tmp_path / "runs")
    base = ["train", "--course", "tiny", "--envs", "2", "--horizon", "8", "--threads", "1", "--no-progress",
            "--total-steps", "16", "--runs-dir", rd]
    assert cli_main([*base, "--name", "fd", "--frame-stack", "2", "--frame-delta", "--frame-delta-gain", "5"]) == 0, \
        capsys.readouterr().err
    run = tmp_path / "runs" / "fd"
    net = runs.read_run_config(run)["train"]["network"]
    assert net["frame_delta"] is True and net["frame_delta_gain"] == 5.0
    pol = load_policy(run)
    assert pol.model.policy.pre.frame_delta and pol.spec.frame_stack == 2
    assert float(pol.model.policy.pre.frame_delta_gain) == 5.0
    out = tmp_path / "fd.onnx"
    assert cli_main(["export", str(run), "--out", str(out)]) == 0
    obs = _obs(_space(2)[0], n=3, seed=9)
    np.testing.assert_allclose(load_policy(out).act_batch(obs), pol.act_batch(obs), rtol=1e-4, atol=1e-4)
    assert cli_main(["train", "--resume", "--total-steps", "32", "--name", "fd", "--runs-dir", rd,
                     "--no-progress"]) == 0
    assert load_policy(run).model.policy.pre.frame_delta
    capsys.readouterr()
    assert cli_main(["train", "--resume", "--frame-delta", "--name", "fd", "--runs-dir", rd]) == 2
    assert "belong to a fresh run" in capsys.readouterr().err
    assert cli_main([*base, "--name", "x", "--frame-delta"]) == 2
    assert "--frame-delta needs --frame-stack" in capsys.readouterr().err
    assert cli_main([*base, "--name", "x", "--frame-stack", "2", "--frame-delta-gain", "2"]) == 2
    assert "--frame-delta-gain needs --frame-delta" in capsys.readouterr().err
    assert cli_main([*base, "--name", "x", "--frame-stack", "2", "--frame-delta", "--frame-delta-gain", "0"]) == 2
    assert "--frame-delta-gain: NetworkConfig.frame_delta_gain must be a finite number > 0" in capsys.readouterr().err
    # A single-frame run's networks start a delta run (older-frame weights zero).
    assert cli_main([*base, "--name", "one"]) == 0
    src = runs.latest_checkpoint(tmp_path / "runs" / "one")
    assert cli_main([*base, "--name", "two", "--frame-stack", "2", "--frame-delta", "--init-from", str(src)]) == 0
