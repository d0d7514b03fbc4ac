"""How often a generated chain turns or changes storey (`ProcgenConfig.topology_prob`, `scannav courses generate
--topology-prob`, `scannav train --topology-prob`): more topology modules as the probability rises, none at 0,
the default's courses unchanged, and bad values refused by name before anything is written."""

from __future__ import annotations

import pytest

import yaml

from scannav.cli import main
from scannav.env.procgen_env import ProcgenEnvConfig
from scannav.world.course_yaml import load_course
from scannav.world.procgen import ProcgenConfig, ProcgenError, generate_course, generate_course_dict
from scannav.world.procgen.config import TOPOLOGY_PROB_CAP

from course_helpers import fly_oracle, oracle_step_budget

TOPOLOGY_TAGS = ("_turn", "_uturn", "_stairs")
"""Area-name endings of the topology modules (L-turn, U-turn, staircase up or down)."""


def topology_share(cfg: ProcgenConfig, seeds=range(40), difficulty=0.5) -> float:
    """Share of the route areas (goal excluded) that are turns or staircases, over ``seeds``."""
    topo = total = 0
    for seed in seeds:
        names = [a["name"] for a in generate_course_dict(seed, difficulty, cfg)["areas"] if not a["name"].endswith("_goal")]
        topo += sum(any(t in n for t in TOPOLOGY_TAGS) for n in names)
        total += len(names)
    return topo / total


def test_area_tags_name_every_topology_module():
    """The tags above do find the topology modules (else the share test below would compare zeros)."""
    names = {a["name"].split("_", 1)[1] for s in range(60) for a in generate_course_dict(s, 1.0)["areas"]}
    assert {"turn", "stairs_up"} <= names or {"turn", "stairs_down"} <= names, sorted(names)


def test_topology_share_rises_with_the_probability():
    none = topology_share(ProcgenConfig(topology_prob=0.0))
    default = topology_share(ProcgenConfig())
    many = topology_share(ProcgenConfig(topology_prob=0.8))
    assert none == 0.0
    # At difficulty 0.5 the chance before each module is p (0.5 + 0.5) = p, capped at 0.9: 0.35 against 0.8.
    assert 0.1 < default < many - 0.1, (default, many)
    # docs/course_format.md ("Turns and storeys"): about a fifth at the default, about a third at 0.8.
    assert 0.15 < default < 0.25 and 0.3 < many < 0.4, (default, many)


def test_default_topology_prob_leaves_every_seed_as_it_was():
    for seed in range(10):
        assert generate_course_dict(seed, 0.7) == generate_course_dict(seed, 0.7, ProcgenConfig(topology_prob=0.35))


def test_turn_heavy_courses_stay_flyable():
    """The scripted route follower still reaches the goal when most modules are turns and staircases."""
    cfg = ProcgenConfig(topology_prob=1.0)
    results = [fly_oracle(c, oracle_step_budget(c)) for c in
               (generate_course(4300 + k, (0.0, 0.5, 1.0)[k % 3], cfg) for k in range(12))]
    assert sum(ok for ok, _ in results) >= 11, [why for ok, why in results if not ok]


def test_help_gives_the_generator_defaults():
    assert ProcgenConfig.topology_prob == 0.35 and TOPOLOGY_PROB_CAP == 0.9  # the numbers in both CLIs' help


def test_bad_topology_prob_is_refused_by_name(tmp_path, capsys):
    for bad in (-0.1, 1.5, float("nan"), True, "often"):
        with pytest.raises(ProcgenError, match="topology_prob"):
            generate_course_dict(1, 0.5, ProcgenConfig(topology_prob=bad))
        with pytest.raises(ValueError, match="generator.topology_prob"):
            ProcgenEnvConfig(generator=ProcgenConfig(topology_prob=bad))
    out = tmp_path / "c.yaml"
    assert main(["courses", "generate", "--seed", "3", "--topology-prob", "2", "--out", str(out)]) == 2
    assert "topology_prob" in capsys.readouterr().err and not out.exists()
    assert main(["courses", "generate", "--seed", "3", "--topology-prob", "0.8", "--out", str(out)]) == 0
    assert load_course(str(out)).name
    assert generate_course_dict(3, 0.5, ProcgenConfig(topology_prob=0.8))["areas"] == \
        yaml.safe_load(out.read_text())["areas"]
    base = ["train", "--total-steps", "32", "--envs", "2", "--horizon", "16", "--threads", "1", "--no-progress",
            "--runs-dir", str(tmp_path)]
    assert main(base + ["--course", "tiny", "--topology-prob", "0.5", "--name", "t1"]) == 2
    assert "--topology-prob needs --course procgen" in capsys.readouterr().err
    assert main(base + ["--course", "procgen", "--topology-prob", "-1", "--name", "t2"]) == 2
    assert "topology_prob" in capsys.readouterr().err
    assert not (tmp_path / "t1").exists() and not (tmp_path / "t2").exists()
    assert main(base + ["--course", "procgen", "--obs", "depth", "--pool", "2", "--topology-prob", "0.6",
                        "--name", "ok"]) == 0
    from scannav import runs

    assert runs.read_run_config(tmp_path / "ok")["procgen"]["generator"]["topology_prob"] == 0.6
    assert main(base + ["--resume", "--name", "ok", "--topology-prob", "0.6"]) == 2
    assert "--topology-prob belongs to a fresh run" in capsys.readouterr().err
