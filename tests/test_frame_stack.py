"""Frame stacks (``EnvConfig.frame_stack``): spaces, the history's shift, resets, resume, and k = 1 unchanged.

Independent truth: the frames themselves. Slot 0 of a k-frame observation must be
exactly the single-frame (k = 1) observation of the same seeded episode (so the
stack neither draws nor moves any random stream), and slot j + 1 after a step
must be exactly slot j before it (pure data movement: compared bit for bit).
"""

from __future__ import annotations

import copy
import warnings

import numpy as np
import pytest

from scannav.env.config import EnvConfig
from scannav.env.noise import NoiseConfig
from scannav.env.procgen_env import ProcgenEnvConfig, ProcgenVectorEnv
from scannav.env.scan_env import ScanNavEnv, make_spaces
from scannav.env.vector_env import ScanNavVectorEnv

NOISY = NoiseConfig(enabled=True)  # noise makes every frame distinct and checks that no draw moves


def _slot(obs, key, j):
    """Frame j (0 = newest) of a stacked ``rgb`` (..., 3k) or ``depth`` (..., k) array."""
    per = 3 if key == "rgb" else 1
    return obs[key][..., per * j:per * (j + 1)]


def _assert_all_slots_equal(obs, k, rows=slice(None)):
    for key in ("rgb", "depth"):
        for j in range(1, k):
            assert _slot(obs, key, j)[rows].tobytes() == _slot(obs, key, 0)[rows].tobytes()


def _assert_shifted(new, old, k, rows=slice(None)):
    """Slot j + 1 of ``new`` is slot j of ``old`` exactly (rows: the envs that did not reset)."""
    for key in ("rgb", "depth"):
        for j in range(k - 1):
            assert _slot(new, key, j + 1)[rows].tobytes() == _slot(old, key, j)[rows].tobytes()


def _actions(rng, shape):
    a = rng.uniform(-1, 1, shape).astype(np.float32)
    a[..., 0] = np.abs(a[..., 0])  # mostly forward: collisions, so resets happen
    return a


# ----- config and spaces ------------------------------------------------------------------------------

@pytest.mark.parametrize("bad", [0, 5, -1, 1.5, 2.0, True, "2", None])
def test_bad_frame_stack_is_refused_naming_the_field(bad):
    with pytest.raises(ValueError, match="frame_stack"):
        EnvConfig(frame_stack=bad)


@pytest.mark.parametrize("k", [1, 2, 3])
@pytest.mark.parametrize("obs_mode", ["rgb", "depth", "rgbd"])
def test_spaces_carry_k_frames_per_image_key(k, obs_mode):
    obs_space, act_space = make_spaces(EnvConfig(obs_mode=obs_mode, frame_stack=k))
    want = {"rgb": ((64, 64, 3 * k), np.uint8), "depth": ((64, 64, k), np.float32)}
    keys = {"rgb": ["rgb"], "depth": ["depth"], "rgbd": ["depth", "rgb"]}[obs_mode]
    assert sorted(obs_space.spaces) == keys
    for key in keys:
        box = obs_space.spaces[key]
        assert (box.shape, box.dtype) == want[key]
    assert float(obs_space.spaces.get("depth", obs_space.spaces.get("rgb")).high.max()) in (10.0, 255.0)
    assert act_space.shape == (3,)


def test_k1_spaces_and_state_keys_are_the_single_frame_ones():
    """frame_stack = 1 is the paper's observation: the spaces and checkpoint keys are exactly as before."""
    obs_space, _ = make_spaces(EnvConfig())
    assert {k: (b.shape, b.dtype) for k, b in obs_space.spaces.items()} == {
        "rgb": ((64, 64, 3), np.uint8), "depth": ((64, 64, 1), np.float32)}
    env = ScanNavEnv("tiny")
    env.reset(seed=0)
    assert env.task.frames is None
    assert sorted(env.task.state_dict()) == ["css", "ep_terms", "n", "next_css", "rngs", "starts", "task", "world"]
    pv = ProcgenVectorEnv(2, EnvConfig(), ProcgenEnvConfig(pool_size=2))
    pv.reset(seed=0)
    assert sorted(pv.state_dict()) == ["frames", "last_success", "n", "noise", "rngs", "specs", "stream", "tasks"]


# ----- the single env ----------------------------------------------------------------------------------

def _episode(k, steps=14, seed=3):
    """Observations of a seeded noisy episode on the dynamic course (resets included)."""
    env = ScanNavEnv("dynamic", config=EnvConfig(frame_stack=k, noise=NOISY))
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    out = [(obs, True)]
    for a in _actions(rng, (steps, 3)):
        obs, _, term, trunc, _ = env.step(a)
        out.append((obs, False))
        if term or trunc:
            obs, _ = env.reset()
            out.append((obs, True))
    return out


def test_single_env_stack_shifts_resets_fill_and_slot0_is_the_single_frame():
    k = 3
    one, stacked = _episode(1), _episode(k)
    assert len(one) == len(stacked) and sum(r for _, r in one) >= 2  # at least one reset after the first
    prev = None
    for (o1, reset), (ok, _) in zip(one, stacked):
        assert ok["rgb"].shape == (64, 64, 9) and ok["depth"].shape == (64, 64, 3)
        assert _slot(ok, "rgb", 0).tobytes() == o1["rgb"].tobytes()
        assert _slot(ok, "depth", 0).tobytes() == o1["depth"].tobytes()
        if reset:
            _assert_all_slots_equal(ok, k)
        else:
            _assert_shifted(ok, prev, k)
            assert _slot(ok, "depth", 0).tobytes() != _slot(ok, "depth", 1).tobytes()  # noise: frames differ
        prev = ok


