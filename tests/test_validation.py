"""``scannav validate``: validation seeds disjoint from training and the report, the ONNX flight, the CLI."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from scannav.cli import main as cli_main
from scannav.eval import generalisation as G
from scannav.eval import validation as V
from scannav.eval.episodes import fly_episode
from scannav.eval.evaluate import make_eval_env
from scannav.policies import POLICY_DIR
from scannav.world.course_yaml import load_course
from scannav.world.mirror import mirror_course
from scannav.world.procgen import ProcgenConfig, generate_course

pytestmark = pytest.mark.usefixtures("one_torch_thread")

GENERAL_PT = Path(POLICY_DIR) / "general.pt"
GENERAL_ONNX = Path(POLICY_DIR) / "general.onnx"
SMALL = dict(episodes=2, fixed_episodes=2, difficulties=(0.5,), courses=("static",), mirrored=("tiny",),
             hall_difficulties=(0.5,))
"""Two generated courses at d=0.5, two one-hall ones, two static episodes and two on tiny's mirror image: full
flights, a few seconds each."""
ROWS = ["procgen d=0.5", "procgen hall d=0.5", "static", "tiny, mirrored"]


# --------------------------------------------------------------------------- seeds


def test_validation_seeds_are_disjoint_from_training_the_report_and_table_1():
    specs = V.validation_specs(False, episodes=V.MAX_VALIDATION_EPISODES, fixed_episodes=20)
    gen = [s for s in specs if s.procgen]
    assert [(s.difficulty, s.hall) for s in gen] == [(0.5, False), (1.0, False), (0.5, True)]
    assert gen[-1].label == "procgen hall d=0.5"
    train = G.training_seed_range()
    report = [s for s in G.default_specs(V.MAX_VALIDATION_EPISODES) if s.procgen]
    for s in gen:
        seeds = s.course_seeds()
        assert seeds[0] == 2_000_000 and min(seeds) >= train.stop
        assert all(max(r.course_seeds()) < min(seeds) for r in report)
    fixed = [s for s in specs if not s.procgen]
    assert [(s.course, s.mirrored) for s in fixed] == \
        [(c, False) for c in ("static", "dynamic", "unknown", "corridor", "slalom", "tiny")] + \
        [(c, True) for c in ("static", "dynamic", "slalom", "tiny")]
    assert [s.label for s in fixed[-4:]] == [f"{c}, mirrored" for c in ("static", "dynamic", "slalom", "tiny")]
    assert all(s.episode_seed_base == 10_000 > 99 for s in specs)  # Table 1 and the report fly 0..99
    with pytest.raises(ValueError, match="episodes must be an integer"):
        V.validation_specs(False, episodes=V.MAX_VALIDATION_EPISODES + 1)


def test_a_goal_conditioned_policy_flies_unknown_with_5_m_waypoints():
    blind = {s.label: s for s in V.validation_specs(False)}
    goal = {s.label: s for s in V.validation_specs(True)}
    assert "unknown" in blind and blind["unknown"].waypoint_spacing_m is None
    assert "unknown, 5 m waypoints" in goal and goal["unknown, 5 m waypoints"].waypoint_spacing_m == 5.0
    assert goal["static"].waypoint_spacing_m is None  # the policy's own spacing elsewhere, as in the report


@pytest.mark.parametrize("kwargs, match", [
    (dict(episodes=0), "episodes must be"), (dict(episodes=True), "episodes must be"),
    (dict(fixed_episodes=-1), "fixed_episodes must be"), (dict(difficulties=(1.5,)), "difficulty must be"),
    (dict(difficulties=(float("nan"),)), "difficulty must be"), (dict(courses=("",)), "fixed course must be"),
    (dict(difficulties=(), hall_difficulties=(), fixed_episodes=0), "no rows"),
    (dict(courses=("static", "static")), "unique"), (dict(hall_difficulties=(2.0,)), "difficulty must be"),
])
def test_bad_validation_arguments_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        V.validation_specs(False, **kwargs)


def test_another_draw_moves_every_row_to_its_seeds():
    """An independent draw (``seed_base``, ``episode_seed_base``): course k is generator seed base + k, episode k
    reset seed base + k, on every row; the defaults stay those every earlier candidate was chosen on."""
    kw = dict(episodes=3, fixed_episodes=2, repainted=("static",), repainted_difficulties=(1.0,))
    default = V.validation_specs(True, **kw)
    moved = V.validation_specs(True, **kw, seed_base=2_500_000, episode_seed_base=30_000)
    assert [s.label for s in moved] == [s.label for s in default]
    for d, m in zip(default, moved):
        assert d.episode_seed_base == 10_000 and m.episode_seed_base == 30_000
        if m.procgen:
            assert d.course_seeds() == [2_000_000, 2_000_001, 2_000_002]
            assert m.course_seeds() == [2_500_000, 2_500_001, 2_500_002]


@pytest.mark.parametrize("kwargs, match", [
    (dict(seed_base=1_000_000), r"seed_base must be an integer in \[2000000, "),  # the report's test courses
    (dict(seed_base=0), "below 2000000 lie training and the report"),
    (dict(seed_base=True), "seed_base must be"), (dict(seed_base=2.5e6), "seed_base must be"),
    (dict(seed_base=V.MAX_SEED), "seed_base must be"),
    (dict(episode_seed_base=0), "below 10000 lie Table 1"), (dict(episode_seed_base=None), "episode_seed_base"),
    (dict(episode_seed_base=V.MAX_SEED - 19), "episode_seed_base must be"),  # 20 fixed episodes overflow
])
def test_a_draw_below_the_defaults_or_past_int32_is_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        V.validation_specs(False, **kwargs)


def test_course_spec_checks_its_episode_seed_base():
    with pytest.raises(ValueError, match="episode_seed_base must be an integer >= 0"):
        G.CourseSpec("s", course="static", episode_seed_base=-1)
    with pytest.raises(ValueError, match="episode_seed_base"):
        G.CourseSpec("s", course="static", episode_seed_base=1.5)


# --------------------------------------------------------------------------- candidates


def test_candidates_expand_from_files_and_folders(tmp_path):
    cand = tmp_path / "cand"
    cand.mkdir()
    for n in (2, 1):
        (cand / f"ckpt_00000{n}.pt").write_bytes(b"x")
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "ckpt_000007.pt").write_bytes(b"x")
    got = V.expand_candidates([cand, run, GENERAL_ONNX])
    assert got == [cand / "ckpt_000001.pt", cand / "ckpt_000002.pt", run / "checkpoints" / "ckpt_000007.pt",
                   GENERAL_ONNX]
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no ckpt_"):
        V.expand_candidates([tmp_path / "empty"])
    with pytest.raises(FileNotFoundError, match="no such checkpoint"):
        V.expand_candidates([tmp_path / "missing.pt"])
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(ValueError, match="neither a .pt"):
        V.expand_candidates([tmp_path / "notes.txt"])
    with pytest.raises(ValueError, match="at least one"):
        V.expand_candidates([])


def test_best_takes_the_highest_mean_and_the_first_of_equals():
    a = V.CandidateResult("a", "onnx", {"x": 0.5, "y": 0.5})
    b = V.CandidateResult("b", "onnx", {"x": 1.0, "y": 0.0})
    c = V.CandidateResult("c", "onnx", {"x": 1.0, "y": 0.25})
    assert V.best([a, b]).path == "a" and V.best([a, b, c]).path == "c"
    with pytest.raises(ValueError, match="no results"):
        V.best([])
    goal = V.CandidateResult("g", "onnx", {"x": 0.0, "unknown, 5 m waypoints": 1.0})
    with pytest.raises(ValueError, match="different rows"):
        V.best([a, goal])
    assert [r.path for r in V.best_by_rows([a, goal, c])] == ["c", "g"]


# --------------------------------------------------------------------------- flights


@pytest.fixture(scope="module")
def validated():
    """The shipped general policy validated from its .pt (exported to ONNX on the fly) and from its .onnx."""
    return V.validate([GENERAL_PT, GENERAL_ONNX], **SMALL)


def test_a_checkpoint_is_flown_from_its_onnx_export(validated):
    from_pt, from_onnx = validated
    assert from_pt.flown_as == from_onnx.flown_as == "onnx"
    # The shipped .onnx was exported from the shipped .pt: the same graph, so the same flights.
    assert from_pt.steps == from_onnx.steps and from_pt.success == from_onnx.success
    assert list(from_pt.success) == ROWS
    assert from_pt.episodes == {r: 2 for r in ROWS}


def test_validation_flies_the_documented_seeds(validated):
    """Flown here by hand from the seed contract: course 2,000,000 + k, reset seed 10,000 + k."""
    from scannav.agent.inference import load_policy

    pol = load_policy(GENERAL_ONNX)
    fn = pol.policy_fn(deterministic=True)
    cfg = G.generalisation_env_config(pol, G.NOISE_OFF)
    steps, ok, hall_steps, hall_ok = [], [], [], []
    for k in range(2):
        for gen, s, o in ((None, steps, ok), (ProcgenConfig(hall_prob=1.0), hall_steps, hall_ok)):
            env = make_eval_env(generate_course(2_000_000 + k, 0.5, gen), cfg)
            rec = fly_episode(env, fn, seed=10_000 + k)
            env.close()
            s.append(rec.length)
            o.append(rec.success)
    env = make_eval_env("static", cfg)
    recs = [fly_episode(env, fn, seed=10_000 + k) for k in range(2)]
    env.close()
    env = make_eval_env(mirror_course(load_course("tiny")), cfg)
    mirrored = [fly_episode(env, fn, seed=10_000 + k) for k in range(2)]
    env.close()
    res = validated[1]
    assert res.steps == {"procgen d=0.5": steps, "procgen hall d=0.5": hall_steps,
                         "static": [r.length for r in recs], "tiny, mirrored": [r.length for r in mirrored]}
    assert res.success == {"procgen d=0.5": sum(ok) / 2, "procgen hall d=0.5": sum(hall_ok) / 2,
                           "static": sum(r.success for r in recs) / 2,
                           "tiny, mirrored": sum(r.success for r in mirrored) / 2}
    # Each row's failure shares come from the same flights: ground-truth contact, and the step limit.
    assert res.crashes["static"] == sum(r.crash for r in recs) / 2
    assert res.timeouts["static"] == sum(r.truncated for r in recs) / 2
    assert res.timeouts["tiny, mirrored"] == sum(r.truncated for r in mirrored) / 2
    assert set(res.crashes) == set(res.timeouts) == set(res.success)


def test_onnx_cannot_be_flown_as_pt():
    with pytest.raises(ValueError, match="cannot be flown as a .pt"):
        V.validate([GENERAL_ONNX], flown_as="pt", **SMALL)
    with pytest.raises(ValueError, match="flown_as must be one of"):
        V.validate([GENERAL_ONNX], flown_as="tflite", **SMALL)


# --------------------------------------------------------------------------- CLI


def test_cli_prints_and_writes_the_same_json(tmp_path, capsys):
    out = tmp_path / "val.json"
    code = cli_main(["validate", str(GENERAL_ONNX), "--episodes", "1", "--fixed-episodes", "1", "--difficulties",
                     "0.5", "--courses", "static", "--mirrored", "tiny", "--hall-difficulties", "", "--max-steps", "60",
                     "--out", str(out),
                     "--no-progress"])
    assert code == 0
    lines = capsys.readouterr().out.strip().splitlines()
    doc = json.loads(lines[-1])
    assert json.loads(out.read_text()) == doc
    assert doc["best"] == [str(GENERAL_ONNX)] and doc["generator_seed_base"] == 2_000_000
    steps = doc["candidates"][0]["steps"]
    assert list(steps) == ["procgen d=0.5", "static", "tiny, mirrored"] and all(len(v) == 1 and 0 < v[0] <= 60 for v in steps.values())
    assert lines[0].startswith("general.onnx (onnx") and "timeouts" in lines[0]
    cand = doc["candidates"][0]
    assert list(cand["crashes"]) == list(cand["timeouts"]) == list(steps)


def test_cli_bad_input_exits_2_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "val.json"
    base = ["--episodes", "1", "--fixed-episodes", "0", "--difficulties", "0.5", "--no-progress"]
    assert cli_main(["validate", str(tmp_path / "nope.pt"), "--out", str(out), *base]) == 2
    assert "no such checkpoint" in capsys.readouterr().err
    assert cli_main(["validate", str(GENERAL_ONNX), "--out", str(tmp_path / "no" / "v.json"), *base]) == 2
    assert "existing folder" in capsys.readouterr().err
    assert cli_main(["validate", str(GENERAL_ONNX), "--noise", "loud", *base]) == 2
    assert "--noise must be one of" in capsys.readouterr().err
    assert cli_main(["validate", str(GENERAL_ONNX), "--episodes", "0", "--out", str(out),
                     "--fixed-episodes", "0", "--no-progress"]) == 2
    assert "episodes must be" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_cli_flies_another_draw_and_records_its_seeds(tmp_path, capsys):
    """Flown here by hand: generated course 2,500,000 with reset seed 30,000, and static with reset seed 30,000."""
    from scannav.agent.inference import load_policy

    out = tmp_path / "val.json"
    assert cli_main(["validate", str(GENERAL_ONNX), "--episodes", "1", "--fixed-episodes", "1", "--difficulties",
                     "0.5", "--courses", "static", "--mirrored", "", "--hall-difficulties", "", "--max-steps", "80",
                     "--seed-base", "2500000", "--episode-seed-base", "30000", "--out", str(out),
                     "--no-progress"]) == 0
    doc = json.loads(out.read_text())
    assert (doc["generator_seed_base"], doc["episode_seed_base"]) == (2_500_000, 30_000)
    pol = load_policy(GENERAL_ONNX)
    fn = pol.policy_fn(deterministic=True)
    cfg = G.generalisation_env_config(pol, G.NOISE_OFF, max_steps=80)
    lengths = []
    for course in (generate_course(2_500_000, 0.5), "static"):
        env = make_eval_env(course, cfg)
        lengths.append(fly_episode(env, fn, seed=30_000).length)
        env.close()
    assert doc["candidates"][0]["steps"] == {"procgen d=0.5": lengths[:1], "static": lengths[1:]}
    # A draw below the defaults is refused before anything is flown or written.
    assert cli_main(["validate", str(GENERAL_ONNX), "--episodes", "1", "--fixed-episodes", "0", "--difficulties",
                     "0.5", "--seed-base", "1000000", "--out", str(tmp_path / "bad.json"), "--no-progress"]) == 2
    assert "seed_base must be an integer in [2000000, " in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["val.json"]


def test_a_folder_of_checkpoints_is_validated_in_name_order(tmp_path):
    cand = tmp_path / "cand"
    cand.mkdir()
    for n in (1, 2):
        shutil.copy(GENERAL_PT, cand / f"ckpt_00000{n}.pt")
    res = V.validate([cand], episodes=1, fixed_episodes=0, difficulties=(0.5,), max_steps=40)
    assert [Path(r.path).name for r in res] == ["ckpt_000001.pt", "ckpt_000002.pt"]
    assert res[0].steps == res[1].steps and 0 < res[0].steps["procgen d=0.5"][0] <= 40


def test_cli_help_quotes_the_library_defaults(capsys):
    """The parser does not import the library (start-up cost), so its help texts quote the defaults: check them."""
    import inspect

    from scannav.cli import validate as cli_validate

    with pytest.raises(SystemExit):
        cli_main(["validate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    defaults = inspect.signature(V.validate).parameters
    for opt in cli_validate.ROW_OPTIONS:
        d = defaults[opt].default
        shown = (",".join(map(str, d)) or "none") if isinstance(d, tuple) else str(d)
        assert f"(default {shown})" in text, (opt, shown)
    assert "{onnx,pt}" in text and V.FLOWN_AS == ("onnx", "pt")

