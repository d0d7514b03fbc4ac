"""``scannav report --quick`` end to end on stand-in policies and fixture logs; staging; targets; ablation."""

from __future__ import annotations

import csv
import json
import re
import shutil
import sys
import types

import numpy as np
import pytest
import torch
from PIL import Image

from scannav import runs
from scannav.agent.config import NetworkConfig, TrainConfig
from scannav.agent.networks import ActorCritic
from scannav.agent.obs_spec import describe_observation_space
from scannav.cli import main
from scannav.configio import config_to_dict
from scannav.env import rewards as R
from scannav.env.config import EnvConfig
from scannav.env.scan_env import make_spaces
from scannav.eval.episodes import EpisodeRecord
from scannav.eval.evaluate import eval_env_config, summarize
from scannav.eval.watch import COLUMNS as EVAL_COLUMNS
from scannav.reproduce.report.build import QUICK_EPISODES, REPORT_NAME, SECTIONS, ReportConfig, build_report
from scannav.reproduce.report.flights import DEFAULT_ROWS, RowResult, Table, table_markdown

NET = NetworkConfig(conv1_channels=4, conv2_channels=8, hidden_units=32)
NOTES = "We train with CSS starts.\n\n- motivation 1.0 per metre (0.1 taught hovering)\n"


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _stand_in_policy(path, course: str, seed: int) -> None:
    """A random-init depth policy saved in the checkpoint format (nothing trained: the shipped ones are not yet)."""
    env_cfg = EnvConfig(obs_mode="depth")
    obs_space, act_space = make_spaces(eval_env_config(env_cfg))
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = ActorCritic(obs_space, act_space, NET)
    runs.save_checkpoint(path, {
        "train_config": TrainConfig(network=NET, torch_threads=1).to_dict(),
        "run_config": {"course": course, "env": config_to_dict(env_cfg),
                       "observation_space": describe_observation_space(obs_space)},
        "model": model.state_dict(), "optimizer": {}, "kl_beta": 1.0,
        "counters": {"update": 4, "global_step": 4000, "episodes": 50}, "rng": {}, "rollout": {}, "extra": {}})


def _write_csv(path, header, rows) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)


def _fixture_logs(folder, name: str, success: list[float]) -> None:
    """config.json, episodes.csv, evals.csv (one row per 1000 steps), progress.csv (50 s per 1000 steps), summary."""
    folder.mkdir(parents=True)
    (folder / "config.json").write_text(json.dumps({"course": name}))
    log = runs.EpisodeLog(folder / "episodes.csv", R.TERMS)
    rng = np.random.default_rng(0)
    log.append({"global_step": 100 * (k + 1), "env_index": 0, "return": float(rng.normal()), "length": 10 + k,
                **{f"reward_{t}": float(rng.normal()) for t in R.TERMS}, "success": bool(k % 3 == 0),
                "crash": False, "collision": False, "start_kind": "CSS"} for k in range(40))
    _write_csv(folder / "evals.csv", EVAL_COLUMNS,
               [[k + 1, 1000 * (k + 1), 20, 10000, s, 0.0, 1 - s, 0.0, s, 50, f"ckpt_{k + 1:06d}.pt", 0]
                for k, s in enumerate(success)])
    n = len(success)
    _write_csv(folder / "progress.csv", ["update", "global_step", "train_wall_s", "steps_per_s"],
               [[k + 1, 1000 * (k + 1), 50.0 * (k + 1), 20.0] for k in range(n)])
    (folder / "summary.json").write_text(json.dumps({
        "name": name, "course": name, "obs_mode": "depth", "start_mode": "CSS", "global_step": 1000 * n,
        "updates": n, "train_wall_s": 50.0 * n, "mean_steps_per_s": 20.0, "machine": "test box | 2 cores",
        "notes": f"fixture {name}"}))


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """(policies dir, logs dir, notes file): stand-ins for what `scannav ship` and training will leave."""
    root = tmp_path_factory.mktemp("report-inputs")
    pol = root / "policies"
    for k, name in enumerate(("static", "dynamic")):
        _stand_in_policy(pol / f"{name}.pt", name, k + 1)  # init seeds unlike the untrained baseline's 0
    logs = root / "logs"
    _fixture_logs(logs / "static", "static", [0.1, 0.5, 0.95, 0.9])  # reaches 90 % at step 3000, 150 s
    _fixture_logs(logs / "dynamic", "dynamic", [0.1, 0.3])  # never reaches 80 %
    notes = root / "notes.md"
    notes.write_text(NOTES)
    return pol, logs, notes


