"""Start-scheme ablation (issue 7): run folders, evals from the start, skip/redo on rerun, plot, summary maths."""

import json

import numpy as np
import pytest

from scannav.cli import main
from scannav.reproduce.ablation.figure import band, plot_ablation
from scannav.reproduce.ablation.runs import AblationConfig, run_ablation
from scannav.reproduce.ablation.table import (AblationRun, ablation_markdown, ablation_summary, normalized_auc,
                                              read_ablation, steps_to_reach)
from scannav.eval.watch import COLUMNS, append_row, read_evals

TINY = ["--course", "tiny", "--obs", "depth", "--seeds", "0", "--envs", "2", "--horizon", "16", "--steps", "64",
        "--eval-every", "1", "--eval-episodes", "2", "--threads", "1"]
"""3 schemes x 1 seed x 2 updates of 2 envs x 16 steps, 2 evaluation episodes: a few seconds per run."""


def test_tiny_ablation_end_to_end(tmp_path, capsys):
    out = tmp_path / "abl"
    assert main(["ablate", *TINY, "--out", str(out)]) == 0
    for scheme in ("D", "RSP", "CSS"):
        run = out / f"{scheme}-s0"
        assert (run / "config.json").is_file() and (run / "episodes.csv").is_file()
        assert not (run / "checkpoints").exists()
        done = json.loads((run / "done.json").read_text())
        assert done["global_step"] == 64 and done["updates"] == 2 and done["train_wall_s"] > 0
        assert done["steps_per_s"] > 0
        cfg = json.loads((run / "config.json").read_text())
        assert cfg["env"]["start"]["mode"] == scheme and cfg["train"]["total_env_steps"] == 64
        header = (run / "evals.csv").read_text().splitlines()[0].split(",")
        assert tuple(header) == COLUMNS
        rows = read_evals(run)
        assert [int(r["global_step"]) for r in rows] == [0, 32, 64]  # step 0 = the untrained policy
        assert [int(r["update"]) for r in rows] == [0, 1, 2]
        assert all(r["episodes"] == 2 and r["seed"] == 10_000 and 0 <= r["success_rate"] <= 1 for r in rows)
    text = capsys.readouterr().out
    assert "| neither |" in text and "| RSP only |" in text and "| RSP+CSS |" in text

    # The figure is written and not blank.
    import matplotlib.image as mpimg

    img = mpimg.imread(out / "ablation.png")
    assert img.shape[0] > 100 and img.shape[1] > 100 and float(img[..., :3].std()) > 0.01
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary) == ["D", "RSP", "CSS"]
    for s in summary.values():
        assert {"final_success_mean", "auc_success_mean", "steps_to_threshold_per_seed", "runs"} <= set(s)
        assert s["runs"] == 1 and s["finished"] == 1 and len(s["steps_to_threshold_per_seed"]) == 1

    # A rerun skips finished runs (no new eval rows) ...
    before = (out / "CSS-s0" / "evals.csv").read_text()
    assert main(["ablate", *TINY, "--out", str(out)]) == 0
    assert "finished earlier, skipped" in capsys.readouterr().out
    assert (out / "CSS-s0" / "evals.csv").read_text() == before
    # ... and deletes and redoes an unfinished one (here: done.json removed, a stray checkpoint left).
    (out / "D-s0" / "done.json").unlink()
    (out / "D-s0" / "checkpoints").mkdir()
    logs = []
    cfg = AblationConfig(course="tiny", obs_mode="depth", schemes=("D",), seeds=(0,), total_env_steps=64, num_envs=2,
                         horizon_steps=16, eval_every_updates=1, eval_episodes=2)
    run_ablation(cfg, out, log=logs.append)
    assert any("unfinished" in m and "D-s0" in m for m in logs)
    assert [int(r["global_step"]) for r in read_evals(out / "D-s0")] == [0, 32, 64]  # a fresh file
    assert (out / "D-s0" / "done.json").is_file() and not (out / "D-s0" / "checkpoints").exists()
    # Finished runs with another budget are not silently mixed in.
    other = [("96" if prev == "--steps" else a) for prev, a in zip([None, *TINY], TINY)]
    assert main(["ablate", *other, "--out", str(out)]) == 2
    assert "different setup (total_env_steps: 64 there, 96 now)" in capsys.readouterr().err
    assert json.loads((out / "D-s0" / "done.json").read_text())["global_step"] == 64
    # --report-only redraws without training.
    assert main(["ablate", "--report-only", "--out", str(out)]) == 0


@pytest.mark.parametrize("kwargs, match", [
    ({"total_env_steps": 1000}, "multiple of num_envs x horizon_steps = 1024"),
    ({"total_env_steps": 0}, "multiple"),
    ({"schemes": ("D", "XYZ")}, "schemes"),
    ({"schemes": ()}, "schemes"),
    ({"schemes": ("D", "D")}, "duplicates"),
    ({"seeds": (0, 0)}, "seeds"),
    ({"seeds": ()}, "seeds"),
    ({"obs_mode": "lidar"}, "obs_mode"),
    ({"eval_episodes": 0}, "eval_episodes"),
    ({"eval_every_updates": 0}, "eval_every_updates"),
    ({"num_envs": 0}, "num_envs"),
])
def test_bad_config_is_a_clear_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        AblationConfig(**kwargs)


