"""Goal-conditioned networks (the navigator, issue 17): the paper's networks unchanged without a goal, the goal
joining both networks before their 256-unit layer, PPO on goal batches, checkpoints with and without a goal,
the check of an env against a policy, and the env config (GoalConfig) through configio."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces

from fake_env import FlyForwardEnv
from scannav.agent.config import NetworkConfig, PPOConfig, TrainConfig
from scannav.agent.inference import load_policy, random_init_policy
from scannav.agent.networks import ActorCritic, obs_to_torch
from scannav.agent.obs_spec import ObsSpec, check_compatible, describe_observation_space, spec_from_space
from scannav.agent.ppo import PPOBatch, _normalised_once, ppo_loss
from scannav.agent.rollout import make_vector_env
from scannav.agent.trainer import Trainer
from scannav.configio import config_from_dict, config_to_dict
from scannav.env.config import EnvConfig
from scannav.env.goal import GOAL_DIM, GOAL_KEY, GoalConfig, goal_space_bounds
from scannav.eval.evaluate import policy_env_config
from scannav.runs import CheckpointError

POLICIES = Path(__file__).resolve().parents[1] / "src" / "scannav" / "policies"
ACT = spaces.Box(-1.0, 1.0, (3,), np.float32)
SIZE, RANGE_M, GOAL_M = 16, 10.0, 8.0
SMALL = NetworkConfig(conv1_channels=4, conv2_channels=8, hidden_units=32)


def image_space(size: int = 64, mode: str = "rgbd", range_m: float = RANGE_M) -> dict[str, spaces.Box]:
    sp: dict[str, spaces.Box] = {}
    if mode in ("rgb", "rgbd"):
        sp["rgb"] = spaces.Box(0, 255, (size, size, 3), np.uint8)
    if mode in ("depth", "rgbd"):
        sp["depth"] = spaces.Box(0.0, range_m, (size, size, 1), np.float32)
    return sp


def goal_box(max_m: float = GOAL_M) -> spaces.Box:
    """The env's goal Box (env/goal.py: unit vector in [-1, 1], distance in [0, D])."""
    lo, hi = goal_space_bounds(max_m)
    return spaces.Box(lo, hi, (GOAL_DIM,), np.float32)


def goal_space(size: int = 64, mode: str = "rgbd", max_m: float = GOAL_M) -> spaces.Dict:
    return spaces.Dict({**image_space(size, mode), GOAL_KEY: goal_box(max_m)})


def random_obs(space: spaces.Dict, rng: np.random.Generator, batch: int) -> dict[str, np.ndarray]:
    out = {}
    for k, box in space.spaces.items():
        if k == "rgb":
            out[k] = rng.integers(0, 256, (batch, *box.shape), dtype=np.uint8)
        elif k == "depth":
            out[k] = rng.uniform(0.0, RANGE_M, (batch, *box.shape)).astype(np.float32)
        else:
            g = rng.normal(size=(batch, 3))
            d = rng.uniform(0.0, float(box.high[3]), batch)
            out[k] = np.concatenate([g / np.linalg.norm(g, axis=1, keepdims=True), d[:, None]], 1).astype(np.float32)
    return out


def seeded_model(space: spaces.Dict, cfg: NetworkConfig = NetworkConfig(), seed: int = 0) -> ActorCritic:
    torch.manual_seed(seed)
    return ActorCritic(space, ACT, cfg)


# --------------------------------------------------------------------------- the networks

def test_without_goal_the_paper_networks_are_unchanged():
    """Names, shapes and the draws from torch's RNG at init, as measured with the code before the goal existed
    (commit 4b4b46a): the next torch.rand after a seeded init, and per-parameter |w| sums (3 decimals, far
    above cross-CPU rounding of the orthogonal init's QR)."""
    m = seeded_model(spaces.Dict(image_space()))
    np.testing.assert_allclose(torch.rand(3).numpy(), [0.235065758228302, 0.09162414073944092, 0.3728829622268677],
                               rtol=0, atol=1e-7)
    sd = m.state_dict()
    assert not any("goal" in k for k in sd) and not m.has_goal and m.obs_keys == ("rgb", "depth")
    assert tuple(sd["policy.trunk.fc.weight"].shape) == (256, 2048)
    assert tuple(sd["policy.trunk.conv1.weight"].shape) == (16, 4, 5, 5)
    sums = {"policy.trunk.conv1.weight": 81.495, "policy.trunk.fc.weight": 5794.169,
            "policy.mean_head.weight": 0.382, "value.trunk.fc.weight": 5794.127,
            "value.value_head.weight": 12.606, "value.trunk.res2.conv_b.weight": 271.216}
    for k, v in sums.items():
        assert float(sd[k].double().abs().sum()) == pytest.approx(v, abs=2e-3), k
    assert len(sd) == 39