def _argv(inputs, out, logs=None):
    pol, default_logs, notes = inputs
    return ["report", "--quick", "--no-progress", "--out", str(out), "--policies", str(pol),
            "--logs", str(logs or default_logs), "--notes", str(notes)]


def _image_std(path) -> float:
    return float(np.asarray(Image.open(path).convert("RGB"), dtype=float).std())


def _leftovers(folder) -> list[str]:
    return [str(p) for p in folder.rglob("*") if ".tmp-" in p.name]


def _old_report(out):
    (out / "reports" / "figures").mkdir(parents=True)
    (out / REPORT_NAME).write_text("old report\n")
    (out / "reports" / "figures" / "stale.png").write_bytes(b"old figure")


def test_quick_report_end_to_end(inputs, tmp_path, capsys):
    out = tmp_path / "out"
    _old_report(out)
    assert main(_argv(inputs, out)) == 0
    printed = capsys.readouterr().out
    assert str((out / REPORT_NAME).resolve()) in printed
    assert "none of the" in printed and "ground-truth contact" in printed
    md = (out / REPORT_NAME).read_text()
    pos = [md.find(h + "\n") for h in SECTIONS]
    assert -1 not in pos and pos == sorted(pos), "every section header, in order"
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert {"reports/figures/learning_curves_static.png", "reports/figures/learning_curves_dynamic.png",
            "reports/figures/success_from_start.png", "reports/figures/map3d_static.png",
            "reports/figures/static_untrained_vs_trained_top.png",
            "reports/figures/dynamic_untrained_vs_trained_planes.png"} <= set(links)
    for link in links:
        assert not link.startswith("/") and (out / link).is_file(), link
        assert _image_std(out / link) > 5, f"{link} looks blank"
    figs = {p.name for p in (out / "reports" / "figures").iterdir()}
    assert figs == {link.rsplit("/", 1)[1] for link in links}, "no stale or unlinked figure"
    # Table 1: one row per trained policy and course plus an untrained row per course; targets computed.
    table1 = md[md.find(SECTIONS[0]):md.find(SECTIONS[1])]
    rows = [ln for ln in table1.splitlines()
            if re.match(r"\| (static|dynamic|unknown) \| .* \| \*\*\d+%\*\* \|", ln)]
    assert len(rows) == len(DEFAULT_ROWS) + 3
    assert "| unknown | static | static |" in md and "| unknown | dynamic | dynamic |" in md
    assert table1.count("untrained (random init)") >= 3
    # Generalisation: the specialists on unknown, test courses, static and dynamic, noise off and Kinect-like;
    # the general policy is not shipped here, so it is listed as such and not drawn.
    gen = md[md.find(SECTIONS[1]):md.find(SECTIONS[2])]
    assert "- general: **not shipped yet**" in gen and "Not drawn: the general policy is not shipped yet." in gen
    assert "- static: flown from `static.pt`; trained on static (unknown is zero-shot)" in gen
    for policy in ("static", "dynamic"):
        for course in ("unknown", "procgen d=0.5", "procgen d=1.0", "static", "dynamic"):
            for noise in ("off", "kinect"):
                assert f"| {policy} | {course} | {noise} | {QUICK_EPISODES} | **" in gen, (policy, course, noise)
    assert ">= 90% | not met" in md and ">= 80% | not met" in md and md.count("aim >= 50% | not met") == 2
    assert "0 of 4 targets met" in md
    assert ("Zero-shot on unknown: per the run configs, the static policy was trained on static, the dynamic "
            "policy was trained on dynamic, never on it.") in md
    # Logs: time to 90 % from evals.csv joined with progress.csv; dynamic never reaches 80 %.
    assert "| static | 90% | 3,000 | 2.5 min |" in md
    assert "| dynamic | 80% | not reached | not reached | best 30% |" in md
    assert "fixture static" in md and "test box / 2 cores" in md
    assert "ablation: not run yet" in md
    assert NOTES.rstrip("\n") in md
    assert "Quick mode" in md and "make report" in md
    assert _leftovers(tmp_path) == []