def test_cli_bad_input_exits_2(tmp_path, capsys):
    assert main(["ablate", "--steps", "100", "--out", str(tmp_path / "x")]) == 2
    assert "multiple of num_envs x horizon_steps" in capsys.readouterr().err
    assert main(["ablate", "--seeds", "1", "1", "--out", str(tmp_path / "x")]) == 2
    assert "seeds" in capsys.readouterr().err
    assert main(["ablate", "--report-only", "--out", str(tmp_path / "missing")]) == 2
    assert "no such ablation folder" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def _run(scheme, seed, steps, success):
    return AblationRun(f"{scheme}-s{seed}", scheme, seed, True, np.asarray(steps, float), np.asarray(success, float))


def test_summary_maths_on_hand_made_evals():
    assert normalized_auc([0, 10, 20], [0.0, 1.0, 1.0]) == pytest.approx(0.75)
    assert normalized_auc([0, 10], [0.5, 0.5]) == pytest.approx(0.5)
    assert normalized_auc([5], [0.3]) == pytest.approx(0.3)
    assert steps_to_reach(np.array([0, 10, 20]), np.array([0.0, 0.9, 1.0])) == 10
    assert steps_to_reach(np.array([0, 10]), np.array([0.0, 0.85])) is None
    data = {
        "D": [_run("D", 0, [0, 100, 200], [0.0, 0.0, 0.2]), _run("D", 1, [0, 100, 200], [0.0, 0.1, 0.4])],
        "CSS": [_run("CSS", 0, [0, 100, 200], [0.0, 0.9, 1.0]), _run("CSS", 1, [0, 100, 200], [0.0, 0.5, 0.9])],
    }
    s = ablation_summary(data)
    assert s["D"]["final_success_mean"] == pytest.approx(0.3)
    assert (s["D"]["final_success_min"], s["D"]["final_success_max"]) == (pytest.approx(0.2), pytest.approx(0.4))
    # AUC per seed: D-s0 (0 + 0)/2*100 + (0 + 0.2)/2*100 = 10 over 200 -> 0.05; D-s1 (5 + 25)/200 = 0.15.
    assert s["D"]["auc_success_per_seed"] == pytest.approx([0.05, 0.15])
    assert s["D"]["auc_success_mean"] == pytest.approx(0.10)
    assert s["D"]["steps_to_threshold_per_seed"] == [None, None] and s["D"]["steps_to_threshold_mean"] is None
    assert s["CSS"]["steps_to_threshold_per_seed"] == [100, 200]
    assert s["CSS"]["steps_to_threshold_mean"] == pytest.approx(150)
    assert s["CSS"]["reached_threshold"] == 2 and s["CSS"]["label"] == "RSP+CSS"
    md = ablation_markdown(s)
    assert "| neither | 2 (2) | 30% [20-40%] | 10% | never, never | - |" in md
    assert "| RSP+CSS | 2 (2) | 95% [90-100%] |" in md and "| 100, 200 | 150 (2/2) |" in md
    # The band: mean and min-max of the runs on their shared grid.
    x, m, lo, hi = band([r.global_step for r in data["D"]], [r.success for r in data["D"]])
    assert list(x) == [0, 100, 200] and m == pytest.approx([0.0, 0.05, 0.3]) and hi == pytest.approx([0, 0.1, 0.4])


def test_read_and_plot_from_hand_written_evals(tmp_path):
    for name, succ in [("D-s0", [0.0, 0.1]), ("CSS-s0", [0.0, 0.9]), ("CSS-s1", [0.1, 1.0]), ("notes", [0.5, 0.5])]:
        d = tmp_path / name
        d.mkdir()
        for k, (step, s) in enumerate(zip([0, 512], succ)):
            append_row(d, {c: 0 for c in COLUMNS} | {"update": k, "global_step": step, "success_rate": s,
                                                     "checkpoint": "in-process"})
    (tmp_path / "RSP-s0").mkdir()  # no evaluation yet: left out
    data = read_ablation(tmp_path)
    assert list(data) == ["D", "CSS"] and [r.seed for r in data["CSS"]] == [0, 1]
    assert not data["D"][0].finished and list(data["CSS"][1].success) == [0.1, 1.0]
    s = ablation_summary(tmp_path)
    assert s["CSS"]["steps_to_threshold_per_seed"] == [512, 512] and s["D"]["finished"] == 0
    png = plot_ablation(tmp_path, tmp_path / "a.png")
    assert png.is_file() and png.stat().st_size > 10_000
    with pytest.raises(ValueError, match="no such ablation folder"):
        read_ablation(tmp_path / "missing")
