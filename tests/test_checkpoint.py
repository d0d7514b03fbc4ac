"""Checkpoints (format, refusal of bad files, atomic writes), run folders, determinism and resume."""

from __future__ import annotations

import csv
import dataclasses
import os

import numpy as np
import pytest
import torch

from fake_env import env_state_hooks, make_envs
from scannav import runs
from scannav.agent.config import NetworkConfig, PPOConfig, TrainConfig
from scannav.agent.trainer import Trainer, load_policy

# Small and fast; one torch thread (see test_ppo) — determinism does not depend on it.
CFG = TrainConfig(seed=7, total_env_steps=10_000, torch_threads=1, checkpoint_every_updates=2,
                  keep_checkpoints=0, ppo=PPOConfig(horizon_steps=16, num_minibatches=2, update_epochs=2,
                                                    normalize_reward=True),
                  network=NetworkConfig(conv1_channels=8, conv2_channels=8, hidden_units=32))


def _payload(**over):
    p = {"train_config": CFG.to_dict(), "run_config": {"env": {"course": "tiny"}},
         "model": {"w": torch.arange(4.0)}, "optimizer": {}, "kl_beta": 0.5,
         "counters": {"update": 3, "global_step": 96, "episodes": 2},
         "rng": {"numpy": np.random.default_rng(5).bit_generator.state, "torch": torch.get_rng_state()},
         "rollout": {"obs": {"depth": np.ones((2, 4, 4, 1), np.float32)}},
         "extra": {"css_state": {"counts": np.arange(6, dtype=np.int64).reshape(2, 3),
                                 "mean": np.linspace(0, 1, 4), "visited": np.array([True, False])}}}
    p.update(over)
    return p


def test_roundtrip_exact_with_weights_only(tmp_path):
    path = runs.save_checkpoint(tmp_path / "c.pt", _payload())
    data = runs.load_checkpoint(path)
    assert data["format_version"] == runs.CHECKPOINT_VERSION
    css = data["extra"]["css_state"]
    assert isinstance(css["counts"], np.ndarray) and css["counts"].dtype == np.int64
    np.testing.assert_array_equal(css["counts"], np.arange(6).reshape(2, 3))
    assert css["visited"].dtype == bool and css["mean"].dtype == np.float64
    assert data["rng"]["numpy"] == np.random.default_rng(5).bit_generator.state  # 128-bit ints survive
    assert torch.equal(data["model"]["w"], torch.arange(4.0))
    assert data["run_config"] == {"env": {"course": "tiny"}}


def test_refuses_random_bytes(tmp_path):
    path = tmp_path / "junk.pt"
    path.write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    with pytest.raises(runs.CheckpointError, match="junk.pt"):
        runs.load_checkpoint(path)


def test_refuses_truncated_file(tmp_path):
    good = runs.save_checkpoint(tmp_path / "good.pt", _payload())
    cut = tmp_path / "cut.pt"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(runs.CheckpointError, match="cut.pt.*(truncated|corrupt)"):
        runs.load_checkpoint(cut)


def test_refuses_foreign_torch_file_and_other_versions(tmp_path):
    foreign = tmp_path / "foreign.pt"
    torch.save({"state_dict": {"w": torch.zeros(3)}}, foreign)
    with pytest.raises(runs.CheckpointError, match="foreign.pt.*not a scannav checkpoint"):
        runs.load_checkpoint(foreign)
    tensor_only = tmp_path / "tensor.pt"
    torch.save(torch.zeros(3), tensor_only)
    with pytest.raises(runs.CheckpointError, match="not a scannav checkpoint"):
        runs.load_checkpoint(tensor_only)
    future = tmp_path / "future.pt"
    torch.save({"format": runs.CHECKPOINT_FORMAT, "format_version": 999}, future)
    with pytest.raises(runs.CheckpointError, match="future.pt.*version 999"):
        runs.load_checkpoint(future)
    with pytest.raises(runs.CheckpointError, match="no such file"):
        runs.load_checkpoint(tmp_path / "missing.pt")
    # A pickle that needs arbitrary globals (raw numpy arrays) is refused by weights_only.
    unsafe = tmp_path / "unsafe.pt"
    torch.save({"format": runs.CHECKPOINT_FORMAT, "format_version": 1, "x": np.zeros(3)}, unsafe)
    with pytest.raises(runs.CheckpointError, match="unsafe.pt"):
        runs.load_checkpoint(unsafe)
    assert issubclass(runs.CheckpointError, ValueError)