def test_single_env_observations_are_not_overwritten_by_later_steps():
    env = ScanNavEnv("tiny", config=EnvConfig(frame_stack=2))
    obs, _ = env.reset(seed=0)
    kept = {k: v.copy() for k, v in obs.items()}
    env.step(np.array([1.0, 0.3, 0.0], np.float32))
    assert all(obs[k].tobytes() == kept[k].tobytes() for k in obs)


def test_gymnasium_check_env_passes_with_a_stack():
    from gymnasium.utils.env_checker import check_env

    env = ScanNavEnv("tiny", config=EnvConfig(frame_stack=2))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=True)


def test_single_env_resume_mid_episode_is_identical():
    cfg = EnvConfig(frame_stack=2, noise=NOISY)
    rng = np.random.default_rng(1)
    acts = np.tile(np.array([0.3, 0.0, 0.0], np.float32), (8, 1)) + rng.uniform(-0.1, 0.1, (8, 3)).astype(np.float32)
    env = ScanNavEnv("dynamic", config=cfg)
    env.reset(seed=4)
    for a in acts[:3]:
        env.step(a)
    state = copy.deepcopy(env.task.state_dict())
    assert state["frame_stack"]["k"] == 2
    other = ScanNavEnv("dynamic", config=cfg)
    other.reset(seed=99)  # another episode entirely, then overwritten by the checkpoint
    other.task.load_state_dict(state)
    for a in acts[3:]:
        o1, r1, *_ = env.step(a)
        o2, r2, *_ = other.step(a)
        assert r1 == r2
        assert all(o1[k].tobytes() == o2[k].tobytes() for k in o1)


def test_a_state_of_another_stack_is_refused():
    env1, env2 = ScanNavEnv("tiny"), ScanNavEnv("tiny", config=EnvConfig(frame_stack=2))
    env1.reset(seed=0)
    env2.reset(seed=0)
    with pytest.raises(ValueError, match="frame_stack = 1"):
        env2.task.load_state_dict(env1.task.state_dict())
    with pytest.raises(ValueError, match="frame_stack = 2"):
        env1.task.load_state_dict(env2.task.state_dict())


# ----- the vector envs ---------------------------------------------------------------------------------

def _check_vector_run(make, k, steps, n, seed):
    """Step a k-frame and a single-frame vector env alike; check the stack against the single frames."""
    venv, ref = make(k), make(1)
    rng = np.random.default_rng(seed)
    obs, _ = venv.reset(seed=seed)
    o1, _ = ref.reset(seed=seed)
    _assert_all_slots_equal(obs, k)
    resets = 0
    for a in _actions(rng, (steps, n, 3)):
        new, _, term, trunc, info = venv.step(a)
        n1, _, term1, trunc1, _ = ref.step(a)
        assert (term == term1).all() and (trunc == trunc1).all()
        for key in ("rgb", "depth"):
            assert _slot(new, key, 0).tobytes() == n1[key].tobytes()
        done = term | trunc
        go_on = np.flatnonzero(~done)
        _assert_shifted(new, obs, k, go_on)
        if done.any():
            resets += int(done.sum())
            _assert_all_slots_equal(new, k, np.flatnonzero(done))  # autoreset: the next episode's first frame
            _assert_shifted(info["final_obs"], obs, k, np.flatnonzero(done))  # the last frame, stacked on
        obs = new
    return venv, resets


def test_vector_env_stack_shifts_and_autoresets_fill():
    make = lambda k: ScanNavVectorEnv("dynamic", num_envs=3, config=EnvConfig(frame_stack=k, noise=NOISY))  # noqa: E731
    _, resets = _check_vector_run(make, 2, 24, 3, 5)
    assert resets >= 2


def test_procgen_fast_path_stack_shifts_and_autoresets_fill():
    pcfg = ProcgenEnvConfig(pool_size=3, refresh_every_episodes=2, noise_randomisation=True)
    make = lambda k: ProcgenVectorEnv(3, EnvConfig(frame_stack=k), pcfg)  # noqa: E731
    _, resets = _check_vector_run(make, 3, 24, 3, 6)
    assert resets >= 2


@pytest.mark.parametrize("kind,stride", [("vector", 1), ("procgen", 1), ("vector", 4)])
def test_vector_resume_mid_episode_is_identical(kind, stride):
    """Also with a strided stack (EnvConfig.frame_stride, tests/test_frame_stride.py): its hidden frames resume too."""
    if kind == "vector":
        make = lambda: ScanNavVectorEnv("dynamic", num_envs=2, config=EnvConfig(  # noqa: E731
            frame_stack=2, frame_stride=stride, noise=NOISY))
    else:
        make = lambda: ProcgenVectorEnv(2, EnvConfig(frame_stack=2), ProcgenEnvConfig(  # noqa: E731
            pool_size=2, noise_randomisation=True))
    rng = np.random.default_rng(2)
    acts = _actions(rng, (14, 2, 3))
    a, b = make(), make()
    a.reset(seed=7)
    for x in acts[:6]:
        a.step(x)
    b.load_state_dict(copy.deepcopy(a.state_dict()))
    for x in acts[6:]:
        oa, ra, *_ = a.step(x)
        ob, rb, *_ = b.step(x)
        assert ra.tobytes() == rb.tobytes()
        assert all(oa[k].tobytes() == ob[k].tobytes() for k in oa)