def test_corrupt_policy_leaves_previous_report(inputs, tmp_path, capsys):
    pol, logs, notes = inputs
    bad = tmp_path / "policies"
    bad.mkdir()
    (bad / "static.pt").write_bytes((pol / "static.pt").read_bytes())
    (bad / "dynamic.pt").write_bytes((pol / "dynamic.pt").read_bytes()[:200])  # truncated
    out = tmp_path / "out"
    _old_report(out)
    argv = _argv(inputs, out)
    argv[argv.index("--policies") + 1] = str(bad)
    assert main(argv) == 2
    assert "dynamic.pt" in capsys.readouterr().err
    assert (out / REPORT_NAME).read_text() == "old report\n"
    assert (out / "reports" / "figures" / "stale.png").read_bytes() == b"old figure"
    assert _leftovers(tmp_path) == []


def test_missing_policy_is_an_error(inputs, tmp_path, capsys):
    pol, _, _ = inputs
    only = tmp_path / "policies"
    only.mkdir()
    (only / "static.pt").write_bytes((pol / "static.pt").read_bytes())
    argv = _argv(inputs, tmp_path / "out")
    argv[argv.index("--policies") + 1] = str(only)
    assert main(argv) == 2
    assert "dynamic.pt" in capsys.readouterr().err and not (tmp_path / "out" / REPORT_NAME).exists()


def test_allow_missing_builds_a_partial_report_that_says_so(inputs, tmp_path, capsys):
    pol, _, _ = inputs
    only = tmp_path / "policies"
    only.mkdir()
    (only / "static.pt").write_bytes((pol / "static.pt").read_bytes())
    out = tmp_path / "out"
    argv = _argv(inputs, out) + ["--allow-missing"]
    argv[argv.index("--policies") + 1] = str(only)
    assert main(argv) == 0
    md = (out / REPORT_NAME).read_text()
    assert "**Partial report**" in md and "no shipped policy `dynamic`" in md
    assert "| static | static | static |" in md and "| unknown | static | static |" in md
    assert "| dynamic | dynamic |" not in md and "| unknown | dynamic |" not in md
    figs = {p.name for p in (out / "reports" / "figures").iterdir()}
    assert "learning_curves_static.png" in figs and "map3d_static.png" in figs
    assert not any("dynamic" in f for f in figs), figs
    # With nothing shipped there is no report to write, even when missing policies are allowed.
    empty = tmp_path / "none"
    empty.mkdir()
    argv[argv.index("--policies") + 1] = str(empty)
    argv[argv.index("--out") + 1] = str(tmp_path / "out2")
    assert main(argv) == 2
    assert "no shipped policy" in capsys.readouterr().err and not (tmp_path / "out2").exists()


def _failing_ablation(monkeypatch):
    """Ablation modules whose plot fails, standing in for a bug there."""
    table = types.ModuleType("scannav.reproduce.ablation.table")
    table.ablation_summary = lambda out_dir: {"CSS": {"runs": 1}}
    table.ablation_markdown = lambda summary: "| scheme | runs |\n|---|---|\n| CSS | 1 |\n"
    figure = types.ModuleType("scannav.reproduce.ablation.figure")

    def plot_ablation(out_dir, out_png):
        raise RuntimeError("ablation plot failed")

    figure.plot_ablation = plot_ablation
    monkeypatch.setitem(sys.modules, "scannav.reproduce.ablation.table", table)
    monkeypatch.setitem(sys.modules, "scannav.reproduce.ablation.figure", figure)


