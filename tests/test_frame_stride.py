"""Strided frame stacks (``EnvConfig.frame_stride``, beyond the paper): the k stacked frames are s actions apart.

Independent truth: a stride-s stack of k frames must be exactly the slots 0, s, ..., (k-1)s of a plain
(stride 1) stack of (k-1)s + 1 frames flown with the same seeds and actions, which tests/test_frame_stack.py
checks against single-frame envs; and the policy plumbing (run config, ONNX metadata, eval env) must carry
the stride, which no observation space shows.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from scannav import runs
from scannav.agent.inference import _spec_from_run_config, load_policy
from scannav.agent.obs_spec import describe_spec
from scannav.cli import main as cli_main
from scannav.configio import config_to_dict
from scannav.env.config import EnvConfig
from scannav.env.frame_stack import MAX_FRAME_STRIDE, FrameStack
from scannav.env.noise import NoiseConfig
from scannav.env.procgen_env import ProcgenEnvConfig, ProcgenVectorEnv
from scannav.env.vector_env import ScanNavVectorEnv
from scannav.runs import CheckpointError

NOISY = NoiseConfig(enabled=True)  # noise makes every frame distinct


def _pick(obs: dict, k: int, s: int) -> dict:
    """Slots 0, s, ..., (k-1)s of a plain stack (what a stride-s stack of k frames must hold)."""
    slots = np.arange(k) * s
    rgb_ch = (3 * slots[:, None] + np.arange(3)).ravel()
    return {"rgb": obs["rgb"][..., rgb_ch], "depth": obs["depth"][..., slots]}


def _actions(rng, shape):
    a = rng.uniform(-1, 1, shape).astype(np.float32)
    a[..., 0] = np.abs(a[..., 0])  # mostly forward: collisions, so resets happen
    return a


# ----- the history itself -------------------------------------------------------------------------------

@pytest.mark.parametrize("k,s", [(2, 3), (3, 2), (2, 8), (4, 1)])
def test_slots_are_the_frames_s_actions_apart_and_a_restart_fills_the_span(k, s):
    """Frames stamped with their step number: slot j of env i holds the frame j*s steps ago, or the
    episode's first frame where the episode is younger than that."""
    n, steps = 3, 20
    st = FrameStack(n, k, 2, 2, stride=s)
    assert st.span == (k - 1) * s + 1
    start = np.zeros(n, int)  # the step each env's episode began at
    for t in range(steps):
        if t == 7:
            st.restart(1)
            start[1] = t
        if t:
            st.shift()
        st.record(slice(None), np.full((n, 2, 2), t, np.float32), np.full((n, 2, 2, 3), t, np.uint8))
        rgb, depth = st.observation(slice(None))
        assert rgb.shape == (n, 2, 2, 3 * k) and depth.shape == (n, 2, 2, k)
        for i in range(n):
            want = [max(t - j * s, start[i]) for j in range(k)]
            assert depth[i, 0, 0].tolist() == want
            assert rgb[i, 0, 0].tolist() == [w for w in want for _ in range(3)]
    rgb[...] = 255  # observations are copies: the history is not touched
    assert st.observation(0)[0].max() == steps - 1


def test_state_round_trip_and_another_stride_is_refused():
    a, b = FrameStack(2, 2, 2, 2, stride=3), FrameStack(2, 2, 2, 2, stride=3)
    for t in range(5):
        a.shift()
        a.record(slice(None), np.full((2, 2, 2), t, np.float32), np.full((2, 2, 2, 3), t, np.uint8))
    b.load_state_dict(copy.deepcopy(a.state_dict()))
    assert all(x.tobytes() == y.tobytes() for x, y in zip(a.observation(slice(None)), b.observation(slice(None))))
    with pytest.raises(ValueError, match="3 action.*frame_stride is 2"):
        FrameStack(2, 2, 2, 2, stride=2).load_state_dict(a.state_dict())
    with pytest.raises(ValueError, match="1 action.*frame_stride is 3"):
        a.load_state_dict(FrameStack(2, 2, 2, 2).state_dict())
    assert "stride" not in FrameStack(2, 2, 2, 2).state_dict()  # stride 1: the keys older scannav wrote


@pytest.mark.parametrize("bad,match", [(0, "int in"), (MAX_FRAME_STRIDE + 1, "int in"), (True, "int in"),
                                       (2.0, "int in"), (None, "int in")])
def test_bad_stride_is_refused_naming_the_field(bad, match):
    with pytest.raises(ValueError, match=f"EnvConfig.frame_stride must be an {match}"):
        EnvConfig(frame_stack=2, frame_stride=bad)


def test_a_stride_without_a_stack_is_refused():
    with pytest.raises(ValueError, match="frame_stride = 3 needs a frame stack"):
        EnvConfig(frame_stride=3)
    assert EnvConfig().frame_stride == 1 and EnvConfig(frame_stack=2, frame_stride=MAX_FRAME_STRIDE)


# ----- envs: a strided stack is every s-th slot of a plain one ------------------------------------------

