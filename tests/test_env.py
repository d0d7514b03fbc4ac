"""The Gymnasium env: checkers, determinism, episode-end semantics, bad input, render (issue 3)."""

import warnings

import gymnasium as gym
import numpy as np
import pytest

import scannav
from scannav.env.config import EnvConfig
from scannav.env.scan_env import ScanNavEnv
from scannav.env.starts import StartConfig
from scannav.env.vector_env import ScanNavVectorEnv
from scannav.eval.episodes import fly_episode, oracle_policy


@pytest.mark.parametrize("env_id", sorted(scannav.COURSE_IDS))
@pytest.mark.parametrize("obs_mode", ["depth", "rgb", "rgbd"])
def test_gymnasium_check_env(env_id, obs_mode):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id, obs_mode=obs_mode, disable_env_checker=True).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=True)
    assert set(env.observation_space.spaces) == {"depth": {"depth"}, "rgb": {"rgb"}, "rgbd": {"rgb", "depth"}}[obs_mode]


@pytest.mark.parametrize("env_id", sorted(scannav.COURSE_IDS))
@pytest.mark.parametrize("obs_mode", ["depth", "rgb", "rgbd"])
def test_sb3_check_env(env_id, obs_mode):
    """SB3's checker passes. Its only remarks allowed are its image heuristics for key 'depth'
    (any 3-D Box "seems to be an image" that should be uint8 in [0, 255]): depth is deliberately
    float32 metres (H, W, 1), as the issue and ROS' 32FC1 specify. Anything else fails."""
    from stable_baselines3.common.env_checker import check_env

    env = gym.make(env_id, obs_mode=obs_mode, disable_env_checker=True).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, warn=True)
    other = [str(w.message) for w in caught
             if not ("depth is an image" in str(w.message) and ("float32" in str(w.message) or "[0, 255]" in str(w.message)))]
    assert other == []


def _rollout(env, seed, n=200):
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    out = [obs["depth"].copy(), obs["rgb"].copy()]
    rewards = []
    for _ in range(n):
        obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
        out += [obs["depth"].copy(), obs["rgb"].copy()]
        rewards.append(r)
        if term or trunc:
            obs, _ = env.reset()
    return out, np.array(rewards)


def test_seeded_determinism_200_steps():
    a_obs, a_r = _rollout(ScanNavEnv("dynamic"), 5)
    b_obs, b_r = _rollout(ScanNavEnv("dynamic"), 5)
    np.testing.assert_array_equal(a_r, b_r)
    for x, y in zip(a_obs, b_obs):
        np.testing.assert_array_equal(x, y)
    c_obs, _ = _rollout(ScanNavEnv("dynamic"), 6, n=5)
    assert not np.array_equal(c_obs[0], a_obs[0]) or not np.array_equal(c_obs[2], a_obs[2])


def test_info_reports_every_reward_term_and_total():
    env = ScanNavEnv("tiny")
    env.reset(seed=0)
    _, r, _, _, info = env.step(np.array([1.0, 0.0, 0.0], dtype=np.float32))
    terms = [info[f"reward/{t}"] for t in ("collision", "area", "goal", "motivation")]
    assert r == pytest.approx(sum(terms))
    assert info["reward/motivation"] > 0  # flew forward along the route


def test_oracle_reaches_goal_terminated_not_truncated():
    env = ScanNavEnv("corridor", config=EnvConfig(start=StartConfig(mode="D")))
    rec = fly_episode(env, oracle_policy(env), seed=0)
    assert rec.success and not rec.crash and not rec.truncated
    assert rec.terms["goal"] == 5.0
    assert rec.terms["area"] >= 1.0


def test_full_gas_into_wall_terminates_on_collision():
    env = ScanNavEnv("tiny", config=EnvConfig(start=StartConfig(mode="D")))
    obs, info = env.reset(seed=0)
    yaw = info["yaw_rad"] + np.pi / 2  # turn toward a side wall, then full gas
    for _ in range(200):
        obs, r, term, trunc, info = env.step(np.array([1.0, 1.0, 0.0], dtype=np.float32) if _ < 3 else np.array([1.0, 0.0, 0.0], dtype=np.float32))
        if term or trunc:
            break
    assert term and not trunc
    assert info["collision"] or info["crash"]
    if info["collision"]:
        assert info["reward/collision"] == -1.0


def test_truncation_only_at_step_limit():
    env = ScanNavEnv("corridor", config=EnvConfig(max_steps=5, start=StartConfig(mode="D")))
    env.reset(seed=0)
    for k in range(5):
        _, _, term, trunc, _ = env.step(np.array([-1.0, 0.0, 0.0], dtype=np.float32))  # hover
        assert not term
        assert trunc == (k == 4)


def test_bad_obs_mode_and_options():
    with pytest.raises(ValueError, match="obs_mode"):
        ScanNavEnv("tiny", obs_mode="lidar")
    env = ScanNavEnv("tiny")
    with pytest.raises(ValueError, match="unknown keys"):
        env.reset(options={"start": 3})
    with pytest.raises(ValueError, match="start_pos_world_m"):
        env.reset(options={"start_pos_world_m": [1, 2]})
    with pytest.raises(ValueError, match="render_mode"):
        ScanNavEnv("tiny", render_mode="human")
    with pytest.raises(ValueError):
        ScanNavEnv("no-such-course")


def test_bad_action_raises_and_changes_nothing():
    env = ScanNavEnv("tiny")
    env.reset(seed=0)
    before = env.task.world.pos_world_m.copy()
    for bad in ([np.nan, 0, 0], [np.inf, 0, 0], [1.0, 0.0]):
        with pytest.raises(ValueError):
            env.step(np.array(bad, dtype=np.float32))
    np.testing.assert_array_equal(env.task.world.pos_world_m, before)


def test_render_rgb_array_shows_path():
    env = ScanNavEnv("tiny", render_mode="rgb_array")
    env.reset(seed=0)
    img0 = env.render()
    for _ in range(4):
        env.step(np.array([1.0, 0.0, 0.0], dtype=np.float32))
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    assert img.std() > 10
    assert np.any(img != img0)


def test_vector_env_matches_single_env_semantics():
    venv = ScanNavVectorEnv("tiny", num_envs=4, obs_mode="rgbd")
    obs, info = venv.reset(seed=0)
    assert obs["depth"].shape == (4, 64, 64, 1) and obs["rgb"].shape == (4, 64, 64, 3)
    assert venv.observation_space.contains(obs)
    rng = np.random.default_rng(0)
    finished = 0
    for _ in range(60):
        obs, r, term, trunc, info = venv.step(rng.uniform(-1, 1, (4, 3)))
        done = term | trunc
        if done.any():
            finished += done.sum()
            assert info["_final_obs"][done].all()
            np.testing.assert_allclose(
                info["final_info"]["reward/collision"][done], info["reward/collision"][done])
    assert finished > 0
    # CSS statistics are shared by all envs of the batch.
    assert venv.css_table.counts().sum() == finished


def test_gymnasium_make_vec_uses_native_vector_env():
    venv = gym.make_vec("ScanNav-Tiny-v0", num_envs=2, vectorization_mode="vector_entry_point")
    assert isinstance(venv.unwrapped, ScanNavVectorEnv)
