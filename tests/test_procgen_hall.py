"""One-hall layouts of the generator (`ProcgenConfig.hall_prob`, `scannav courses generate --hall`,
`scannav train --hall-prob`): the paper's static and dynamic courses are one 9 m hall with areas down it
(§4.1, Figures 5-8), the generator's chains change width, turn and climb between modules.

Independent truths: the loader's checks (every course validates), the areas' footprints (one width, one
straight axis), the element list (no junction walls), a ground-truth flight of the privileged route
follower, and the old seeds' documents, which must not change."""

from __future__ import annotations

import numpy as np
import pytest

from scannav.cli import main
from scannav.env.procgen_env import ProcgenEnvConfig
from scannav.world.course_yaml import load_course
from scannav.world.procgen import (HALL_HALF_M, TOPOLOGY_MODULES, ProcgenConfig, ProcgenError, generate_course,
                                   generate_course_dict)

from course_helpers import fly_oracle, oracle_step_budget

HALL = ProcgenConfig(hall_prob=1.0)
DIFFICULTIES = (0.0, 0.25, 0.5, 0.75, 1.0)


def _hall_docs(n: int, first: int = 500) -> list[dict]:
    return [generate_course_dict(first + k, DIFFICULTIES[k % 5], HALL) for k in range(n)]


def test_hall_prob_zero_leaves_every_seed_as_it_was():
    """hall_prob = 0 (the default) draws nothing: the documents of the default config, seed for seed."""
    zero = ProcgenConfig(hall_prob=0.0)
    for k in range(12):
        d = DIFFICULTIES[k % 5]
        assert generate_course_dict(3000 + k, d, zero) == generate_course_dict(3000 + k, d)
    assert "one hall" not in generate_course_dict(3000, 0.5)["description"]


def test_a_hall_is_one_width_down_one_straight_axis_with_open_junctions():
    for doc in _hall_docs(40):
        assert "one hall" in doc["description"]
        lo = np.array([a["lo"][:2] for a in doc["areas"]])
        hi = np.array([a["hi"][:2] for a in doc["areas"]])
        # The hall's axis: the areas follow each other along it; across it every area spans the same width.
        axis = int(np.argmax(np.ptp(np.concatenate([lo, hi]), axis=0)))
        across = 1 - axis
        assert np.ptp(lo[:, across]) < 1e-6 and np.ptp(hi[:, across]) < 1e-6, doc["name"]
        half = 0.5 * (hi[0, across] - lo[0, across])
        assert HALL_HALF_M[0] - 1e-3 <= half <= HALL_HALF_M[1] + 1e-3
        order = np.argsort(lo[:, axis])
        assert np.allclose(hi[order[:-1], axis], lo[order[1:], axis], atol=1e-3) or \
            np.allclose(lo[order[:-1], axis], hi[order[1:], axis], atol=1e-3)  # consecutive, no gaps
        assert len({a["lo"][2] for a in doc["areas"]}) == 1  # one storey
        kinds = [a["name"].split("_", 1)[1] for a in doc["areas"]]
        assert kinds[-1] == "goal" and not {"corridor", "turn", "stairs_up", "stairs_down", "link"} & set(kinds)
        assert not set(kinds) & set(TOPOLOGY_MODULES)
        # Only the start and goal walls close the hall's ends: no junction wall between its areas.
        assert sum(e["name"].startswith("face_wall") for e in doc["elements"]) == 2, doc["name"]


def test_hall_courses_validate_and_the_route_follower_flies_them():
    """Each document loads with the course loader's checks, and the privileged route follower (waiting for
    movers) reaches the goal without contact on >= 95% of 30 hall courses; measured: 30/30."""
    fails = []
    for k, doc in enumerate(_hall_docs(30, first=700)):
        c = generate_course(700 + k, DIFFICULTIES[k % 5], HALL)
        assert c.name == doc["name"] and len(c.areas) == len(doc["areas"])
        ok, why = fly_oracle(c, oracle_step_budget(c))
        if not ok:
            fails.append((c.name, why))
    assert len(fails) <= 1, fails


def test_hall_prob_mixes_layouts():
    """hall_prob = 0.5: about half of 60 courses are halls (binomial: 30 +- 11 at 3 sigma)."""
    cfg = ProcgenConfig(hall_prob=0.5)
    n = sum("one hall" in generate_course_dict(900 + k, 0.5, cfg)["description"] for k in range(60))
    assert 19 <= n <= 41, n


@pytest.mark.parametrize("bad", [-0.1, 1.5, float("nan"), True, "0.5"])
def test_bad_hall_prob_is_a_clear_error(bad):
    with pytest.raises(ProcgenError, match="hall_prob must be a number in"):
        generate_course_dict(1, 0.5, ProcgenConfig(hall_prob=bad))
    with pytest.raises(ValueError, match="generator.hall_prob must be a number in"):
        ProcgenEnvConfig(generator=ProcgenConfig(hall_prob=bad))


def test_cli_generate_hall_and_train_hall_prob(tmp_path, capsys):
    out = tmp_path / "h.yaml"
    assert main(["courses", "generate", "--seed", "4", "--difficulty", "0.5", "--hall", "--out", str(out)]) == 0
    c = load_course(str(out))
    np.testing.assert_array_equal(c.geometry.center_m, generate_course(4, 0.5, HALL).geometry.center_m)
    base = ["--course", "procgen", "--obs", "depth", "--envs", "2", "--horizon", "16", "--threads", "1",
            "--no-progress", "--runs-dir", str(tmp_path), "--total-steps", "32", "--pool", "2"]
    assert main(["train", *base, "--name", "h", "--hall-prob", "0.5"]) == 0
    from scannav import runs

    assert runs.read_run_config(tmp_path / "h")["procgen"]["generator"]["hall_prob"] == 0.5
    capsys.readouterr()
    # Bad values and misplaced uses are refused before any run folder is made.
    assert main(["train", *base, "--name", "bad", "--hall-prob", "2"]) == 2
    assert "hall_prob must be a number in [0, 1]" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()
    assert main(["train", *base[2:], "--course", "tiny", "--name", "t", "--hall-prob", "0.5"]) == 2
    assert "--hall-prob needs --course procgen" in capsys.readouterr().err and not (tmp_path / "t").exists()
    assert main(["train", "--resume", "--name", "h", "--runs-dir", str(tmp_path), "--hall-prob", "0.5"]) == 2
    assert "--hall-prob belongs to a fresh run" in capsys.readouterr().err


def test_a_hall_row_flies_one_hall_courses_and_needs_a_difficulty():
    from scannav.eval.generalisation import CourseSpec, generated_course

    spec = CourseSpec("procgen hall d=0.5", difficulty=0.5, episodes=2, hall=True)
    seed = spec.course_seeds()[0]
    np.testing.assert_array_equal(generated_course(spec, seed).route_m, generate_course(seed, 0.5, HALL).route_m)
    plain = CourseSpec("procgen d=0.5", difficulty=0.5, episodes=2)
    np.testing.assert_array_equal(generated_course(plain, seed).route_m, generate_course(seed, 0.5).route_m)
    assert not np.array_equal(generate_course(seed, 0.5).route_m, generate_course(seed, 0.5, HALL).route_m)
    with pytest.raises(ValueError, match="hall must be a bool and needs difficulty"):
        CourseSpec("static hall", course="static", hall=True)
