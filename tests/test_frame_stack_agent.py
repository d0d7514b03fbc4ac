"""Frame-stacking policies: networks, the spec and its check, warm start, ONNX export and the CLI.

Independent truth: a warm-started k-frame network must act exactly as its single-frame source on
observations whose newest frame is the source's observation (whatever the older frames hold); the
ONNX graph must match PyTorch on raw stacked inputs; a policy must refuse an env stacking another
number of frames; ``scannav train --frame-stack 2`` must give a run that resumes, exports and flies.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from scannav import runs
from scannav.agent import export as E
from scannav.agent.config import NetworkConfig
from scannav.agent.inference import _spec_from_run_config, _spec_from_weights, load_policy, random_init_policy
from scannav.agent.networks import ActorCritic, ObsPreprocessor, gaussian_log_prob, obs_to_torch
from scannav.agent.obs_spec import describe_observation_space, spec_from_space
from scannav.agent.warm_start import warm_start_state
from scannav.cli import main as cli_main
from scannav.env.config import EnvConfig
from scannav.env.scan_env import ScanNavEnv, make_spaces
from scannav.runs import CheckpointError

SMALL = NetworkConfig(conv1_channels=4, conv2_channels=8, hidden_units=32)


def _space(k: int, obs_mode: str = "rgbd"):
    return make_spaces(EnvConfig(obs_mode=obs_mode, frame_stack=k))


def _model(k: int, obs_mode: str = "rgbd", seed: int = 0, net: NetworkConfig = SMALL) -> ActorCritic:
    torch.manual_seed(seed)
    return ActorCritic(*_space(k, obs_mode), net)


def _obs(space, n: int = 5, seed: int = 1) -> dict:
    space.seed(seed)
    batch = [space.sample() for _ in range(n)]
    return {k: np.stack([b[k] for b in batch]) for k in space.spaces}


@pytest.mark.parametrize("obs_mode,k,channels", [("rgbd", 2, 8), ("depth", 3, 3), ("rgb", 2, 6), ("rgbd", 1, 4)])
def test_network_reads_every_stacked_channel_forward_and_backward(obs_mode, k, channels):
    model = _model(k, obs_mode)
    assert model.policy.pre.in_channels == channels and model.policy.pre.frame_stack == k
    assert tuple(model.policy.trunk.conv1.weight.shape) == (4, channels, 5, 5)
    obs = obs_to_torch(_obs(_space(k, obs_mode)[0]), model.obs_keys)
    action, logp, mean, value = model.act(obs, noise=torch.zeros(5, 3))
    assert mean.shape == (5, 3) and value.shape == (5,)
    loss = model.policy(obs).pow(2).sum() + model.value(obs).pow(2).sum()
    loss.backward()
    g = model.policy.trunk.conv1.weight.grad
    assert torch.isfinite(g).all()
    # rgb channels first, then depth, each newest frame first: the oldest depth frame is the last channel.
    assert float(g[:, channels - 1].abs().sum()) > 0


def test_preprocessor_refuses_partial_frames_and_mismatched_stacks():
    from gymnasium import spaces

    rgb = lambda c: spaces.Box(0, 255, (16, 16, c), np.uint8)  # noqa: E731
    depth = lambda c: spaces.Box(0.0, 10.0, (16, 16, c), np.float32)  # noqa: E731
    with pytest.raises(ValueError, match="different numbers of frames"):
        ObsPreprocessor(spaces.Dict({"rgb": rgb(6), "depth": depth(3)}))
    with pytest.raises(ValueError, match="3 channel"):
        ObsPreprocessor(spaces.Dict({"rgb": rgb(4)}))


def test_k1_networks_keep_their_parameters():
    """frame_stack = 1: the paper's networks, same names and shapes (checkpoints of older runs load)."""
    m = _model(1, net=NetworkConfig())
    shapes = {k: tuple(v.shape) for k, v in m.state_dict().items()}
    c1 = NetworkConfig().conv1_channels
    assert shapes["policy.trunk.conv1.weight"] == (c1, 4, 5, 5) and "policy.pre.goal_scale" not in shapes
    assert len(shapes) == len(_model(2, net=NetworkConfig()).state_dict())