def _config(inputs, out, logs):
    pol, _, notes = inputs
    return ReportConfig(out_dir=out, policy_dir=pol, logs_dir=logs, notes=notes, episodes=QUICK_EPISODES, quick=True)


def test_failure_midway_keeps_previous_report(inputs, tmp_path, monkeypatch):
    # build_report directly: the CLI's `ablate` registrar imports the real ablation modules, replaced here.
    # (The ablation section itself, with the real module, is tested below without flying anything.)
    _, logs, _ = inputs
    logs2 = tmp_path / "logs"
    shutil.copytree(logs, logs2)
    (logs2 / "ablation" / "CSS-s0").mkdir(parents=True)
    out = tmp_path / "out"
    _old_report(out)
    # The ablation section comes after every flight and most figures: a failure there must leave nothing.
    _failing_ablation(monkeypatch)
    with pytest.raises(RuntimeError, match="ablation plot failed"):
        build_report(_config(inputs, out, logs2), progress=False)
    assert (out / REPORT_NAME).read_text() == "old report\n"
    assert {p.name for p in (out / "reports" / "figures").iterdir()} == {"stale.png"}
    assert _leftovers(tmp_path) == []


def test_ablation_section_with_the_real_module(inputs, tmp_path):
    """The real ablation modules: runs without evaluations are "not run yet"; evaluated ones are drawn."""
    from scannav.reproduce.report.build import _section_ablation

    logs = tmp_path / "logs"
    (logs / "ablation" / "CSS-s0").mkdir(parents=True)
    (tmp_path / "fig" / "reports" / "figures").mkdir(parents=True)
    cfg = _config(inputs, tmp_path / "out", logs)
    assert "ablation: not run yet" in "\n".join(_section_ablation(cfg, tmp_path / "fig"))
    for run in ("CSS-s0", "RSP-s0"):
        folder = logs / "ablation" / run
        folder.mkdir(exist_ok=True)
        _write_csv(folder / "evals.csv", EVAL_COLUMNS,
                   [[k, 1000 * k, 20, 10000, s, 0.0, 1 - s, 0.0, s, 50, f"ckpt_{k:06d}.pt", 0]
                    for k, s in enumerate([0.0, 0.4, 0.9])])
    md = "\n".join(_section_ablation(cfg, tmp_path / "fig"))
    assert "not run yet" not in md and "](reports/figures/ablation.png)" in md
    assert _image_std(tmp_path / "fig" / "reports" / "figures" / "ablation.png") > 5


def _result(course: str, controller: str, successes: int, n: int = 20):
    recs = [EpisodeRecord(np.zeros((2, 3)), np.zeros(2), {t: 0.0 for t in R.TERMS}, 0.0, 10, k < successes,
                          False, False, k >= successes, 1.0, 2.5 if k < successes else None) for k in range(n)]
    return summarize(course, controller, recs)


def test_targets_are_computed_not_hard_coded():
    static, dynamic, unk_s, unk_d = DEFAULT_ROWS
    rows = [RowResult(static, "static", "static", _result("static", "static", 18)),      # 90 % >= 90 %
            RowResult(dynamic, "dynamic", "dynamic", _result("dynamic", "dynamic", 15)),  # 75 % < 80 %
            RowResult(unk_s, "static", "static", _result("unknown", "static", 10)),       # 50 % >= 50 %
            RowResult(unk_d, "dynamic", "dynamic", _result("unknown", "dynamic", 9))]     # 45 % < 50 %
    base = {c: RowResult(None, "untrained (random init)", None, _result(c, "untrained", 0))
            for c in ("static", "dynamic", "unknown")}
    md = table_markdown(Table(rows, base, {}, 20))
    assert "| static | static | static | **90%** | >= 90% | met |" in md
    assert "| dynamic | dynamic | dynamic | **75%** | >= 80% | not met |" in md
    assert "| unknown | static | static | **50%** | aim >= 50% | met |" in md
    assert "| unknown | dynamic | dynamic | **45%** | aim >= 50% | not met |" in md
    assert md.count("| untrained (random init) | - | **0%** | - | - |") == 3
    assert "| 2.5 |" in md
