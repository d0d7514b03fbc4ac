"""Warm start (``scannav train --init-from``): a navigator's networks from a goal-blind checkpoint.

Independent truth: with the goal columns of both ``fc`` layers zeroed, the warm-started goal network must act
exactly as the source network (the image path was copied whole); tensors that do not fit are refused by name
before anything changes; the CLI run records its source and starts from its weights."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from scannav.agent.config import NetworkConfig
from scannav.agent.networks import ActorCritic, obs_to_torch
from scannav.agent.warm_start import warm_start_state
from scannav.env.config import EnvConfig
from scannav.env.scan_env import make_spaces

SMALL = NetworkConfig(conv1_channels=4, conv2_channels=8, hidden_units=32)


def _model(goal: bool, obs_mode: str = "rgbd", seed: int = 0) -> ActorCritic:
    torch.manual_seed(seed)
    obs, act = make_spaces(EnvConfig(obs_mode=obs_mode, goal_obs=goal))
    return ActorCritic(obs, act, SMALL)


def _obs(space, n: int = 5, seed: int = 1) -> dict:
    space.seed(seed)
    batch = [space.sample() for _ in range(n)]
    return {k: np.stack([b[k] for b in batch]) for k in space.spaces}


def test_goal_network_from_goal_blind_acts_as_the_source_when_its_goal_columns_are_zero():
    src, dst = _model(False, seed=0), _model(True, seed=1)
    state, report = warm_start_state(dst.state_dict(), src.state_dict())
    assert len(report["widened"]) == 2 and all(n.endswith("fc.weight") for n in report["widened"])
    assert all(n.endswith("goal_scale") for n in report["kept"])
    dst.load_state_dict(state)
    for name in report["widened"]:
        f = src.state_dict()[name].shape[1]
        np.testing.assert_array_equal(dst.state_dict()[name][:, :f], src.state_dict()[name])
        assert torch.count_nonzero(dst.state_dict()[name][:, f:]) > 0  # fresh init kept: the goal is not ignored
    obs = _obs(make_spaces(EnvConfig(goal_obs=True))[0])
    with torch.no_grad():
        for name in report["widened"]:
            f = src.state_dict()[name].shape[1]
            dict(dst.named_parameters())[name][:, f:] = 0.0
        a_src = src.act(obs_to_torch(obs, src.obs_keys), noise=torch.zeros(5, 3))
        a_dst = dst.act(obs_to_torch(obs, dst.obs_keys), noise=torch.zeros(5, 3))
    for x, y in zip(a_src, a_dst):
        torch.testing.assert_close(x, y, rtol=0, atol=1e-6)


def test_same_spaces_copy_everything_and_misfits_are_refused_by_name():
    src, dst = _model(False, seed=0), _model(False, seed=1)
    state, report = warm_start_state(dst.state_dict(), src.state_dict())
    assert not report["widened"] and not report["kept"]
    for k, v in state.items():
        np.testing.assert_array_equal(v, src.state_dict()[k])
    depth_only = _model(False, obs_mode="depth")
    with pytest.raises(ValueError, match="conv1.weight"):
        warm_start_state(depth_only.state_dict(), src.state_dict(), "x.pt")
    wide = _model(True).state_dict()
    wide.pop("policy.pre.goal_scale")  # extra fc columns that are not a goal's: refused, not narrowed
    with pytest.raises(ValueError, match="policy.trunk.fc.weight"):
        warm_start_state(src.state_dict(), wide, "x.pt")


def test_goal_blind_network_from_a_navigator_acts_as_it_would_for_a_goal_straight_ahead_at_the_clip():
    """Narrowing (a generalist from a navigator's trunks): the goal columns fold into the bias as the response to
    BLIND_GOAL, so for every image the new network's action and value equal the source's given a raw goal of
    (1, 0, 0, D), D the distance clip (normalised: (1, 0, 0, 1)); any other goal gives other actions."""
    from scannav.agent.warm_start import BLIND_GOAL
    from scannav.env.goal import goal_box_clip_m

    src, dst = _model(True, seed=0), _model(False, seed=1)
    state, report = warm_start_state(dst.state_dict(), src.state_dict())
    assert sorted(report["narrowed"]) == ["policy.trunk.fc.weight", "value.trunk.fc.weight"]
    assert sorted(report["folded"]) == ["policy.trunk.fc.bias", "value.trunk.fc.bias"]
    assert sorted(report["dropped"]) == ["policy.pre.goal_scale", "value.pre.goal_scale"]
    dst.load_state_dict(state)
    goal_space = make_spaces(EnvConfig(goal_obs=True))[0]
    clip = goal_box_clip_m(goal_space.spaces["goal"])
    assert BLIND_GOAL == (1.0, 0.0, 0.0, 1.0)
    obs = _obs(goal_space)
    ahead = {**obs, "goal": np.tile(np.array([1.0, 0.0, 0.0, clip], np.float32), (5, 1))}
    left = {**obs, "goal": np.tile(np.array([0.0, 1.0, 0.0, 2.0], np.float32), (5, 1))}
    blind = {k: v for k, v in obs.items() if k != "goal"}
    with torch.no_grad():
        a_src = src.act(obs_to_torch(ahead, src.obs_keys), noise=torch.zeros(5, 3))
        a_left = src.act(obs_to_torch(left, src.obs_keys), noise=torch.zeros(5, 3))
        a_dst = dst.act(obs_to_torch(blind, dst.obs_keys), noise=torch.zeros(5, 3))
    for x, y in zip(a_src, a_dst):  # action, log-prob, mean, value
        torch.testing.assert_close(x, y, rtol=1e-5, atol=1e-5)
    same = max((x - y).abs().max().item() for x, y in zip(a_src[2:], a_dst[2:]))
    other = max((x - y).abs().max().item() for x, y in zip(a_left[2:], a_dst[2:]))
    assert other > 100 * max(same, 1e-7), "the goal made no difference: the fold would prove nothing"


def test_cli_init_from_records_the_source_and_starts_from_its_weights(tmp_path):
    from scannav.cli import main
    from scannav.runs import list_checkpoints, load_checkpoint

    common = ["train", "--course", "tiny", "--envs", "2", "--horizon", "8", "--total-steps", "16",
              "--threads", "1", "--no-progress", "--runs-dir", str(tmp_path), "--checkpoint-every", "1"]
    assert main([*common, "--name", "blind", "--seed", "1"]) == 0  # another init than the seed-0 runs
    src = list_checkpoints(tmp_path / "blind")[-1]
    assert main([*common, "--name", "nav", "--goal-obs", "--init-from", str(src)]) == 0
    assert main([*common, "--name", "fresh", "--goal-obs"]) == 0
    assert main([*common, "--name", "nav", "--resume", "--init-from", str(src)]) == 2
    ck = load_checkpoint(list_checkpoints(tmp_path / "nav")[-1])
    assert ck["run_config"]["init_from"] == str(src)
    s = load_checkpoint(src)["model"]
    fresh = load_checkpoint(list_checkpoints(tmp_path / "fresh")[-1])["model"]
    for name in ("policy.trunk.conv1.weight", "value.trunk.conv2.weight"):
        # One PPO update (lr 3e-4) from the source moves each weight far less than a fresh init is from it.
        moved = float((ck["model"][name] - s[name]).abs().max())
        assert moved < 0.1 * float((fresh[name] - s[name]).abs().max()), (name, moved)
