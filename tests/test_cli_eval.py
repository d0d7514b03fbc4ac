"""``scannav eval | plot | play`` end to end on a tiny trained run, and their bad-input behaviour."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
import torch
from PIL import Image

from scannav import runs
from scannav.agent.config import NetworkConfig, PPOConfig, TrainConfig
from scannav.agent.networks import ActorCritic
from scannav.cli import main
from scannav.configio import config_to_dict
from scannav.env.config import EnvConfig
from scannav.env import rewards as R

NET = NetworkConfig(conv1_channels=4, conv2_channels=8, hidden_units=32)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    """A real run folder: the agent's Trainer, one PPO update of 8 steps on the tiny course, depth only."""
    from scannav.agent.rollout import make_vector_env
    from scannav.agent.trainer import Trainer
    from scannav.env.scan_env import ScanNavEnv

    run_dir = tmp_path_factory.mktemp("runs") / "tiny-depth"
    env_cfg = EnvConfig(obs_mode="depth")
    envs = make_vector_env([lambda: ScanNavEnv("tiny", config=env_cfg)])
    cfg = TrainConfig(total_env_steps=8, log_every_updates=1000, network=NET, torch_threads=1,
                      ppo=PPOConfig(horizon_steps=8, update_epochs=1, num_minibatches=1))
    # The run config `scannav train` writes: the course and the env config as a plain dict.
    trainer = Trainer(envs, cfg, run_dir, run_config={"course": "tiny", "num_envs": 1,
                                                      "env": config_to_dict(env_cfg)})
    trainer.train()
    trainer.close()
    envs.close()
    assert runs.list_checkpoints(run_dir)
    return run_dir


def _image_std(path) -> float:
    return float(np.asarray(Image.open(path).convert("RGB"), dtype=float).std())


def _no_leftovers(parent):
    return not parent.exists() or not [p for p in parent.iterdir() if ".tmp-" in p.name]


