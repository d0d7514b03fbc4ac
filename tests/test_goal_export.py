"""ONNX export of goal-conditioned policies (the navigator, issue 17): the extra ``goal`` input, parity with
PyTorch on random goals, metadata, the loader's checks (missing or badly shaped goal, env without a goal,
foreign graphs with a goal input), and `scannav train --goal-obs` → export → eval through the CLI."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import onnx
import pytest
import torch
from gymnasium import spaces

from fake_env import FlyForwardEnv
from scannav import runs
from scannav.agent import export as E
from scannav.agent.config import NetworkConfig, PPOConfig, TrainConfig
from scannav.agent.inference import load_policy
from scannav.agent.obs_spec import describe_observation_space
from scannav.agent.onnx_policy import OnnxPolicy
from scannav.agent.rollout import make_vector_env
from scannav.agent.trainer import Trainer
from scannav.cli import main as cli_main
from scannav.env.goal import GOAL_DIM, GOAL_KEY, goal_space_bounds
from scannav.runs import CheckpointError

SIZE, RANGE_M, GOAL_M = 16, 10.0, 10.0
CFG = TrainConfig(seed=7, total_env_steps=10_000, torch_threads=1, checkpoint_every_updates=0,
                  ppo=PPOConfig(horizon_steps=8, num_minibatches=2, update_epochs=1),
                  network=NetworkConfig(conv1_channels=4, conv2_channels=8, hidden_units=32))
MODES = ("depth", "rgbd")


def goal_box(max_m: float = GOAL_M) -> spaces.Box:
    lo, hi = goal_space_bounds(max_m)
    return spaces.Box(lo, hi, (GOAL_DIM,), np.float32)


class GoalWrapper(gym.ObservationWrapper):
    """FlyForwardEnv plus the goal key: the unit vector (1, 0, 0) and the distance to the goal wall."""

    def __init__(self, env: FlyForwardEnv) -> None:
        super().__init__(env)
        self.observation_space = spaces.Dict({**env.observation_space.spaces, GOAL_KEY: goal_box()})

    def observation(self, obs):
        d = float(np.clip(self.env.unwrapped.goal_x_m - self.env.unwrapped.x_m, 0.0, GOAL_M))
        return {**obs, GOAL_KEY: np.array([1.0, 0.0, 0.0, d], np.float32)}


def random_obs(space, rng, batch):
    """Raw observations; goal directions and distances also beyond their bounds (the graph's clamp must act)."""
    out = {}
    if "rgb" in space.spaces:
        out["rgb"] = rng.integers(0, 256, (batch, SIZE, SIZE, 3), dtype=np.uint8)
    if "depth" in space.spaces:
        out["depth"] = rng.uniform(0.0, 1.2 * RANGE_M, (batch, SIZE, SIZE, 1)).astype(np.float32)
    g = np.empty((batch, GOAL_DIM), np.float32)
    g[:, :3] = rng.uniform(-1.3, 1.3, (batch, 3))
    g[:, 3] = rng.uniform(-1.0, 1.5 * GOAL_M, batch)
    out[GOAL_KEY] = g
    return out


def _make_goal_checkpoint(path, mode):
    """A goal policy trained one update, then made sensitive: the mean head rescaled to O(1) means and the goal
    columns of the policy's fc scaled x30, so that the goal moves the action by O(1) (a fresh fc's goal weights
    are ~1/sqrt(fan-in), which would let a graph that ignored its goal input pass the parity test)."""
    envs = make_vector_env([lambda: GoalWrapper(FlyForwardEnv(mode, SIZE, RANGE_M)) for _ in range(2)])
    space = envs.single_observation_space
    tr = Trainer(envs, CFG, None, run_config={"observation_space": describe_observation_space(space)})
    tr.train(num_updates=1)
    net = tr.model.policy
    with torch.no_grad():
        net.trunk.fc.weight[:, -GOAL_DIM:].mul_(30.0)
        sample = random_obs(space, np.random.default_rng(0), 64)
        feats = net.trunk(*net.pre({k: torch.from_numpy(v) for k, v in sample.items()}))
        out = net.mean_head(feats)
        net.mean_head.weight.mul_((1.5 / out.std(0).clamp_min(1e-12))[:, None])
        net.mean_head.bias.copy_(-(feats @ net.mean_head.weight.T).mean(0))
        net.log_std.copy_(torch.tensor([-0.3, -1.1, 0.25]))
    return tr.save_checkpoint(path), space


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """{mode: (checkpoint, onnx path, observation space)}."""
    root = tmp_path_factory.mktemp("goal_export")
    out = {}
    for mode in MODES:
        ckpt, space = _make_goal_checkpoint(root / mode / "checkpoints" / "ckpt_000001.pt", mode)
        out[mode] = (ckpt, E.export_onnx(ckpt, root / f"{mode}.onnx"), space)
    return out


@pytest.mark.parametrize("mode", MODES)
def test_goal_input_and_parity_with_pytorch(exported, mode):
    ckpt, path, space = exported[mode]
    model = onnx.load(str(path))
    inputs = {i.name: i for i in model.graph.input}
    want_keys = ["rgb", "depth", "goal"] if mode == "rgbd" else ["depth", "goal"]
    assert [i.name for i in model.graph.input] == want_keys
    g = inputs["goal"].type.tensor_type
    assert g.elem_type == onnx.TensorProto.FLOAT
    assert [d.dim_param or d.dim_value for d in g.shape.dim] == ["batch", GOAL_DIM]
    pol = load_policy(ckpt)
    sess = E.onnx_session(path)
    rng = np.random.default_rng(11)
    for batch in (7, 1):
        obs = random_obs(space, rng, batch)
        mean_onnx, act_onnx = sess.run(list(E.OUTPUT_NAMES), obs)
        mean_ref = E.torch_mean(pol, obs)
        np.testing.assert_allclose(mean_onnx, mean_ref, rtol=0, atol=E.PARITY_TOL)
        np.testing.assert_allclose(act_onnx, np.clip(mean_ref, -1, 1), rtol=0, atol=E.PARITY_TOL)
    # The goal really reaches the graph: another goal, other actions.
    obs = random_obs(space, rng, 8)
    moved = dict(obs, goal=obs["goal"][::-1].copy())
    diff = np.abs(sess.run(["action_mean"], obs)[0] - sess.run(["action_mean"], moved)[0]).max()
    assert diff > 0.05
    meta = E.read_onnx_metadata(path)
    assert meta["goal_max_distance_m"] == GOAL_M and meta["inputs"] == want_keys
    assert meta["parity_max_abs_diff"] <= E.PARITY_TOL


@pytest.mark.parametrize("mode", MODES)
def test_onnx_goal_policy_acts_like_the_checkpoint(exported, mode):
    ckpt, path, space = exported[mode]
    pol, onx = load_policy(ckpt), load_policy(path)
    assert isinstance(onx, OnnxPolicy) and onx.has_goal and pol.has_goal
    assert onx.input_keys == pol.input_keys and onx.obs_keys == pol.obs_keys
    assert onx.spec == pol.spec and onx.goal_max_distance_m == GOAL_M
    obs = random_obs(space, np.random.default_rng(5), 6)
    np.testing.assert_allclose(onx.act_batch(obs), pol.act_batch(obs), atol=1e-5)
    for i in range(3):
        one = {k: v[i] for k, v in obs.items()}
        np.testing.assert_allclose(onx.act(one), pol.act(one), atol=1e-5)
        one64 = dict(one, goal=one["goal"].astype(np.float64))  # a float64 goal is cast, as depth is
        np.testing.assert_allclose(onx.act(one64), pol.act(one), atol=1e-5)
    a = onx.act_batch(obs, deterministic=False, rng=np.random.default_rng(9))
    b = pol.act_batch(obs, deterministic=False, rng=np.random.default_rng(9))
    np.testing.assert_allclose(a, b, atol=1e-5)
    onx.check_compatible(space)


def test_onnx_goal_policy_rejects_a_missing_or_badly_shaped_goal(exported):
    _, path, space = exported["depth"]
    onx = load_policy(path)
    obs = random_obs(space, np.random.default_rng(1), 3)
    one = {k: v[0] for k, v in obs.items()}
    with pytest.raises(ValueError, match=r"lacks key 'goal' that the goal-conditioned policy depth needs.*goal_obs"):
        onx.act({"depth": one["depth"]})
    with pytest.raises(ValueError, match=r"lacks key 'goal'"):
        onx.act({"depth": one["depth"], "goal": None})
    with pytest.raises(ValueError, match=r"observation\['goal'\] has shape \(3,\), policy depth expects \(4,\)"):
        onx.act({"depth": one["depth"], "goal": one["goal"][:3]})
    with pytest.raises(ValueError, match=r"has shape \(1, 4\), policy depth expects \(4,\)"):
        onx.act({"depth": one["depth"], "goal": one["goal"][None]})
    with pytest.raises(ValueError, match=r"lacks key 'goal'"):
        onx.act_batch({"depth": obs["depth"]})
    with pytest.raises(ValueError, match=r"has shape \(2, 4\), policy depth expects \(3, 4\)"):
        onx.act_batch({"depth": obs["depth"], "goal": obs["goal"][:2]})
    with pytest.raises(ValueError, match=r"has shape \(3,\), policy depth expects \(3, 4\)"):
        onx.act_batch({"depth": obs["depth"], "goal": obs["goal"][:, 0]})
    with pytest.raises(ValueError, match="lacks key 'goal'"):
        onx.act({"depth": one["depth"]}, deterministic=False, rng=np.random.default_rng(0))
    no_goal_env = spaces.Dict({"depth": space.spaces["depth"]})
    with pytest.raises(CheckpointError, match="goal-conditioned.*env gives no 'goal'"):
        onx.check_compatible(no_goal_env)
    with pytest.raises(CheckpointError, match="goal distance clip of 10 m, but the env's is 5 m"):
        onx.check_compatible(spaces.Dict({"depth": space.spaces["depth"], GOAL_KEY: goal_box(5.0)}))


def test_export_metadata_must_agree_with_the_goal_input(exported, tmp_path):
    _, path, _ = exported["depth"]
    model = onnx.load(str(path))
    props = {p.key: p.value for p in model.metadata_props}
    props["scannav.goal_max_distance_m"] = "null"
    del model.metadata_props[:]
    onnx.helper.set_model_props(model, props)
    onnx.save(model, str(tmp_path / "bad.onnx"))
    with pytest.raises(CheckpointError, match="has 'goal' input but the metadata goal_max_distance_m is None"):
        load_policy(tmp_path / "bad.onnx")


def _foreign_goal_graph(path, goal_dim=GOAL_DIM):
    """action = clip(goal[:, :3] + mean(depth), -1, 1): a graph that only follows the documented contract."""
    from onnx import TensorProto, helper

    d = helper.make_tensor_value_info("depth", TensorProto.FLOAT, ["b", SIZE, SIZE, 1])
    g = helper.make_tensor_value_info("goal", TensorProto.FLOAT, ["b", goal_dim])
    y = helper.make_tensor_value_info("action", TensorProto.FLOAT, ["b", 3])
    nodes = [helper.make_node("Slice", ["goal", "s0", "s3", "ax"], ["g3"]),
             helper.make_node("ReduceMean", ["depth"], ["m"], axes=[1, 2, 3], keepdims=0),
             helper.make_node("Unsqueeze", ["m", "ax"], ["m1"]),
             helper.make_node("Add", ["g3", "m1"], ["action"])]
    init = [helper.make_tensor(n, TensorProto.INT64, [1], [v]) for n, v in (("s0", 0), ("s3", 3), ("ax", 1))]
    model = helper.make_model(helper.make_graph(nodes, "foreign_goal", [d, g], [y], initializer=init),
                              opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.save(model, str(path))
    return path


def test_foreign_graph_with_a_goal_input_is_accepted(tmp_path):
    pol = load_policy(_foreign_goal_graph(tmp_path / "fg.onnx"))
    assert isinstance(pol, OnnxPolicy) and pol.has_goal and pol.obs_keys == ("depth",)
    assert pol.input_keys == ("depth", "goal") and pol.spec.has_goal and pol.spec.goal_max_distance_m is None
    obs = {"depth": np.full((SIZE, SIZE, 1), 0.25, np.float32), "goal": np.array([0.5, -0.5, 0.0, 7.0], np.float32)}
    np.testing.assert_allclose(pol.act(obs), [0.75, -0.25, 0.25], rtol=1e-6)
    with pytest.raises(ValueError, match="lacks key 'goal'"):
        pol.act({"depth": obs["depth"]})
    depth = spaces.Box(0.0, RANGE_M, (SIZE, SIZE, 1), np.float32)
    pol.check_compatible(spaces.Dict({"depth": depth, GOAL_KEY: goal_box(3.0)}))  # clip unknown: not checked
    with pytest.raises(CheckpointError, match="goal-conditioned"):
        pol.check_compatible(spaces.Dict({"depth": depth}))
    with pytest.raises(CheckpointError, match=r"input 'goal' is tensor\(float\) \['b', 3\], expected .*\(B, 4\)"):
        load_policy(_foreign_goal_graph(tmp_path / "g3.onnx", goal_dim=3))


def test_cli_train_goal_obs_export_and_eval(tmp_path, capsys):
    """`scannav train --goal-obs` on course tiny for two updates, then `scannav export`, `eval`, `play`, `watch`."""
    rd = str(tmp_path / "runs")
    args = ["train", "--course", "tiny", "--obs", "depth", "--envs", "2", "--horizon", "16", "--threads", "1",
            "--no-progress", "--total-steps", "64", "--name", "nav", "--runs-dir", rd, "--goal-obs",
            "--waypoint-spacing", "2.5", "--goal-noise", "0.05"]
    assert cli_main(args) == 0, capsys.readouterr().err
    run = tmp_path / "runs" / "nav"
    cfg = runs.read_run_config(run)
    assert cfg["env"]["goal_obs"] is True and cfg["env"]["goal"]["waypoint_spacing_m"] == 2.5
    assert cfg["env"]["goal"]["direction_noise_std"] == 0.05
    assert cfg["env"]["goal"]["distance_noise_std_m"] == pytest.approx(0.5)  # 0.05 x the 10 m clip
    ckpt = runs.latest_checkpoint(run)
    data = runs.load_checkpoint(ckpt)
    assert data["counters"]["global_step"] == 64 and "policy.pre.goal_scale" in data["model"]
    pol = load_policy(run)
    assert pol.has_goal and pol.spec.goal_max_distance_m == pytest.approx(10.0)
    out = tmp_path / "nav.onnx"
    assert cli_main(["export", str(run), "--out", str(out)]) == 0
    onx = load_policy(out)
    assert onx.has_goal and onx.run_config["env"]["goal_obs"] is True
    assert cli_main(["eval", str(out), "--episodes", "1", "--max-steps", "5", "--out", str(tmp_path / "ev")]) == 0
    assert (tmp_path / "ev" / "results.md").is_file()
    # play (an RGB-D video env; the policy is fed its depth and goal) and watch, from the run folder.
    assert cli_main(["play", str(run), "--format", "gif", "--max-steps", "3", "--out", str(tmp_path / "pl")]) == 0
    assert any((tmp_path / "pl").glob("*.gif"))
    assert cli_main(["watch", str(run), "--once", "--episodes", "1"]) == 0
    assert runs.read_run_config(run)["env"]["goal_obs"] is True and (run / "evals.csv").is_file()
    # --resume rebuilds the goal env from config.json (configio restores the nested GoalConfig).
    assert cli_main(["train", "--resume", "--total-steps", "96", "--name", "nav", "--runs-dir", rd, "--no-progress"]) == 0
    assert runs.load_checkpoint(runs.latest_checkpoint(run))["counters"]["global_step"] == 96
    # The goal options need --goal-obs, and a resumed run keeps its own.
    capsys.readouterr()
    assert cli_main(["train", "--course", "tiny", "--waypoint-spacing", "3", "--name", "x", "--runs-dir", rd]) == 2
    assert "--waypoint-spacing configure the goal observation: add --goal-obs" in capsys.readouterr().err
    assert cli_main(["train", "--resume", "--goal-obs", "--name", "nav", "--runs-dir", rd]) == 2
    assert "--resume keeps the run's own" in capsys.readouterr().err
    assert cli_main(["train", "--course", "tiny", "--goal-obs", "--waypoint-spacing", "0", "--name", "y",
                     "--runs-dir", rd]) == 2
    assert "waypoint_spacing_m must be > 0" in capsys.readouterr().err
    # A spacing range: the run records it, and a range that ends below its start is refused by name.
    assert cli_main(["train", "--course", "tiny", "--obs", "depth", "--envs", "2", "--horizon", "16", "--threads", "1",
                     "--no-progress", "--total-steps", "32", "--goal-obs", "--waypoint-spacing", "2",
                     "--waypoint-spacing-max", "4", "--name", "rng", "--runs-dir", rd]) == 0
    goal = runs.read_run_config(tmp_path / "runs" / "rng")["env"]["goal"]
    assert (goal["waypoint_spacing_m"], goal["waypoint_spacing_max_m"]) == (2.0, 4.0)
    capsys.readouterr()
    assert cli_main(["train", "--course", "tiny", "--goal-obs", "--waypoint-spacing", "3", "--waypoint-spacing-max",
                     "2", "--name", "z", "--runs-dir", rd]) == 2
    assert "waypoint_spacing_max_m must be None or a finite number >= waypoint_spacing_m" in capsys.readouterr().err
    assert not (tmp_path / "runs" / "z").exists()  # refused before anything was written
    json.dumps(cfg)  # config.json stays plain JSON


def test_cli_train_procgen_goals_anywhere(tmp_path, capsys):
    """`--goal-anywhere-prob` reaches ProcgenEnvConfig (saved in config.json) and needs procgen and --goal-obs."""
    rd = str(tmp_path)
    args = ["train", "--course", "procgen", "--obs", "depth", "--envs", "2", "--horizon", "16", "--threads", "1",
            "--no-progress", "--total-steps", "32", "--pool", "0", "--runs-dir", rd]
    assert cli_main([*args, "--name", "pg", "--goal-obs", "--goal-anywhere-prob", "0.5"]) == 0
    cfg = runs.read_run_config(tmp_path / "pg")
    assert cfg["procgen"]["goal_anywhere_prob"] == 0.5 and cfg["env"]["goal_obs"] is True
    assert load_policy(tmp_path / "pg").has_goal
    capsys.readouterr()
    assert cli_main([*args, "--name", "b", "--goal-anywhere-prob", "0.5"]) == 2
    assert "needs --goal-obs" in capsys.readouterr().err
    assert cli_main(["train", "--course", "tiny", "--goal-obs", "--goal-anywhere-prob", "0.5", "--name", "c",
                     "--runs-dir", rd]) == 2
    assert "needs --course procgen" in capsys.readouterr().err
