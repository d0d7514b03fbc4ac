"""Learning-rate annealing (`PPOConfig.anneal_lr`, `scannav train --anneal-lr`): the hand-computed linear
schedule, the CLI flag reaching the run's config, and its refusal on --resume."""

from __future__ import annotations

import dataclasses
import warnings

import pytest

from fake_env import make_envs
from scannav import runs
from scannav.agent.config import NetworkConfig, PPOConfig, TrainConfig
from scannav.agent.trainer import Trainer
from scannav.cli import main

LR = 2e-4
CFG = TrainConfig(seed=3, total_env_steps=128, torch_threads=1, checkpoint_every_updates=1, keep_checkpoints=0,
                  ppo=PPOConfig(horizon_steps=16, num_minibatches=2, update_epochs=1, learning_rate=LR,
                                anneal_lr=True),
                  network=NetworkConfig(conv1_channels=8, conv2_channels=8, hidden_units=32))


def test_annealed_rate_is_linear_to_zero_at_total_steps():
    """2 envs x 16 steps = 32 steps per update over 128 steps: each update's rate is LR (1 - n / 128) with
    n the steps collected so far (32, 64, 96, 128), and the optimiser runs at that rate."""
    tr = Trainer(make_envs(2), CFG, None)
    stats = tr.train()
    assert [s.learning_rate for s in stats] == pytest.approx([LR * (1 - n / 128) for n in (32, 64, 96, 128)])
    assert tr.optimizer.param_groups[0]["lr"] == 0.0
    flat = Trainer(make_envs(2), dataclasses.replace(CFG, ppo=dataclasses.replace(CFG.ppo, anneal_lr=False)), None)
    assert [s.learning_rate for s in flat.train()] == [LR] * 4


def test_resume_with_another_total_warns_that_the_schedule_moves(tmp_path):
    tr = Trainer(make_envs(2), CFG, tmp_path / "a")
    tr.train(num_updates=2)
    tr.close()
    with pytest.warns(UserWarning, match="anneals to 0 at total_env_steps"):
        Trainer.resume(make_envs(2), tmp_path / "a", total_env_steps=256).close()
    with warnings.catch_warnings(record=True) as seen:  # the same total: no schedule warning
        warnings.simplefilter("always")
        Trainer.resume(make_envs(2), tmp_path / "a", total_env_steps=128).close()
    assert seen and not any("anneals" in str(w.message) for w in seen)  # (fake envs warn of their state)


ARGS = ["--course", "tiny", "--obs", "depth", "--envs", "2", "--horizon", "32", "--threads", "1", "--no-progress"]


def test_cli_flag_reaches_the_run_and_is_refused_on_resume(tmp_path, capsys):
    rd = str(tmp_path)
    assert main(["train", *ARGS, "--total-steps", "128", "--lr", "1e-4", "--anneal-lr", "--name", "r",
                 "--runs-dir", rd]) == 0
    ppo = runs.read_run_config(tmp_path / "r")["train"]["ppo"]
    assert ppo["anneal_lr"] is True and ppo["learning_rate"] == 1e-4
    assert runs.load_checkpoint(runs.latest_checkpoint(tmp_path / "r"))["train_config"]["ppo"]["anneal_lr"] is True
    before = sorted(p.name for p in (tmp_path / "r" / "checkpoints").iterdir())
    assert main(["train", "--resume", "--anneal-lr", "--total-steps", "128", "--name", "r", "--runs-dir", rd,
                 "--no-progress"]) == 2
    assert "--anneal-lr belongs to a fresh run" in capsys.readouterr().err
    assert sorted(p.name for p in (tmp_path / "r" / "checkpoints").iterdir()) == before
    # Without the flag the default stays a constant rate.
    assert main(["train", *ARGS, "--total-steps", "64", "--name", "c", "--runs-dir", rd]) == 0
    assert runs.read_run_config(tmp_path / "c")["train"]["ppo"]["anneal_lr"] is False