@pytest.mark.parametrize("obs_mode,k", [("rgbd", 2), ("depth", 3), ("rgb", 4)])
def test_warm_start_from_one_frame_acts_as_the_source_on_its_newest_frame(obs_mode, k):
    src, dst = _model(1, obs_mode, seed=0), _model(k, obs_mode, seed=1)
    state, report = warm_start_state(dst.state_dict(), src.state_dict())
    assert sorted(report["stacked"]) == ["policy.trunk.conv1.weight", "value.trunk.conv1.weight"]
    dst.load_state_dict(state)
    one = _obs(_space(1, obs_mode)[0], n=6, seed=2)
    stacked = _obs(_space(k, obs_mode)[0], n=6, seed=3)  # older frames: random, unrelated to the newest
    for key, x in one.items():
        stacked[key][..., :x.shape[-1]] = x  # slot 0 = the source's observation
    with torch.no_grad():
        a_s, lp_s, m_s, v_s = src.act(obs_to_torch(one, src.obs_keys), noise=torch.ones(6, 3) * 0.3)
        a_d, lp_d, m_d, v_d = dst.act(obs_to_torch(stacked, dst.obs_keys), noise=torch.ones(6, 3) * 0.3)
    for x, y in ((a_s, a_d), (lp_s, lp_d), (m_s, m_d), (v_s, v_d)):
        torch.testing.assert_close(x, y, rtol=1e-5, atol=1e-5)
    with torch.no_grad():  # not vacuous: the source acts differently on another newest frame
        other = {key: np.roll(x, 1, axis=0) for key, x in one.items()}
        assert float((src.act(obs_to_torch(other, src.obs_keys))[3] - v_s).abs().max()) > 1e-4
    torch.testing.assert_close(lp_d, gaussian_log_prob(a_d, m_d, dst.policy.log_std.expand_as(m_d)))


def test_warm_start_refuses_a_stack_into_one_frame():
    with pytest.raises(ValueError, match="conv1.weight"):
        warm_start_state(_model(1).state_dict(), _model(2).state_dict(), "x.pt")


def test_spec_records_the_stack_and_the_check_refuses_another_one():
    s1, s2 = _space(1)[0], _space(2)[0]
    d1, d2 = describe_observation_space(s1), describe_observation_space(s2)
    assert "frame_stack" not in d1 and d2["frame_stack"] == 2  # a single-frame description is unchanged
    assert _spec_from_run_config({"observation_space": d2}).frame_stack == 2
    assert _spec_from_run_config({"observation_space": d1}).frame_stack == 1
    env_block = {"obs_mode": "rgbd", "frame_stack": 3, "world": {"camera": {"width_px": 64, "height_px": 64}}}
    assert _spec_from_run_config({"env": env_block}).frame_stack == 3
    assert spec_from_space(s2).space() == s2
    p1, p2 = random_init_policy(s1, seed=0), random_init_policy(s2, seed=0)
    p2.check_compatible(s2)
    with pytest.raises(CheckpointError, match="2 stacked frame"):
        p2.check_compatible(s1)
    with pytest.raises(CheckpointError, match="1 stacked frame.*frame_stack=1"):
        p1.check_compatible(s2)
    assert "x 2 frames" in p2.spec.describe()
    weights = _spec_from_weights(p2.model.state_dict(), "w.pt")
    assert (weights.keys, weights.frame_stack) == (("rgb", "depth"), 2)


@pytest.fixture(scope="module")
def exported_k2(tmp_path_factory):
    """An untrained k=2 RGB-D policy whose mean head is scaled up to O(1) means, exported to ONNX."""
    space = _space(2)[0]
    pol = random_init_policy(space, seed=4)
    with torch.no_grad():
        pol.model.policy.mean_head.weight.mul_(300.0)
    path = tmp_path_factory.mktemp("fs") / "k2.onnx"
    report = E.export_policy_onnx(pol, path)
    return pol, path, report, space