def test_save_is_atomic(tmp_path, monkeypatch):
    path = tmp_path / "ckpt.pt"
    runs.save_checkpoint(path, _payload(kl_beta=0.5))
    before = path.read_bytes()

    def boom(fd):  # the bytes are already in the temp file when this raises: "mid-write"
        raise OSError("disk full")

    monkeypatch.setattr(os, "fsync", boom)
    with pytest.raises(OSError, match="disk full"):
        runs.save_checkpoint(path, _payload(kl_beta=2.0))
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ckpt.pt"]  # no temp file left
    monkeypatch.undo()
    # Also when the rename itself fails, and for a first write (no old file).
    monkeypatch.setattr(os, "replace", lambda a, b: (_ for _ in ()).throw(OSError("rename failed")))
    with pytest.raises(OSError, match="rename failed"):
        runs.save_checkpoint(tmp_path / "new.pt", _payload())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ckpt.pt"]


def test_payload_validation():
    with pytest.raises(ValueError, match="lacks key"):
        runs.save_checkpoint("/tmp/never.pt", {"model": {}})
    with pytest.raises(ValueError, match="object arrays"):
        runs.encode_state({"a": np.array([None])})


# ---------------------------------------------------------------- trainer determinism and resume
def _state(trainer: Trainer) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in trainer.model.state_dict().items()}


def _assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


@pytest.mark.parametrize("bf16", ["off", "on"])
def test_two_seeded_trainings_identical_and_seed_matters(bf16):
    runs_ = []
    for seed in (7, 7, 8):
        cfg = TrainConfig.from_dict({**CFG.to_dict(), "seed": seed, "bf16": bf16})
        tr = Trainer(make_envs(2), cfg, None)
        tr.train(num_updates=2)
        runs_.append(_state(tr))
    _assert_same(runs_[0], runs_[1])
    assert not torch.equal(runs_[0]["policy.mean_head.weight"], runs_[2]["policy.mean_head.weight"])


def _read_csv(path):
    with open(path, newline="") as f:
        return list(csv.reader(f))


def test_resume_is_bit_identical(tmp_path):
    # Uninterrupted: 4 updates.
    envs_a = make_envs(2)
    extra_a, load_a, _ = env_state_hooks(envs_a)
    a = Trainer(envs_a, CFG, tmp_path / "a", run_config={"env": {"n": 2}}, extra_state_fn=extra_a,
                load_extra_state_fn=load_a)
    a.train(num_updates=4)
    a.close()
    # Interrupted: 2 updates, a few more steps that are lost, then resume in fresh envs and a fresh process state.
    envs_b = make_envs(2)
    extra_b, load_b, css_b = env_state_hooks(envs_b)
    b = Trainer(envs_b, CFG, tmp_path / "b", run_config={"env": {"n": 2}}, extra_state_fn=extra_b,
                load_extra_state_fn=load_b)
    css_b["table"][:] = 42.0  # CSS statistics at the time of the checkpoint
    b.train(num_updates=2)
    b.train(num_updates=1)  # the "crash" happens after this update; its checkpoint is deleted below
    b.close()
    (tmp_path / "b" / "checkpoints" / runs.checkpoint_name(3)).unlink()
    envs_c = make_envs(2)
    extra_c, load_c, css_c = env_state_hooks(envs_c)
    torch.manual_seed(1234)  # global RNG disturbed: the checkpoint must restore it
    c = Trainer.resume(envs_c, tmp_path / "b", extra_state_fn=extra_c, load_extra_state_fn=load_c)
    assert c.update == 2 and c.run_config == {"env": {"n": 2}}
    np.testing.assert_array_equal(css_c["table"], np.full((2, 3), 42.0))  # the opaque CSS state came back
    c.train(num_updates=2)
    c.close()
    assert c.update == a.update == 4 and c.global_step == a.global_step
    _assert_same(_state(a), _state(c))
    _assert_same({"adam": torch.cat([s["exp_avg"].ravel() for s in a.optimizer.state_dict()["state"].values()])},
                 {"adam": torch.cat([s["exp_avg"].ravel() for s in c.optimizer.state_dict()["state"].values()])})
    assert a.kl_beta == c.kl_beta
    assert a.rng.bit_generator.state == c.rng.bit_generator.state
    # episodes.csv: rows from the lost update were dropped, so both logs are the same.
    rows_a, rows_c = _read_csv(tmp_path / "a" / "episodes.csv"), _read_csv(tmp_path / "b" / "episodes.csv")
    assert len(rows_a) > 1 and rows_a == rows_c