def test_goal_network_adds_only_the_goal_inputs_of_fc_and_its_scale():
    plain = seeded_model(spaces.Dict(image_space())).state_dict()
    goal = seeded_model(goal_space()).state_dict()
    assert set(goal) - set(plain) == {"policy.pre.goal_scale", "value.pre.goal_scale"} and set(plain) <= set(goal)
    for k, v in plain.items():
        want = (v.shape[0], v.shape[1] + GOAL_DIM) if k.endswith("trunk.fc.weight") else tuple(v.shape)
        assert tuple(goal[k].shape) == tuple(want), k
    np.testing.assert_allclose(goal["policy.pre.goal_scale"].numpy(), [1, 1, 1, 1 / GOAL_M], rtol=1e-7)
    m = seeded_model(goal_space())
    assert m.has_goal and m.obs_keys == ("rgb", "depth", "goal")


def test_goal_changes_both_networks_outputs_and_gradients_reach_it():
    space = goal_space(SIZE, "depth")
    m = seeded_model(space, SMALL)
    obs = obs_to_torch(random_obs(space, np.random.default_rng(0), 5), m.obs_keys)
    other = dict(obs, goal=torch.flip(obs["goal"], [0]))
    with torch.no_grad():
        assert (m.policy(obs) - m.policy(other)).abs().max() > 1e-6
        assert (m.value(obs) - m.value(other)).abs().max() > 1e-4
    goal = obs["goal"].clone().requires_grad_(True)
    (m.policy(dict(obs, goal=goal)).sum() + m.value(dict(obs, goal=goal)).sum()).backward()
    assert goal.grad is not None and (goal.grad.abs() > 0).all()
    for net in (m.policy, m.value):  # and the goal columns of each network's fc
        assert net.trunk.fc.weight.grad[:, -GOAL_DIM:].abs().sum() > 0


def test_goal_normalisation_and_bad_input():
    space = goal_space(SIZE, "depth", max_m=GOAL_M)
    m = seeded_model(space, SMALL)
    depth = torch.zeros(3, SIZE, SIZE, 1)
    g = torch.tensor([[0.6, -0.8, 0.0, GOAL_M], [1.5, 0.0, -2.0, 3 * GOAL_M], [0.0, 0.0, 1.0, -1.0]])
    _, gn = m.policy.pre({"depth": depth, "goal": g})
    np.testing.assert_allclose(gn.numpy(), [[0.6, -0.8, 0.0, 1.0], [1.0, 0.0, -1.0, 1.0], [0.0, 0.0, 1.0, -0.125]],
                               rtol=1e-6)
    with pytest.raises(ValueError, match="lacks key 'goal'"):
        m.policy({"depth": depth})
    with pytest.raises(ValueError, match=r"obs\['goal'\] must be \(B, 4\)"):
        m.policy({"depth": depth, "goal": g[:, :3]})
    with pytest.raises(ValueError, match=r"obs\['goal'\] must be \(B, 4\)"):
        m.policy({"depth": depth, "goal": g[:2]})
    with pytest.raises(ValueError, match="Box of shape \\(4,\\)"):
        ActorCritic(spaces.Dict({**image_space(SIZE, "depth"), "goal": spaces.Box(-1, 1, (3,), np.float32)}),
                    ACT, SMALL)
    with pytest.raises(ValueError, match="finite positive distance clip"):
        ActorCritic(spaces.Dict({**image_space(SIZE, "depth"), "goal": spaces.Box(-1, np.inf, (4,), np.float32)}),
                    ACT, SMALL)