def _check_against_plain(make, k, s, steps, n, seed):
    strided, plain = make(k, s), make((k - 1) * s + 1, 1)
    rng = np.random.default_rng(seed)
    obs, _ = strided.reset(seed=seed)
    ref, _ = plain.reset(seed=seed)
    assert all(obs[key].tobytes() == _pick(ref, k, s)[key].tobytes() for key in ("rgb", "depth"))
    resets = 0
    for a in _actions(rng, (steps, n, 3)):
        obs, _, term, trunc, info = strided.step(a)
        ref, _, term1, trunc1, info1 = plain.step(a)
        assert (term == term1).all() and (trunc == trunc1).all()
        want = _pick(ref, k, s)
        for key in ("rgb", "depth"):
            assert obs[key].tobytes() == want[key].tobytes()
        done = np.flatnonzero(term | trunc)
        if len(done):
            resets += len(done)
            final = _pick(info1["final_obs"], k, s)
            for key in ("rgb", "depth"):
                assert info["final_obs"][key][done].tobytes() == final[key][done].tobytes()
    return strided, resets


def test_vector_env_strided_stack_is_every_sth_frame_of_a_plain_stack():
    make = lambda k, s: ScanNavVectorEnv("dynamic", num_envs=3,  # noqa: E731
                                         config=EnvConfig(frame_stack=k, frame_stride=s, noise=NOISY))
    env, resets = _check_against_plain(make, 2, 3, 30, 3, 5)
    assert resets >= 2 and env.single_observation_space["rgb"].shape == (64, 64, 6)


def test_procgen_fast_path_strided_stack_is_every_sth_frame_of_a_plain_stack():
    pcfg = ProcgenEnvConfig(pool_size=3, refresh_every_episodes=2, noise_randomisation=True)
    make = lambda k, s: ProcgenVectorEnv(3, EnvConfig(frame_stack=k, frame_stride=s), pcfg)  # noqa: E731
    _, resets = _check_against_plain(make, 2, 2, 30, 3, 6)
    assert resets >= 2


def test_a_state_of_another_stride_is_refused():
    """(A strided env resumes bit-identically: tests/test_frame_stack.py's resume test, stride 4.)"""
    make = lambda s: ScanNavVectorEnv("dynamic", num_envs=2,  # noqa: E731
                                      config=EnvConfig(frame_stack=2, frame_stride=s, noise=NOISY))
    a, c = make(4), make(2)
    a.reset(seed=7)
    c.reset(seed=7)
    for x in _actions(np.random.default_rng(2), (3, 2, 3)):
        a.step(x)
    with pytest.raises(ValueError, match="frame_stride"):
        c.load_state_dict(a.state_dict())


# ----- policies: the stride travels in run configs, exports and eval envs -------------------------------

def test_run_config_gives_the_spec_its_stride():
    env = config_to_dict(EnvConfig(frame_stack=2, frame_stride=3))
    spec = _spec_from_run_config({"env": env})
    assert (spec.frame_stack, spec.frame_stride) == (2, 3) and "2 frames 3 actions apart" in spec.describe()
    both = _spec_from_run_config({"env": env, "observation_space": describe_spec(spec)})
    assert both == spec and describe_spec(spec)["frame_stride"] == 3
    plain = _spec_from_run_config({"env": config_to_dict(EnvConfig(frame_stack=2))})
    assert plain.frame_stride == 1 and "frame_stride" not in describe_spec(plain)
    with pytest.raises(CheckpointError, match="env.frame_stride must be an int"):
        _spec_from_run_config({"env": {**env, "frame_stride": 0}})
    with pytest.raises(CheckpointError, match="frame_stride = 3 needs a frame stack"):
        _spec_from_run_config({"env": {**env, "frame_stack": 1}})


def test_cli_train_strided_run_exports_and_evals_with_its_stride(tmp_path, capsys):
    from scannav.agent.onnx_policy import read_onnx_metadata
    from scannav.eval.evaluate import policy_env_config

    rd = str(tmp_path / "runs")
    base = ["train", "--course", "tiny", "--obs", "rgbd", "--envs", "2", "--horizon", "8", "--threads", "1",
            "--no-progress", "--total-steps", "16", "--runs-dir", rd]
    assert cli_main([*base, "--name", "st", "--frame-stack", "2", "--frame-stride", "3"]) == 0, \
        capsys.readouterr().err
    run = tmp_path / "runs" / "st"
    assert runs.read_run_config(run)["env"]["frame_stride"] == 3
    pol = load_policy(run)
    assert (pol.spec.frame_stack, pol.spec.frame_stride) == (2, 3)
    assert policy_env_config(pol).frame_stride == 3
    out = tmp_path / "st.onnx"
    assert cli_main(["export", str(run), "--out", str(out)]) == 0
    assert read_onnx_metadata(out)["frame_stride"] == 3
    onx = load_policy(out)
    assert onx.frame_stride == 3 and onx.spec.frame_stride == 3 and policy_env_config(onx).frame_stride == 3
    assert cli_main(["eval", str(out), "--episodes", "1", "--max-steps", "5", "--out", str(tmp_path / "ev")]) == 0
    assert runs.read_run_config(run)["env"]["frame_stride"] == 3
    capsys.readouterr()
    assert cli_main([*base, "--name", "x", "--frame-stride", "3"]) == 2
    assert "--frame-stride needs --frame-stack K with K >= 2" in capsys.readouterr().err
    assert cli_main([*base, "--name", "y", "--frame-stack", "2", "--frame-stride", "9"]) == 2
    assert "--frame-stride: EnvConfig.frame_stride must be an int in [1, 8], got 9" in capsys.readouterr().err
    assert cli_main(["train", "--resume", "--frame-stride", "2", "--name", "st", "--runs-dir", rd]) == 2
    assert "--frame-stride" in capsys.readouterr().err and runs.read_run_config(run)["env"]["frame_stride"] == 3
    assert not (tmp_path / "runs" / "x").exists() and not (tmp_path / "runs" / "y").exists()