def test_run_folder_contents(tmp_path):
    envs = make_envs(2)
    tr = Trainer(envs, CFG, tmp_path / "r", run_config={"env": {"obs_mode": "depth"}})
    tr.train(num_updates=3)
    tr.close()
    root = tmp_path / "r"
    cfg = runs.read_run_config(root)
    assert cfg["env"] == {"obs_mode": "depth"}
    assert TrainConfig.from_dict(cfg["train"]) == CFG
    assert [p.name for p in runs.list_checkpoints(root)] == ["ckpt_000002.pt", "ckpt_000003.pt"]
    rows = _read_csv(root / "episodes.csv")
    assert rows[0] == runs.episode_columns(CFG.reward_terms)
    assert len(rows) > 1 and all(r[-1] in ("D", "RSP") for r in rows[1:])
    # Per-episode sums of the reward terms add up to the return (the fake env's reward is their sum).
    for r in rows[1:]:
        assert float(r[2]) == pytest.approx(sum(float(x) for x in r[4:8]), abs=1e-9)
    assert any(p.name.startswith("events.out.tfevents") for p in (root / "tb").iterdir())
    with pytest.raises(ValueError, match="already has checkpoints"):
        Trainer(envs, CFG, root)
    model, cfg2 = load_policy(runs.latest_checkpoint(root), envs.single_observation_space,
                              envs.single_action_space)
    _assert_same({k: v for k, v in model.state_dict().items()}, _state(tr))
    assert cfg2 == CFG


def test_keep_checkpoints_prunes(tmp_path):
    cfg = TrainConfig.from_dict({**CFG.to_dict(), "checkpoint_every_updates": 1, "keep_checkpoints": 2})
    tr = Trainer(make_envs(2), cfg, tmp_path / "k")
    tr.train(num_updates=4)
    tr.close()
    assert [p.name for p in runs.list_checkpoints(tmp_path / "k")] == ["ckpt_000003.pt", "ckpt_000004.pt"]


def test_resume_without_env_state_warns_and_continues(tmp_path):
    tr = Trainer(make_envs(2), CFG, tmp_path / "w")
    tr.train(num_updates=2)
    tr.close()
    with pytest.warns(UserWarning, match="not bit-identically"):
        tr2 = Trainer.resume(make_envs(2), tmp_path / "w", total_env_steps=20_000)
    assert tr2.config.total_env_steps == 20_000
    tr2.train(num_updates=1)
    assert tr2.update == 3
    tr2.close()


def test_episode_mode_runs_whole_episodes():
    cfg = dataclasses.replace(CFG, ppo=dataclasses.replace(CFG.ppo, rollout_mode="episode"))
    history = []
    tr = Trainer(make_envs(3, max_steps=12), cfg, None)
    tr.train(num_updates=2, callback=history.append)
    # Exactly one recorded episode per env per update, each at most the time limit long.
    assert [h["episode/count"] for h in history] == [3.0, 3.0]
    assert all(h["episode/length"] <= 12 for h in history)


def test_config_from_dict_errors_name_the_key():
    with pytest.raises(ValueError, match=r"train config\.ppo: unknown key\(s\) \['clip'\]"):
        TrainConfig.from_dict({"ppo": {"clip": 0.1}})
    with pytest.raises(ValueError, match=r"train config\.seed: expected int"):
        TrainConfig.from_dict({"seed": "zero"})
    with pytest.raises(ValueError, match="rollout_mode"):
        TrainConfig.from_dict({"ppo": {"rollout_mode": "forever"}})