def test_onnx_export_of_a_stack_matches_pytorch_and_loads(exported_k2):
    pol, path, report, space = exported_k2
    assert report.max_abs_diff <= E.PARITY_TOL and report.metadata["scannav.frame_stack"] == "2"
    onx = load_policy(path)
    assert onx.frame_stack == 2 and onx.spec.frame_stack == 2 and onx.spec == pol.spec
    onx.check_compatible(space)
    with pytest.raises(CheckpointError, match="stacked frame"):
        onx.check_compatible(_space(1)[0])
    obs = _obs(space, n=4, seed=7)
    want = torch.clamp(pol.model.policy(obs_to_torch(obs, pol.spec.input_keys)), -1, 1).detach().numpy()
    assert np.abs(want).max() > 0.05  # the rescaled head: a parity bound that means something
    np.testing.assert_allclose(onx.act_batch(obs), want, rtol=1e-4, atol=1e-4)
    # The older frame matters to the graph as to the network (all 8 channels carry their scale).
    changed = {k: v.copy() for k, v in obs.items()}
    changed["depth"][..., 1] = 0.5
    changed["rgb"][..., 3:6] = 0
    want2 = torch.clamp(pol.model.policy(obs_to_torch(changed, pol.spec.input_keys)), -1, 1).detach().numpy()
    np.testing.assert_allclose(onx.act_batch(changed), want2, rtol=1e-4, atol=1e-4)
    env = ScanNavEnv("tiny", config=EnvConfig(frame_stack=2))
    o, _ = env.reset(seed=0)
    np.testing.assert_allclose(onx.act(o), pol.act(o), rtol=1e-4, atol=1e-4)
    with pytest.raises(ValueError, match=r"\(64, 64, 6\)"):
        onx.act({"rgb": o["rgb"][..., :3], "depth": o["depth"]})


def test_cli_train_frame_stack_resume_export_and_eval(tmp_path, capsys):
    rd = str(tmp_path / "runs")
    args = ["train", "--course", "tiny", "--obs", "rgbd", "--envs", "2", "--horizon", "8", "--threads", "1",
            "--no-progress", "--total-steps", "16", "--name", "fs", "--runs-dir", rd, "--frame-stack", "2"]
    assert cli_main(args) == 0, capsys.readouterr().err
    run = tmp_path / "runs" / "fs"
    assert runs.read_run_config(run)["env"]["frame_stack"] == 2
    data = runs.load_checkpoint(runs.latest_checkpoint(run))
    assert tuple(data["model"]["policy.trunk.conv1.weight"].shape[:2]) == (NetworkConfig().conv1_channels, 8)
    pol = load_policy(run)
    assert pol.spec.frame_stack == 2
    pol.check_compatible(_space(2)[0])
    out = tmp_path / "fs.onnx"
    assert cli_main(["export", str(run), "--out", str(out)]) == 0
    assert load_policy(out).spec.frame_stack == 2
    assert cli_main(["eval", str(out), "--episodes", "1", "--max-steps", "4", "--out", str(tmp_path / "ev")]) == 0
    assert (tmp_path / "ev" / "results.md").is_file()
    assert cli_main(["train", "--resume", "--total-steps", "32", "--name", "fs", "--runs-dir", rd,
                     "--no-progress"]) == 0
    assert runs.load_checkpoint(runs.latest_checkpoint(run))["counters"]["global_step"] == 32
    capsys.readouterr()
    assert cli_main(["train", "--resume", "--frame-stack", "3", "--name", "fs", "--runs-dir", rd]) == 2
    assert "--frame-stack, --frame-stride, --frame-delta and --frame-delta-gain belong to a fresh" in \
        capsys.readouterr().err
    assert cli_main(["train", "--course", "tiny", "--frame-stack", "5", "--name", "x", "--runs-dir", rd]) == 2
    assert "frame_stack" in capsys.readouterr().err
    # --init-from: a one-frame run's networks start a two-frame run (conv1 widened with zero older frames).
    assert cli_main(["train", "--course", "tiny", "--envs", "2", "--horizon", "8", "--threads", "1", "--no-progress",
                     "--total-steps", "16", "--name", "one", "--runs-dir", rd]) == 0
    src = runs.latest_checkpoint(tmp_path / "runs" / "one")
    assert cli_main([*args[:-6], "--name", "two", "--runs-dir", rd, "--frame-stack", "2",
                     "--init-from", str(src)]) == 0, capsys.readouterr().err
    w_src = runs.load_checkpoint(src)["model"]["policy.trunk.conv1.weight"]
    w_two = runs.load_checkpoint(runs.latest_checkpoint(tmp_path / "runs" / "two"))["model"][
        "policy.trunk.conv1.weight"]
    fresh = float(data["model"]["policy.trunk.conv1.weight"].abs().max())  # a fresh init's scale
    # One PPO update (lr 3e-4) later: the current frame's weights are still the source's, the older frames' ~0.
    current, older = torch.cat([w_two[:, 0:3], w_two[:, 6:7]], 1), torch.cat([w_two[:, 3:6], w_two[:, 7:8]], 1)
    assert float((current - w_src).abs().max()) < 0.1 * fresh
    assert float(older.abs().max()) < 0.1 * fresh
