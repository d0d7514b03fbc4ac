"""`make demo` (scannav.reproduce.demo) and `scannav ship` on a stand-in run: files, limits, all-or-nothing."""

import json
import shutil

import numpy as np
import pytest
import torch
from PIL import Image

from scannav import runs
from scannav.agent.config import NetworkConfig, PPOConfig, TrainConfig
from scannav.agent.inference import load_policy
from scannav.configio import config_to_dict
from scannav.reproduce.demo import run_demo
from scannav.env.config import EnvConfig
from scannav.reproduce.ship import MAX_POLICY_BYTES, ship_run


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A real run folder: one PPO update of 16 steps on the tiny course (rgbd), with TensorBoard events."""
    from scannav.agent.rollout import make_vector_env
    from scannav.agent.trainer import Trainer
    from scannav.env.scan_env import ScanNavEnv

    torch.set_num_threads(1)
    run_dir = tmp_path_factory.mktemp("runs") / "tiny-rgbd"
    env_cfg = EnvConfig(obs_mode="rgbd")
    envs = make_vector_env([lambda: ScanNavEnv("tiny", config=env_cfg)])
    cfg = TrainConfig(total_env_steps=32, torch_threads=1, network=NetworkConfig(),
                      ppo=PPOConfig(horizon_steps=16, update_epochs=1, num_minibatches=1))
    trainer = Trainer(envs, cfg, run_dir, run_config={"course": "tiny", "num_envs": 1, "env": config_to_dict(env_cfg)})
    trainer.train()
    trainer.close()
    envs.close()
    return run_dir


def test_ship_writes_small_loadable_policy_and_logs(tiny_run, tmp_path):
    res = ship_run(tiny_run, "tiny", tmp_path / "pol", tmp_path / "logs", machine="test VM")
    assert res.pt_path.stat().st_size <= MAX_POLICY_BYTES and res.onnx_path.stat().st_size <= MAX_POLICY_BYTES
    full = runs.latest_checkpoint(tiny_run).stat().st_size
    assert res.pt_path.stat().st_size < full  # optimiser and env state dropped
    pol = load_policy(res.pt_path)
    assert pol.counters["global_step"] == 32 and pol.run_config["course"] == "tiny"
    # Same weights as the training checkpoint: same actions.
    src = load_policy(tiny_run)
    obs = {"rgb": np.random.default_rng(0).integers(0, 255, (2, 64, 64, 3), dtype=np.uint8),
           "depth": np.random.default_rng(1).uniform(0.2, 9, (2, 64, 64, 1)).astype(np.float32)}
    np.testing.assert_array_equal(pol.act_batch(obs), src.act_batch(obs))
    onnx = load_policy(res.onnx_path)
    np.testing.assert_allclose(onnx.act_batch(obs), src.act_batch(obs), atol=1e-5)
    logs = res.logs_dir
    assert {p.name for p in logs.iterdir()} >= {"config.json", "episodes.csv", "progress.csv", "summary.json"}
    s = json.loads((logs / "summary.json").read_text())
    assert s["global_step"] == 32 and s["updates"] == 2 and s["machine"] == "test VM"
    assert s["train_wall_s"] > 0 and s["mean_steps_per_s"] > 0
    prog = (logs / "progress.csv").read_text().splitlines()
    assert prog[0] == "update,global_step,train_wall_s,steps_per_s" and len(prog) == 3
    assert [int(r.split(",")[1]) for r in prog[1:]] == [16, 32]


def test_ship_keeps_only_the_logs_up_to_the_shipped_checkpoint(tiny_run, tmp_path):
    """The run trained on past the shipped checkpoint (step 32): its later episodes and evals are not the
    shipped weights' history and must not reach the shipped logs."""
    import csv

    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    with open(run / "episodes.csv") as f:
        header = next(csv.reader(f))
    later = ["48" if h == "global_step" else "0" for h in header]
    with open(run / "episodes.csv", "a", newline="") as f:
        csv.writer(f).writerow(later)
    (run / "evals.csv").write_text("update,global_step,success_rate\n2,32,0.5\n3,48,0.9\n")
    res = ship_run(run, "tiny", tmp_path / "pol", tmp_path / "logs")
    with open(res.logs_dir / "episodes.csv") as f:
        rows = list(csv.DictReader(f))
    assert rows and all(int(r["global_step"]) <= 32 for r in rows)
    with open(run / "episodes.csv") as f:
        assert len(rows) == sum(1 for _ in f) - 2  # every earlier row kept, the later one dropped
    assert (res.logs_dir / "evals.csv").read_text() == "update,global_step,success_rate\n2,32,0.5\n"