def test_ppo_loss_on_a_goal_batch_normalised_once_equals_the_raw_path():
    space = goal_space(SIZE, "rgbd")
    m = seeded_model(space, SMALL)
    n = 12
    rng = np.random.default_rng(1)
    obs = obs_to_torch(random_obs(space, rng, n), m.obs_keys)
    with torch.no_grad():
        mean, value = m.policy(obs), m.value(obs)
    batch = PPOBatch(obs=obs, actions=mean + 0.1 * torch.randn(n, 3), logprobs=torch.zeros(n), means=mean,
                     log_std=m.policy.log_std.detach().clone(), advantages=torch.randn(n), returns=torch.randn(n),
                     values=value)
    once = _normalised_once(m, batch)
    assert isinstance(once.obs, tuple) and once.obs[1].shape == (n, GOAL_DIM)
    idx = torch.arange(0, n, 2)
    cfg = PPOConfig()
    with torch.no_grad():
        loss_raw, _ = ppo_loss(m, batch, idx, 0.5, cfg)
        loss_once, _ = ppo_loss(m, once, idx, 0.5, cfg)
        assert loss_once.item() == pytest.approx(loss_raw.item(), rel=1e-5, abs=1e-6)
        m.set_autocast_bf16(True)  # bf16 trunk: the goal joins the bf16 features and the heads stay float32
        loss_bf16, _ = ppo_loss(m, _normalised_once(m, batch), idx, 0.5, cfg)
    assert loss_bf16.dtype == torch.float32 and loss_bf16.item() == pytest.approx(loss_raw.item(), rel=0.05, abs=0.05)


# --------------------------------------------------------------------------- the spec and the env check

def test_spec_of_goal_spaces_and_the_env_check():
    g, plain = goal_space(SIZE, "depth"), spaces.Dict(image_space(SIZE, "depth"))
    spec = spec_from_space(g)
    assert spec.has_goal and spec.goal_max_distance_m == GOAL_M and spec.input_keys == ("depth", "goal")
    assert spec.obs_mode == "depth" and "+ goal (<= 8 m)" in spec.describe()
    assert spec_from_space(spec.space()).goal_max_distance_m == GOAL_M
    assert describe_observation_space(g)["goal_max_distance_m"] == GOAL_M
    assert "goal_max_distance_m" not in describe_observation_space(plain)  # goal-blind runs write what they wrote
    check_compatible(spec, g, "p")
    with pytest.raises(CheckpointError, match="goal-conditioned.*env gives no 'goal'.*goal_obs=True"):
        check_compatible(spec, plain, "p")
    with pytest.raises(CheckpointError, match="takes no goal, but the env gives the observation key 'goal'"):
        check_compatible(spec_from_space(plain), g, "p")
    with pytest.raises(CheckpointError, match="takes no goal"):  # extra image keys are allowed, a goal is not
        check_compatible(spec_from_space(plain), goal_space(SIZE, "rgbd"), "p", allow_extra_keys=True)
    check_compatible(spec, goal_space(SIZE, "rgbd"), "p", allow_extra_keys=True)
    with pytest.raises(CheckpointError, match="goal distance clip of 8 m, but the env's is 10 m"):
        check_compatible(spec, goal_space(SIZE, "depth", max_m=10.0), "p")
    with pytest.raises(ValueError, match="without has_goal"):
        ObsSpec(("depth",), SIZE, SIZE, 4, RANGE_M, goal_max_distance_m=5.0)


# --------------------------------------------------------------------------- checkpoints

def test_shipped_policies_load_as_goal_blind_and_act_unchanged():
    for name in ("static", "dynamic"):
        pol = load_policy(POLICIES / f"{name}.pt")
        assert not pol.has_goal and pol.input_keys == pol.obs_keys and pol.spec.goal_max_distance_m is None
        assert not pol.model.has_goal and not any("goal" in k for k in pol.model.state_dict())
        onnx_pol = load_policy(POLICIES / f"{name}.onnx")
        assert not onnx_pol.has_goal and onnx_pol.input_keys == onnx_pol.obs_keys
        obs = {k: v[0] for k, v in random_obs(pol.spec.space(), np.random.default_rng(2), 1).items()}
        np.testing.assert_allclose(pol.act(obs), onnx_pol.act(obs), atol=1e-5)
        goal_env = spaces.Dict({**pol.spec.space().spaces, GOAL_KEY: goal_box(RANGE_M)})
        for p in (pol, onnx_pol):
            with pytest.raises(CheckpointError, match="takes no goal"):
                p.check_compatible(goal_env)


class GoalWrapper(gym.ObservationWrapper):
    """FlyForwardEnv plus the goal key: the unit vector (1, 0, 0) and the distance to the goal wall."""

    def __init__(self, env: FlyForwardEnv, max_m: float = GOAL_M) -> None:
        super().__init__(env)
        self.max_m = max_m
        self.observation_space = spaces.Dict({**env.observation_space.spaces, GOAL_KEY: goal_box(max_m)})

    def observation(self, obs):
        d = float(np.clip(self.env.unwrapped.goal_x_m - self.env.unwrapped.x_m, 0.0, self.max_m))
        return {**obs, GOAL_KEY: np.array([1.0, 0.0, 0.0, d], np.float32)}