def test_eval_writes_table_json_and_figures(trained_run, tmp_path, capsys):
    out = tmp_path / "ev"
    rc = main(["eval", str(trained_run), "--course", "tiny", "--course", "corridor", "--episodes", "2",
               "--max-steps", "25", "--compare-untrained", "--out", str(out)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert str(out.resolve()) in printed
    res = json.loads((out / "results.json").read_text())["results"]
    assert [(r["course"], r["controller"]) for r in res] == [
        ("tiny", "tiny-depth"), ("tiny", "untrained"), ("corridor", "tiny-depth"), ("corridor", "untrained")]
    for r in res:
        assert r["episodes"] == 2 and 0.0 <= r["success_rate"] <= 1.0
        assert set(r["mean_terms"]) == set(R.TERMS)
        assert r["success_rate"] == np.mean([e["success"] for e in r["per_episode"]])
        assert r["mean_return"] == pytest.approx(np.mean([e["return"] for e in r["per_episode"]]))
        for e in r["per_episode"]:
            assert e["steps"] <= 25 and not (e["success"] and e["crash"])
            assert e["return"] == pytest.approx(sum(e["terms"].values()))
    md = (out / "results.md").read_text().strip().splitlines()
    rows = [ln for ln in md if ln.startswith("|")]
    assert len(rows) == 2 + 4 and md[2].startswith("| tiny | tiny-depth | 2 |")
    # Below the table, where the failed episodes (all timeouts at 25 steps here) ended.
    fails = sum(not e["success"] for r in res for e in r["per_episode"])
    sites = [ln for ln in md if ln.startswith("- ")]
    assert sum(int(ln.split(": ")[1].split(" failed")[0]) for ln in sites) == fails
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert pngs == sorted(f"{c}_untrained_vs_trained_{k}.png" for c in ("tiny", "corridor") for k in ("top", "planes"))
    assert all(_image_std(out / p) > 5 for p in pngs)
    assert _no_leftovers(tmp_path)


def test_eval_untrained_default_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["eval", "untrained", "--course", "tiny", "--episodes", "1", "--max-steps", "10",
                 "--trajectories", "1"]) == 0
    folder = tmp_path / "out" / "eval" / "untrained"
    assert "| tiny | untrained | 1 |" in (folder / "results.md").read_text()
    pngs = sorted(p.name for p in folder.glob("*.png"))
    assert pngs == [f"tiny_untrained_ep000_{k}.png" for k in ("planes", "top_altitude", "top_time")]
    assert all(_image_std(folder / p) > 5 for p in pngs)
    assert "out/eval/untrained" in capsys.readouterr().out


def _crafted_run(folder, seed):
    folder.mkdir(parents=True)
    log = runs.EpisodeLog(folder / "episodes.csv", R.TERMS)
    rng = np.random.default_rng(seed)
    log.append({"global_step": 20 * (k + 1), "env_index": 0, "return": float(rng.normal()), "length": 10,
                **{f"reward_{t}": 0.1 for t in R.TERMS}, "success": bool(k % 3 == 0), "crash": False,
                "collision": False, "start_kind": "CSS"} for k in range(30))


def test_plot_writes_learning_curves(tmp_path, capsys):
    _crafted_run(tmp_path / "runs" / "seed0", 0)
    _crafted_run(tmp_path / "runs" / "seed1", 1)
    out = tmp_path / "pl"
    assert main(["plot", "seed0", "seed1", "--runs-dir", str(tmp_path / "runs"), "--out", str(out)]) == 0
    assert _image_std(out / "learning_curves.png") > 5
    assert "2 run(s), 60 episodes" in capsys.readouterr().out


def test_play_writes_video_figures_and_map(trained_run, tmp_path, capsys):
    out = tmp_path / "pv"
    assert main(["play", str(trained_run), "--format", "gif", "--map3d", "--max-steps", "12",
                 "--out", str(out)]) == 0         # course defaults to the run's ("tiny")
    steps = int(re.search(r"flew (\d+) steps", capsys.readouterr().out).group(1))
    stem = "tiny_tiny-depth_seed0"
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted([f"{stem}.gif"] + [f"{stem}_map3d.{x}" for x in ("html", "ply", "png")])
    with Image.open(out / f"{stem}.gif") as im:
        assert im.n_frames == steps + 1
        im.seek(steps // 2)
        assert np.asarray(im.convert("RGB"), dtype=float).std() > 5
    assert (out / f"{stem}_map3d.ply").read_bytes().startswith(b"ply\n")
    assert main(["play", "--untrained", "--course", "corridor", "--max-steps", "4", "--out", str(out)]) == 0
    assert (out / "corridor_untrained_seed0.mp4").stat().st_size > 1000


@pytest.fixture(scope="module")
def small_checkpoint(tmp_path_factory):
    """A weights-only checkpoint (empty run config) of a 32x32 depth policy, in the trainer's payload format."""
    from gymnasium import spaces

    sp = spaces.Dict({"depth": spaces.Box(0.0, 10.0, (32, 32, 1), np.float32)})
    model = ActorCritic(sp, spaces.Box(-1.0, 1.0, (3,), np.float32), NET)
    return runs.save_checkpoint(tmp_path_factory.mktemp("ck") / "small32.pt", {
        "train_config": TrainConfig(network=NET).to_dict(), "run_config": {}, "model": model.state_dict(),
        "optimizer": {}, "kl_beta": 1.0, "counters": {"update": 1, "global_step": 8, "episodes": 0},
        "rng": {}, "rollout": {}, "extra": {}})


@pytest.mark.parametrize("case", ["missing_run", "obs_mode", "resolution", "unknown_course", "play_course",
                                  "plot_missing", "corrupt"])
def test_bad_input_fails_clearly_and_writes_nothing(case, trained_run, small_checkpoint, tmp_path, capsys):
    out = tmp_path / "o" / "x"
    (tmp_path / "junk.pt").write_bytes(b"\x00garbage")
    argv, needle = {
        "missing_run": (["eval", "no-such-run", "--course", "tiny"], "no-such-run"),
        "obs_mode": (["eval", str(trained_run), "--course", "tiny", "--obs-mode", "rgbd"], "keys differ"),
        "resolution": (["eval", str(small_checkpoint), "--course", "tiny"], "resolution"),
        "unknown_course": (["eval", str(trained_run), "--course", "tiny", "--course", "no-such-course"],
                           "no-such-course"),
        "play_course": (["play", str(trained_run), "--course", "no-such-course"], "no-such-course"),
        "plot_missing": (["plot", str(tmp_path / "gone")], "gone"),
        "corrupt": (["eval", str(tmp_path / "junk.pt"), "--course", "tiny"], "junk.pt"),
    }[case]
    rc = main(argv + ["--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and "error" in err
    assert not out.exists() and _no_leftovers(tmp_path / "o")