def test_watch_evaluates_the_newest_checkpoint_once_and_keeps_the_good_ones(tiny_run, tmp_path):
    from scannav.eval.watch import KEPT_DIR, WatchConfig, read_evals, watch_once

    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    ckpt = runs.latest_checkpoint(run)
    # The untrained tiny run scores 0 from the start: a bar of 1.0 keeps nothing, and leaves no temp file.
    row = watch_once(run, WatchConfig(episodes=2, keep_above=1.0))
    assert row["checkpoint"] == ckpt.name and row["global_step"] == 32 and row["success_rate"] == 0.0
    assert watch_once(run, WatchConfig(episodes=2, keep_above=1.0)) is None  # already evaluated
    assert [int(r["global_step"]) for r in read_evals(run)] == [32]
    assert b"\r" not in (run / "evals.csv").read_bytes()  # LF, like every other CSV the runs write
    assert not list((run / KEPT_DIR).iterdir())
    # A bar of 0 keeps it: a loadable copy, the same bytes as the trainer's file.
    (run / "evals.csv").unlink()
    watch_once(run, WatchConfig(episodes=2, keep_above=0.0))
    kept = run / KEPT_DIR / ckpt.name
    assert kept.read_bytes() == ckpt.read_bytes() and load_policy(kept).counters["global_step"] == 32
    assert [p.name for p in (run / KEPT_DIR).iterdir()] == [ckpt.name]
    with pytest.raises(ValueError, match="keep_above"):
        WatchConfig(keep_above=1.5)


def test_ship_refuses_bad_input_and_leaves_nothing(tiny_run, tmp_path):
    with pytest.raises(ValueError, match="policy name"):
        ship_run(tiny_run, "../evil", tmp_path / "pol", tmp_path / "logs")
    with pytest.raises(ValueError, match="not a run folder"):
        ship_run(tmp_path, "x", tmp_path / "pol", tmp_path / "logs")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(runs.CheckpointError, match="bad.pt"):
        ship_run(tiny_run, "x", tmp_path / "pol", tmp_path / "logs", checkpoint=bad)
    for d in (tmp_path / "pol", tmp_path / "logs"):
        assert not d.exists() or not list(d.iterdir())


def test_demo_flies_shipped_policy_and_writes_outputs(tiny_run, tmp_path, capsys):
    pol_dir = tmp_path / "pol"
    pol_dir.mkdir()
    shutil.copy(runs.latest_checkpoint(tiny_run), pol_dir / "tiny.pt")
    out = tmp_path / "demo"
    assert run_demo(out_dir=str(out), episodes=2, courses=("tiny", "corridor"), policy_dir=pol_dir) == 0
    names = {p.name for p in out.iterdir()}
    assert names == {"tiny_top.png", "tiny_planes.png", "tiny.mp4", "corridor_top.png", "corridor_planes.png",
                     "corridor.mp4", "success_table.md"}
    table = (out / "success_table.md").read_text()
    assert "| tiny | SCAN tiny.pt | 2 |" in table
    assert "| corridor | scripted route follower (no trained policy shipped) | 2 | 100% |" in table
    assert float(np.asarray(Image.open(out / "tiny_top.png").convert("L")).std()) > 5
    assert (out / "tiny.mp4").stat().st_size > 1000
    printed = capsys.readouterr().out
    assert str(out.resolve()) in printed and "success" in printed
    assert not [p for p in tmp_path.iterdir() if ".tmp-" in p.name]