def goal_envs(n: int = 2, mode: str = "depth"):
    return make_vector_env([lambda: GoalWrapper(FlyForwardEnv(mode, SIZE, RANGE_M)) for _ in range(n)])


CFG = TrainConfig(seed=5, total_env_steps=10_000, torch_threads=1, checkpoint_every_updates=0,
                  ppo=PPOConfig(horizon_steps=8, num_minibatches=2, update_epochs=1), network=SMALL)


@pytest.fixture(scope="module")
def goal_checkpoints(tmp_path_factory):
    """A goal policy trained 2 updates through the rollout + PPO, saved three ways:
    {"space": run_config with the exact observation space, "env": with an EnvConfig dict, "weights": neither}."""
    root = tmp_path_factory.mktemp("goalck")
    envs = goal_envs()
    space = envs.single_observation_space
    env_cfg = EnvConfig(obs_mode="depth", goal_obs=True, goal=GoalConfig(max_distance_m=GOAL_M))
    env_dict = config_to_dict(dataclasses.replace(
        env_cfg, world=dataclasses.replace(env_cfg.world, camera=dataclasses.replace(
            env_cfg.world.camera, height_px=SIZE, width_px=SIZE))))
    tr = Trainer(envs, CFG, None, run_config={})
    stats = tr.train(num_updates=2)
    assert len(stats) == 2 and np.isfinite(stats[-1].policy_loss)
    out = {}
    for kind, rc in (("space", {"observation_space": describe_observation_space(space)}),
                     ("env", {"env": env_dict, "course": "tiny"}), ("weights", {})):
        tr.run_config = rc
        out[kind] = tr.save_checkpoint(root / kind / "checkpoints" / "ckpt_000002.pt")
    return out, tr.model, space


@pytest.mark.parametrize("kind", ["space", "env", "weights"])
def test_goal_checkpoint_round_trip(goal_checkpoints, kind):
    paths, model, space = goal_checkpoints
    pol = load_policy(paths[kind])
    assert pol.has_goal and pol.spec.goal_max_distance_m == pytest.approx(GOAL_M)
    assert pol.input_keys == ("depth", "goal") and pol.obs_keys == ("depth",)
    pol.check_compatible(space)
    obs = random_obs(space, np.random.default_rng(3), 4)
    with torch.no_grad():
        want = model.clip_action(model.policy(obs_to_torch(obs, model.obs_keys))).numpy()
    np.testing.assert_allclose(pol.act_batch(obs), want, atol=1e-6)
    np.testing.assert_allclose(pol.act({k: v[1] for k, v in obs.items()}), want[1], atol=1e-6)
    with pytest.raises(ValueError, match="lacks key 'goal' that the goal-conditioned policy"):
        pol.act({"depth": obs["depth"][0]})
    with pytest.raises(ValueError, match=r"observation\['goal'\] has shape \(3,\), policy .* expects \(4,\)"):
        pol.act({"depth": obs["depth"][0], "goal": obs["goal"][0, :3]})
    with pytest.raises(ValueError, match=r"has shape \(3, 4\), policy .* expects \(4, 4\)"):
        pol.act_batch({"depth": obs["depth"], "goal": obs["goal"][:3]})
    with pytest.raises(CheckpointError, match="goal-conditioned"):
        pol.check_compatible(spaces.Dict(image_space(SIZE, "depth")))
    # eval/play build the env the policy was trained in: the goal switched on, with its clip.
    cfg = policy_env_config(pol)
    assert cfg.goal_obs and cfg.goal.distance_limit_m(cfg.world.camera.max_range_m) == pytest.approx(GOAL_M)


def test_untrained_goal_policy_and_env_config_through_configio():
    pol = random_init_policy(goal_space(SIZE, "depth"), seed=3, network=SMALL)
    assert pol.has_goal and pol.model.has_goal
    cfg = EnvConfig(goal_obs=True, goal=GoalConfig(waypoint_spacing_m=3.0, reach_radius_m=0.5, max_distance_m=None,
                                                   direction_noise_std=0.1, distance_noise_std_m=1.0))
    back = config_from_dict(EnvConfig, config_to_dict(cfg))
    assert back == cfg and isinstance(back.goal, GoalConfig)
    assert config_from_dict(EnvConfig, {"obs_mode": "depth"}).goal_obs is False  # older run configs: no goal
    with pytest.raises(ValueError, match="env.goal.*waypoint_spacing_m must be > 0"):
        config_from_dict(EnvConfig, {"goal": {"waypoint_spacing_m": 0.0}}, where="env")
