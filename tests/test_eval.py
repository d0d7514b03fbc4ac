"""Evaluation and visualisation: success rates of scripted policies with known outcomes, the table builder,
policy loading/acting (scannav.agent.inference), learning curves and videos (figure files: test_cli_eval)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from gymnasium import spaces

from scannav import runs
from scannav.agent.config import NetworkConfig, TrainConfig
from scannav.agent.inference import load_policy, load_policy_fn, random_init_policy
from scannav.agent.obs_spec import describe_observation_space, spec_from_space
from scannav.agent.networks import ActorCritic
from scannav.env import rewards as R
from scannav.eval import learning_curves as LC
from scannav.eval.episodes import EpisodeRecord, oracle_policy
from scannav.eval.evaluate import (evaluate, make_eval_env, results_json, results_markdown, staged_output,
                                   summarize)
from scannav.eval.scripted import ConstantPolicy
from scannav.runs import CheckpointError

NET = NetworkConfig(conv1_channels=4, conv2_channels=8, hidden_units=32)


def _space(obs_mode="depth", hw=(64, 64), max_range_m=10.0) -> spaces.Dict:
    sp = {}
    if obs_mode in ("rgb", "rgbd"):
        sp["rgb"] = spaces.Box(0, 255, (*hw, 3), np.uint8)
    if obs_mode in ("depth", "rgbd"):
        sp["depth"] = spaces.Box(0.0, np.float32(max_range_m), (*hw, 1), np.float32)
    return spaces.Dict(sp)


ACT = spaces.Box(-1.0, 1.0, (3,), np.float32)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


# ----------------------------------------------------------------------------- success rates

@pytest.mark.parametrize("course", ["corridor", "tiny"])
def test_oracle_route_follower_succeeds_every_time(course):
    env = make_eval_env(course, obs_mode="depth")
    res, recs = evaluate(env, oracle_policy(env), episodes=3, seed=0, controller="oracle", keep_records=3)
    assert res.success_rate == 1.0 and res.crash_rate == 0.0 and res.timeout_rate == 0.0
    assert res.mean_terms["goal"] == pytest.approx(5.0)
    dt = env.cfg.world.flight.action_period_s
    assert res.mean_time_to_goal_s == pytest.approx(np.mean([r.length for r in recs]) * dt)
    # Every episode starts from the course start (paper: "starting from the beginning of the environment").
    lo, hi = np.asarray(env.course.start.region.lo_m), np.asarray(env.course.start.region.hi_m)
    for r in recs:
        assert (r.path_world_m[0] >= lo - 1e-9).all() and (r.path_world_m[0] <= hi + 1e-9).all()


def test_full_gas_turning_into_a_wall_never_succeeds():
    env = make_eval_env("tiny", obs_mode="depth")
    pol = ConstantPolicy([1.0, 1.0, 0.0])      # full gas while turning left: circles into the side wall
    res, recs = evaluate(env, lambda o, i: pol.act(o), episodes=3, seed=0, keep_records=3)
    assert res.success_rate == 0.0
    assert all(r.crash or r.collision for r in recs) and res.timeout_rate == 0.0
    assert res.mean_terms["goal"] == 0.0


def test_failure_sites_say_where_failed_episodes_ended():
    """Fly the corridor straight to x = 5 m, then turn hard left into the side wall (y = 1.5 m): every
    episode must end in area1 (x < 6 m) 4-6 m along the route (it starts at x = 1 m), beside the wall."""
    from scannav.eval.evaluate import failure_sites, failure_sites_markdown

    env = make_eval_env("corridor", obs_mode="depth")

    def turn_at_5m(obs, info):
        x = env.task.world.pos_world_m[0, 0]
        return np.array([1.0, 1.0 if x > 5.0 else 0.0, 0.0], dtype=np.float32)

    res, _ = evaluate(env, turn_at_5m, episodes=3, seed=0)
    assert res.success_rate == 0.0
    for e in res.per_episode:
        x, y, _ = e["end_pos_world_m"]
        assert 5.0 < x < 6.0 and y > 0.9, e["end_pos_world_m"]
        assert e["end_route_s_m"] == pytest.approx(x - 1.0) and e["end_area"] == "area1"
    sites = failure_sites(res)
    assert sum(n for _, n in sites) == 3 and all(k.endswith("(area1)") for k, _ in sites)
    assert {k for k, _ in sites} <= {"s 4-6 m (area1)"}
    assert "corridor / policy: 3 failed; s 4-6 m (area1): 3" in failure_sites_markdown([res])
    # A clean run has no failure sites, and no section.
    ok, _ = evaluate(env, oracle_policy(env), episodes=2, seed=0)
    assert failure_sites(ok) == [] and failure_sites_markdown([ok]) == ""
    with pytest.raises(ValueError, match="bin_m"):
        failure_sites(res, bin_m=0.0)


def test_evaluate_requires_course_start():
    from dataclasses import replace

    env = make_eval_env("tiny", obs_mode="depth")
    env.cfg = replace(env.cfg, start=replace(env.cfg.start, mode="RSP"))
    with pytest.raises(ValueError, match="course start"):
        evaluate(env, oracle_policy(env), episodes=1)


# ----------------------------------------------------------------------------- table builder

def _rec(success, crash, collision, ret, length, terms, path_m=10.0):
    return EpisodeRecord(np.zeros((length + 1, 3)), np.zeros(length + 1), dict(terms), ret, length, success, crash,
                         collision, False, path_m, length * 0.5 if success else None)


def test_summarize_by_hand_and_markdown_rows():
    t_ok = {"collision": 0.0, "area": 2.0, "goal": 5.0, "motivation": 1.0}
    t_bad = {"collision": -1.0, "area": 1.0, "goal": 0.0, "motivation": 0.5}
    recs = [_rec(True, False, False, 8.0, 20, t_ok, 12.0), _rec(False, True, False, 0.5, 10, t_bad, 5.0),
            _rec(False, False, True, 0.5, 6, t_bad, 3.0), _rec(True, False, True, 8.0, 30, t_ok, 14.0)]
    r = summarize("static", "scan", recs, seed=7)
    assert r.success_rate == 0.5 and r.crash_rate == 0.25 and r.collision_rate == 0.5
    assert r.mean_return == pytest.approx(17.0 / 4)
    assert r.mean_terms == pytest.approx({"collision": -0.5, "area": 1.5, "goal": 2.5, "motivation": 0.75})
    assert r.mean_path_length_m == pytest.approx(8.5) and r.mean_steps == pytest.approx(16.5)
    assert r.mean_time_to_goal_s == pytest.approx((10.0 + 15.0) / 2)
    assert [e["seed"] for e in r.per_episode] == [7, 8, 9, 10]
    r2 = summarize("dynamic", "scan", recs[1:3])
    md = results_markdown([r, r2]).strip().splitlines()
    assert len(md) == 4 and md[2].startswith("| static | scan | 4 | 50% | 25% | 50% |")
    assert md[3].startswith("| dynamic |") and md[3].rstrip().endswith("| - |")       # no success: no time to goal
    assert md[0].count("|") == md[2].count("|") == md[3].count("|")
    js = json.loads(json.dumps(results_json([r, r2])))
    assert [x["course"] for x in js["results"]] == ["static", "dynamic"]


def test_success_with_ground_truth_crash_is_refused():
    t = {"collision": 0.0, "area": 0.0, "goal": 5.0, "motivation": 0.0}
    with pytest.raises(ValueError, match="ground-truth crash"):
        summarize("static", "x", [_rec(True, True, False, 5.0, 3, t)])
    ok = summarize("static", "x", [_rec(True, False, False, 5.0, 3, t)])
    ok.per_episode[0]["crash"] = True
    with pytest.raises(ValueError, match="ground-truth crash"):
        results_markdown([ok])


def test_staged_output_moves_on_success_and_leaves_nothing_on_error(tmp_path):
    import os
    import tempfile

    from scannav.eval.evaluate import file_mode

    dest = tmp_path / "out" / "eval"
    with staged_output(dest) as tmp:
        (tmp / "a.txt").write_text("a")
        fd, name = tempfile.mkstemp(dir=tmp)          # mkstemp makes 0600 files (as save_figure does)
        os.close(fd)
        os.replace(name, tmp / "fig.png")
    assert (dest / "a.txt").read_text() == "a"
    assert (dest / "fig.png").stat().st_mode & 0o777 == file_mode()
    with pytest.raises(RuntimeError):
        with staged_output(tmp_path / "out" / "other") as tmp:
            (tmp / "b.txt").write_text("b")
            raise RuntimeError("boom")
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["eval"]


# ----------------------------------------------------------------------------- inference

def test_random_init_policy_acts_deterministically_and_stochastically():
    sp = _space("rgbd", (32, 32))
    pol = random_init_policy(sp, ACT, seed=1, network=NET)
    again = random_init_policy(sp, ACT, seed=1, network=NET)
    rng = np.random.default_rng(0)
    obs = {"rgb": rng.integers(0, 256, (32, 32, 3), dtype=np.uint8),
           "depth": rng.uniform(0, 10, (32, 32, 1)).astype(np.float32)}
    a = pol.act(obs)
    assert a.shape == (3,) and a.dtype == np.float32 and np.all(np.abs(a) <= 1)
    np.testing.assert_array_equal(a, again.act(obs))                       # same seed, same weights
    with torch.no_grad():
        mean = pol.model.policy({"rgb": torch.from_numpy(obs["rgb"][None]),
                                 "depth": torch.from_numpy(obs["depth"][None])})[0].numpy()
        std = pol.model.policy.log_std.exp().numpy()
    np.testing.assert_allclose(a, np.clip(mean, -1, 1), atol=1e-6)        # deterministic = the Gaussian mean
    noise = np.random.default_rng(5).standard_normal((1, 3)).astype(np.float32)[0]
    s = pol.act(obs, deterministic=False, rng=np.random.default_rng(5))
    np.testing.assert_allclose(s, np.clip(mean + std * noise, -1, 1), atol=1e-6)
    batch = pol.act_batch({k: np.stack([v, v]) for k, v in obs.items()})
    np.testing.assert_allclose(batch, np.stack([a, a]), atol=1e-6)
    with pytest.raises(ValueError, match="rng"):
        pol.act(obs, deterministic=False)
    with pytest.raises(ValueError, match="shape"):
        pol.act({"rgb": obs["rgb"][:16], "depth": obs["depth"]})
    with pytest.raises(ValueError, match="lacks key 'rgb'"):
        pol.act({"depth": obs["depth"]})


def _save(path, model, run_config=None):
    return runs.save_checkpoint(path, {
        "train_config": TrainConfig(network=NET).to_dict(), "run_config": run_config or {},
        "model": model.state_dict(), "optimizer": {}, "kl_beta": 1.0,
        "counters": {"update": 3, "global_step": 96, "episodes": 4}, "rng": {}, "rollout": {}, "extra": {}})


def test_load_policy_from_file_and_run_folder(tmp_path):
    sp = _space("depth", (64, 64), 10.0)
    torch.manual_seed(0)
    model = ActorCritic(sp, ACT, NET)
    ck = _save(tmp_path / "run1" / "checkpoints" / runs.checkpoint_name(3), model)
    obs = {"depth": np.random.default_rng(1).uniform(0, 10, (64, 64, 1)).astype(np.float32)}
    with torch.no_grad():
        want = model.clip_action(model.policy({"depth": torch.from_numpy(obs["depth"][None])}))[0].numpy()
    for src in (ck, tmp_path / "run1", tmp_path / "run1" / "checkpoints"):
        pol = load_policy(src)
        np.testing.assert_allclose(pol.act(obs), want, atol=1e-6)
        assert pol.name == "run1" and pol.counters["global_step"] == 96
    # Weights-only checkpoint: keys from the input channels, range from the depth-scale buffer.
    assert pol.spec.keys == ("depth",) and pol.spec.max_range_m == pytest.approx(10.0) and pol.spec.height_px is None
    pol.check_compatible(sp)
    # With the observation space in the run config the exact size is known.
    _save(tmp_path / "run2" / "checkpoints" / runs.checkpoint_name(1), model,
          {"observation_space": describe_observation_space(sp)})
    assert load_policy(tmp_path / "run2").spec == spec_from_space(sp)


def test_incompatible_and_missing_checkpoints_give_clear_errors(tmp_path):
    sp = _space("depth", (64, 64), 10.0)
    ck = _save(tmp_path / "r" / "checkpoints" / runs.checkpoint_name(1), ActorCritic(sp, ACT, NET),
               {"observation_space": describe_observation_space(sp)})
    pol = load_policy(ck)
    with pytest.raises(CheckpointError, match="keys differ"):
        pol.check_compatible(_space("rgbd", (64, 64)))                # depth-only policy on an RGB-D env
    pol.check_compatible(_space("rgbd", (64, 64)), allow_extra_keys=True)  # ... unless it is fed only depth
    with pytest.raises(CheckpointError, match="resolution"):
        pol.check_compatible(_space("depth", (32, 32)))
    with pytest.raises(CheckpointError, match="depth range"):
        pol.check_compatible(_space("depth", (64, 64), 5.0))
    weights_only = load_policy(_save(tmp_path / "w.pt", ActorCritic(sp, ACT, NET)))
    with pytest.raises(CheckpointError, match="resolution"):
        weights_only.check_compatible(_space("depth", (32, 32)))
    with pytest.raises(CheckpointError, match="no such run folder or checkpoint"):
        load_policy(tmp_path / "nope")
    (tmp_path / "empty_run").mkdir()
    with pytest.raises(CheckpointError, match="no checkpoints"):
        load_policy(tmp_path / "empty_run")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="junk.pt"):
        load_policy(tmp_path / "junk.pt")
    env = make_eval_env("tiny", obs_mode="rgbd")
    with pytest.raises(CheckpointError, match="obs_mode 'depth' vs 'rgbd'"):
        load_policy_fn(ck, env)


# ----------------------------------------------------------------------------- learning curves

def test_rolling_mean_matches_brute_force():
    x = np.random.default_rng(2).normal(size=57)
    for w in (1, 4, 10, 100):
        want = [x[max(0, i - w + 1): i + 1].mean() for i in range(len(x))]
        np.testing.assert_allclose(LC.rolling_mean(x, w), want, atol=1e-12)
    with pytest.raises(ValueError):
        LC.rolling_mean(x, 0)


def _write_run(folder, steps, returns, success):
    folder.mkdir(parents=True)
    log = runs.EpisodeLog(folder / "episodes.csv", R.TERMS)
    log.append({"global_step": int(s), "env_index": 0, "return": float(r), "length": 10 + k,
                **{f"reward_{t}": float(r) / 4 for t in R.TERMS}, "success": bool(ok), "crash": not ok,
                "collision": False, "start_kind": "D"} for k, (s, r, ok) in enumerate(zip(steps, returns, success)))
    return folder


def test_learning_curves_series_and_band(tmp_path):
    steps = np.arange(1, 41) * 50
    a = LC.read_run(_write_run(tmp_path / "seed0", steps, np.full(40, 1.0), np.arange(40) % 2))
    b = LC.read_run(_write_run(tmp_path / "seed1", steps + 7, np.full(40, 3.0), np.ones(40)))
    assert a.terms == list(R.TERMS) and a.metrics["length"][3] == 13
    fig, axes = LC.learning_curves_figure([a], window=5)
    assert list(axes) == ["return"] + [f"reward_{t}" for t in R.TERMS] + ["success", "length"]
    assert all(len(ax.lines) == 2 and len(ax.collections) == 0 for ax in axes.values())  # raw + smoothed
    fig2, axes2 = LC.learning_curves_figure([a, b], window=5)
    assert all(len(ax.lines) == 5 and len(ax.collections) == 1 for ax in axes2.values())  # + mean line and band
    x, m, s = LC.shared_band([a, b], "return", 5)
    assert x[0] == 57 and x[-1] == 2000                                  # only the step range both runs cover
    np.testing.assert_allclose(m, 2.0) and np.testing.assert_allclose(s, 1.0)
    import matplotlib.pyplot as plt

    plt.close(fig)
    plt.close(fig2)            # the PNG itself is checked by the `scannav plot` test


def test_episodes_csv_errors(tmp_path):
    with pytest.raises(ValueError, match="no such episodes file"):
        LC.read_episodes_csv(tmp_path / "missing.csv")
    (tmp_path / "bad.csv").write_text("global_step,return\n1,2\n")
    with pytest.raises(ValueError, match="missing column"):
        LC.read_episodes_csv(tmp_path / "bad.csv")
    runs.EpisodeLog(tmp_path / "empty.csv", R.TERMS)
    with pytest.raises(ValueError, match="no episodes logged yet"):
        LC.read_episodes_csv(tmp_path / "empty.csv")


# ----------------------------------------------------------------------------- trajectories and video

def test_video_frames_and_files(tmp_path):
    from scannav.eval.video import compose_frame, episode_frames, fly_and_capture, write_video

    env = make_eval_env("tiny", obs_mode="rgbd", render_mode="rgb_array")
    cap = fly_and_capture(env, oracle_policy(env), seed=0)
    assert len(cap.top_views) == len(cap.record.frames) == cap.record.length + 1
    frames = episode_frames(cap, env.cfg.world.camera.max_range_m)
    h, w, _ = frames[0].shape
    assert h % 16 == 0 and w % 16 == 0 and all(f.shape == frames[0].shape for f in frames)
    # The RGB panel shows the onboard frame (nearest-neighbour x4), the text strip is not empty.
    rgb0 = cap.record.frames[0][0]
    np.testing.assert_array_equal(frames[0][100:104, 60:64], np.repeat(np.repeat(rgb0[25:26, 15:16], 4, 0), 4, 1))
    assert frames[-1][256:, :, :].std() > 5
    assert not np.array_equal(frames[0], frames[-1])
    blank = compose_frame(None, None, cap.top_views[0], ["x"], 10.0)
    assert blank.shape[0] == h
    mp4 = write_video(frames, tmp_path / "ep.mp4", fps=4)
    import imageio.v2 as imageio

    with imageio.get_reader(mp4) as rd:
        first = rd.get_data(0)
        n = sum(1 for _ in rd)
    assert n == len(frames) and first.shape == frames[0].shape and first.std() > 5
    with pytest.raises(ValueError, match="format"):
        write_video(frames, tmp_path / "ep.avi")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ep.mp4"]          # GIFs: see test_cli_eval


def test_single_env_threads_sets_one_torch_and_one_numba_thread():
    """Batch-1 commands (eval, play, watch, report, demo) run single-threaded (scannav.threads)."""
    import numba

    from scannav.threads import single_env_threads

    torch.set_num_threads(2)
    numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
    single_env_threads()
    assert torch.get_num_threads() == 1 and numba.get_num_threads() == 1
