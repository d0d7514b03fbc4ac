"""The Ray backend (agent/ray_backend.py) against the local backend: equivalence, order, faults, the CLI.

One Ray instance for the module: ``ray.init(num_cpus=2, include_dashboard=False)`` (about 5-10 s to
start on the 2-core machine), with a throw-away auth token (tests/ray_helpers.py). Worker actors reserve 0.5 CPU each so that two fit.

The equivalence tests follow Tianshou's ``test/base/test_env.py`` (the same seeded envs stepped by
two vector-env backends give equal arrays): one Ray worker with K envs and the local collector with K
envs, the same seeds and the same model yield identical rollouts, episodes, CSS tables and env
states, and two PPO updates give identical weights.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import ray
import torch

from scannav import runs
from scannav.agent.config import PPOConfig, RayConfig, TrainConfig
from scannav.agent.networks import ActorCritic
from scannav.agent.ray_backend import RayRolloutCollector
from scannav.agent.rollout import RolloutCollector
from scannav.agent.trainer import Trainer
from scannav.cli import main
from scannav.env.config import EnvConfig
from scannav.reproduce.train import make_envs

from ray_helpers import throwaway_token


@pytest.fixture(scope="module")
def ray_local():
    """A local Ray instance with 2 CPUs for the whole module (its address for subprocesses)."""
    with throwaway_token():
        ctx = ray.init(num_cpus=2, include_dashboard=False)
        yield ctx.address_info["address"]
        ray.shutdown()


def _cfg(**ppo) -> TrainConfig:
    return TrainConfig(seed=5, total_env_steps=10**6, torch_threads=1,
                       ppo=PPOConfig(horizon_steps=ppo.pop("horizon_steps", 24), update_epochs=1, num_minibatches=2,
                                     **ppo))


def _equal(a, b, path="") -> None:
    """Assert two nested structures of arrays/tensors/scalars are exactly equal."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), f"{path}: keys {set(a) ^ set(b)}"
        for k in a:
            _equal(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _equal(x, y, f"{path}[{i}]")
    elif isinstance(a, torch.Tensor):
        assert torch.equal(a, b), path
    elif isinstance(a, np.ndarray):
        assert a.dtype == np.asarray(b).dtype and np.array_equal(a, b), path
    else:
        assert a == b or (a != a and b != b), f"{path}: {a!r} != {b!r}"


def _rollout_dict(r) -> dict:
    return {f.name: getattr(r, f.name) for f in dataclasses.fields(r)}


@pytest.mark.parametrize("mode", ["horizon", "episode"])
def test_one_worker_rollouts_equal_local(ray_local, mode):
    cfg = _cfg(rollout_mode=mode)
    env_cfg = EnvConfig(obs_mode="rgbd")  # uint8 RGB and float32 depth both travel
    venv, save_fn, _ = make_envs("tiny", env_cfg, 2)
    local = RolloutCollector(venv, cfg.reward_terms, cfg.ppo.gamma, False)
    remote = RayRolloutCollector("tiny", env_cfg, cfg, RayConfig(workers=1, envs_per_worker=2, worker_cpus=0.5))
    try:
        torch.manual_seed(0)
        model = ActorCritic(venv.single_observation_space, venv.single_action_space, cfg.network)
        rng_l, rng_r = np.random.default_rng(1), np.random.default_rng(1)
        horizon = 24 if mode == "horizon" else None
        if mode == "horizon":
            local.reset(7)
            remote.reset(7)
        for _ in range(2):
            rl, el = local.collect(model, rng_l, horizon)
            rr, er = remote.collect(model, rng_r, horizon)
            _equal(_rollout_dict(rl), _rollout_dict(rr))
            assert el == er
            assert local.global_step == remote.global_step
            assert rng_l.bit_generator.state == rng_r.bit_generator.state
        assert sum(len(e) for e in (el,)) >= 0
        # The one CSS table of the driver is the local envs' table; the worker's envs are where the local ones are.
        np.testing.assert_array_equal(venv.css_table.values(), remote.css.values())
        assert venv.css_table.counts().sum() > 0, "no CSS outcome was merged: the test would prove nothing"
        _equal(save_fn()["env_state"], remote.extra_state()["env_states"][0])
        _equal(local.state_dict(), remote.state_dict()["workers"][0])
    finally:
        remote.close()


@pytest.mark.parametrize("normalize_reward", [False, True])
def test_two_updates_give_identical_weights(ray_local, normalize_reward):
    cfg = _cfg(normalize_reward=normalize_reward)
    env_cfg = EnvConfig(obs_mode="depth")
    venv, _, _ = make_envs("tiny", env_cfg, 2)
    local = Trainer(venv, cfg)
    col = RayRolloutCollector("tiny", env_cfg, cfg, RayConfig(workers=1, envs_per_worker=2, worker_cpus=0.5))
    try:
        remote = Trainer(None, cfg, collector=col)
        sl, sr = local.train(num_updates=2), remote.train(num_updates=2)
        assert sl == sr
        _equal(local.model.state_dict(), remote.model.state_dict())
        _equal(local.optimizer.state_dict(), remote.optimizer.state_dict())
        assert (local.global_step, local.episodes, local.kl_beta) == (remote.global_step, remote.episodes, remote.kl_beta)
        assert local.rng.bit_generator.state == remote.rng.bit_generator.state
    finally:
        col.close()


def _snapshot(col: RayRolloutCollector, rng: np.random.Generator):
    return col.state_dict(), col.extra_state(), rng.bit_generator.state, col.css.state_dict()


def _restore(col: RayRolloutCollector, rng: np.random.Generator, snap) -> None:
    state, extra, rng_state, _ = snap
    assert col.load_extra_state(extra)
    col.load_state_dict(state, env_restored=True)
    rng.bit_generator.state = rng_state


@pytest.fixture(scope="class")
def two_workers(ray_local):
    """Two workers of 2 envs each on the tiny course (depth), reset and one rollout in (stopped after the class,
    so that later tests have the CPUs)."""
    cfg = _cfg(horizon_steps=16)
    env_cfg = EnvConfig(obs_mode="depth")
    col = RayRolloutCollector("tiny", env_cfg, cfg, RayConfig(workers=2, envs_per_worker=2, worker_cpus=0.5))
    torch.manual_seed(0)
    model = ActorCritic(col.single_observation_space, col.single_action_space, cfg.network)
    rng = np.random.default_rng(2)
    col.reset(11)
    col.collect(model, rng, 16)
    yield col, model, rng
    col.close()


class TestTwoWorkers:
    """Two workers: merge order, and a worker lost mid-rollout."""

    def test_two_workers_merge_in_worker_order_whoever_finishes_first(self, two_workers):
        col, model, rng = two_workers
        snap = _snapshot(col, rng)
        ref, ref_eps = col.collect(model, rng, 16)
        ref_state = col.state_dict()
        assert ref.rewards.shape == (16, 4)
        # The two workers' envs fly different episodes (seeds 11 + i*K + j).
        assert not np.array_equal(ref.obs["depth"][:, :2], ref.obs["depth"][:, 2:])
        assert all(0 <= e.env_index < 4 for e in ref_eps)
        _restore(col, rng, snap)
        col.pause_s[0] = 1.5  # worker 1 now finishes first
        again, eps = col.collect(model, rng, 16)
        _equal(_rollout_dict(ref), _rollout_dict(again))
        assert eps == ref_eps
        _equal(ref_state, col.state_dict())

    @pytest.mark.parametrize("how", ["ray.kill", "SIGKILL"])
    def test_worker_killed_mid_rollout_is_restarted_and_rollout_collected_again(self, two_workers, how):
        col, model, rng = two_workers
        snap = _snapshot(col, rng)
        ref, ref_eps = col.collect(model, rng, 16)
        ref_css = col.css.state_dict()
        _restore(col, rng, snap)
        col.css.load_state_dict(snap[3])
        victim, pid = col.workers[1], col.worker_info[1]["pid"]
        restarts = col.restarts

        def kill():
            time.sleep(1.0)  # worker 1 is inside its rollout (it sleeps 4 s at its start)
            if how == "ray.kill":
                ray.kill(victim)
            else:
                os.kill(pid, signal.SIGKILL)

        col.pause_s[1] = 4.0
        killer = threading.Thread(target=kill)
        killer.start()
        again, eps = col.collect(model, rng, 16)
        killer.join()
        assert col.restarts == restarts + 1
        assert col.worker_info[1]["pid"] != pid
        _equal(_rollout_dict(ref), _rollout_dict(again))
        assert eps == ref_eps
        _equal(ref_css, col.css.state_dict())
        col.collect(model, rng, 16)  # and training goes on with the new worker

    def test_episode_mode_pads_the_shorter_workers_and_learns(self, two_workers):
        col, model, rng = two_workers
        r, eps = col.collect(model, rng, None)  # one whole episode per env; workers end at different steps
        t = r.valid.shape[0]
        assert r.valid.shape == (t, 4) and len(eps) == 4 and sorted(e.env_index for e in eps) == [0, 1, 2, 3]
        done = r.terminated | r.truncated
        for j in range(4):
            last = np.flatnonzero(r.valid[:, j])[-1]
            assert done[last, j] and r.valid[: last + 1, j].all() and not r.valid[last + 1:, j].any()
        batch = r.to_batch(0.99, 0.95)
        assert batch.size == int(r.valid.sum())
        assert max(e.global_step for e in eps) <= col.global_step


def test_too_many_workers_for_the_cluster_is_a_clear_error(ray_local):
    with pytest.raises(ValueError, match="never be scheduled"):
        RayRolloutCollector("tiny", EnvConfig(obs_mode="depth"), _cfg(), RayConfig(workers=3, envs_per_worker=1))


ARGS = ["--course", "tiny", "--obs", "depth", "--horizon", "16", "--threads", "1", "--no-progress"]


def test_cli_ray_run_resumes_on_ray_and_locally(ray_local, tmp_path, capsys):
    rd = str(tmp_path)
    ray_args = ["--backend", "ray", "--workers", "2", "--envs-per-worker", "1", "--worker-cpus", "0.5"]
    assert main(["train", *ARGS, *ray_args, "--total-steps", "64", "--name", "r", "--runs-dir", rd]) == 0
    run = tmp_path / "r"
    cfg = runs.read_run_config(run)
    assert cfg["backend"] == {"name": "ray", "workers": 2, "envs_per_worker": 1, "worker_cpus": 0.5,
                              "worker_threads": 1} and cfg["num_envs"] == 2
    data = runs.load_checkpoint(runs.latest_checkpoint(run))
    assert data["counters"]["global_step"] == 64 and len(data["extra"]["env_states"]) == 2
    assert any((run / "tb").iterdir()) and (run / "episodes.csv").is_file()
    # --resume continues on the run's own backend and layout ...
    assert main(["train", "--resume", "--total-steps", "96", "--name", "r", "--runs-dir", rd, "--no-progress"]) == 0
    assert runs.load_checkpoint(runs.latest_checkpoint(run))["counters"]["global_step"] == 96
    # ... and on the local backend, with fresh episodes.
    with pytest.warns(UserWarning, match="fresh episodes"):
        assert main(["train", "--resume", "--backend", "local", "--total-steps", "128", "--name", "r",
                     "--runs-dir", rd, "--no-progress"]) == 0
    data = runs.load_checkpoint(runs.latest_checkpoint(run))
    assert data["counters"]["global_step"] == 128 and "env_state" in data["extra"]
    assert runs.read_run_config(run)["backend"] == {"name": "local"}
    rows = (run / "episodes.csv").read_text().splitlines()
    steps = [int(r.split(",")[0]) for r in rows[1:]]
    assert steps == sorted(steps) and all(s <= 128 for s in steps)
    # Ray options without --backend ray are refused.
    assert main(["train", *ARGS, "--workers", "2", "--name", "x", "--runs-dir", rd]) == 2
    assert "need --backend ray" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = capsys.readouterr().out
    for opt in ("--backend", "--workers", "--envs-per-worker", "--address", "--worker-cpus", "--worker-threads",
                "--device", "--amp"):
        assert opt in text, opt


def _pids_alive(pids) -> list[int]:
    alive = []
    for p in pids:
        try:
            os.kill(p, 0)
            alive.append(p)
        except ProcessLookupError:
            pass
    return alive


def _wait_gone(pids, timeout=60.0) -> list[int]:
    deadline = time.time() + timeout
    while _pids_alive(pids) and time.time() < deadline:
        time.sleep(0.5)
    return _pids_alive(pids)


def _worker_pids(text: str) -> list[int]:
    line = next(ln for ln in text.splitlines() if ln.startswith("ray backend:") and "pids" in ln)
    return [int(p) for p in line.split("pids [")[1].split("]")[0].split(",")]


@pytest.mark.slow
def test_driver_sigkill_then_resume_matches_an_uninterrupted_local_run(ray_local, tmp_path):
    """kill -9 of the driver: its workers go with it; --resume from the last checkpoint finishes the run, and
    the result is the bits of an uninterrupted local run with the same envs and seeds."""
    common = [*ARGS, "--envs", "2", "--checkpoint-every", "1", "--runs-dir", str(tmp_path)]
    ray_args = ["--backend", "ray", "--workers", "1", "--envs-per-worker", "2", "--worker-cpus", "0.5",
                "--address", ray_local]
    cmd = [sys.executable, "-m", "scannav", "train", *common, *ray_args, "--total-steps", "100000", "--name", "k"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    ckdir, out = tmp_path / "k" / "checkpoints", []
    reader = threading.Thread(target=lambda: out.extend(proc.stdout), daemon=True)
    reader.start()
    deadline = time.time() + 300
    while time.time() < deadline and len(runs.list_checkpoints(tmp_path / "k")) < 2:
        if proc.poll() is not None:
            pytest.fail("train exited early: " + "".join(out))
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    reader.join(timeout=10)
    pids = _worker_pids("".join(out))
    assert not _wait_gone(pids), "the killed driver's workers are still running"
    last = runs.load_checkpoint(runs.latest_checkpoint(tmp_path / "k"))["counters"]["global_step"]
    total = last + 64
    res = subprocess.run([sys.executable, "-m", "scannav", "train", "--resume", "--address", ray_local,
                          "--total-steps", str(total), "--name", "k", "--runs-dir",
                          str(tmp_path), "--no-progress"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    assert not _wait_gone(_worker_pids(res.stderr)), "a finished run left workers running"
    assert main(["train", *common, "--total-steps", str(total), "--name", "local"]) == 0
    a = runs.load_checkpoint(runs.latest_checkpoint(tmp_path / "k"))
    b = runs.load_checkpoint(runs.latest_checkpoint(tmp_path / "local"))
    assert a["counters"] == b["counters"]
    _equal(a["model"], b["model"])
    _equal(a["optimizer"], b["optimizer"])
    _equal(a["extra"]["env_states"][0], b["extra"]["env_state"])
    ea = (tmp_path / "k" / "episodes.csv").read_text()
    assert ea == (tmp_path / "local" / "episodes.csv").read_text()


@pytest.mark.slow
def test_ctrl_c_on_a_ray_run_checkpoints_exits_cleanly_and_stops_every_worker(tmp_path):
    """Ctrl-C in a terminal sends SIGINT to the whole foreground process group. The run starts its own local
    Ray instance (no --address); it finishes the update, checkpoints, exits 0, and no worker outlives it."""
    cmd = [sys.executable, "-m", "scannav", "train", *ARGS, "--backend", "ray", "--workers", "2", "--envs-per-worker",
           "1", "--checkpoint-every", "1", "--total-steps", "1000000", "--name", "c", "--runs-dir", str(tmp_path)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    out: list[str] = []
    reader = threading.Thread(target=lambda: out.extend(proc.stdout), daemon=True)
    reader.start()
    deadline = time.time() + 300
    while time.time() < deadline and not runs.list_checkpoints(tmp_path / "c"):
        if proc.poll() is not None:
            pytest.fail("train exited early: " + "".join(out))
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGINT)
    assert proc.wait(timeout=120) == 0, "".join(out)
    reader.join(timeout=10)
    text = "".join(out)
    assert "interrupted" in text
    data = runs.load_checkpoint(runs.latest_checkpoint(tmp_path / "c"))
    assert 0 < data["counters"]["global_step"] < 1_000_000
    assert not _wait_gone(_worker_pids(text)), "workers outlived the run"


def test_procgen_workers_log_their_curriculum_difficulty(ray_local):
    """Each worker's procgen env runs its own curriculum; the driver logs it per worker and as the mean
    ``charts/difficulty`` (the local collector's scalar), equal to a local run of the same seeds."""
    from scannav.env.procgen_env import ProcgenEnvConfig

    cfg = _cfg(horizon_steps=24)
    env_cfg = EnvConfig(obs_mode="depth")
    # A window of 2 episodes: a random policy's crashes lower the difficulty within a few rollouts.
    pg = ProcgenEnvConfig(seed=3, difficulty=0.5, pool_size=4, refresh_every_episodes=2, curriculum=True,
                          curriculum_window=2)
    venv, _, _ = make_envs("procgen", env_cfg, 2, pg)
    local = RolloutCollector(venv, cfg.reward_terms, cfg.ppo.gamma, False)
    remote = RayRolloutCollector("procgen", env_cfg, cfg, RayConfig(workers=1, envs_per_worker=2, worker_cpus=0.5), pg)
    try:
        torch.manual_seed(0)
        model = ActorCritic(venv.single_observation_space, venv.single_action_space, cfg.network)
        rng_l, rng_r = np.random.default_rng(1), np.random.default_rng(1)
        local.reset(7)
        remote.reset(7)
        for _ in range(4):
            local.collect(model, rng_l, 24)
            remote.collect(model, rng_r, 24)
        want = local.metrics()["charts/difficulty"]
        got = remote.metrics()
        assert want < 0.5, "the curriculum never moved: the test would not tell a stale value from a live one"
        assert got["charts/difficulty"] == want
        assert got["ray/worker0/difficulty"] == want
    finally:
        remote.close()
