"""How often a generated chain turns or changes storey (`ProcgenConfig.topology_prob`, `scannav courses generate
--topology-prob`, `scannav train --topology-prob`): more topology modules as the probability rises, none at 0,
the default's courses unchanged, and bad values refused by name before anything is written."""

from __future__ import annotations

import pytest
import yaml

from scannav.cli import main
from scannav.world.course_yaml import load_course
from scannav.world.procgen import ProcgenConfig, generate_course, generate_course_dict
from scannav.world.procgen.config import TOPOLOGY_PROB_CAP

from course_helpers import check_generator_option_cli, check_probability_field_refused, fly_oracle, oracle_step_budget

TOPOLOGY_TAGS = ("_turn", "_stairs")
"""Area-name tags of the topology modules: ``area<k>_turn`` for an L-turn or a U-turn, ``area<k>_stairs_up`` or
``_stairs_down`` for a staircase."""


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


def test_help_gives_the_generator_defaults(capsys):
    """Both CLIs' --topology-prob help states the generator's cap and default, from the code's values."""
    for command in (["courses", "generate"], ["train"]):
        with pytest.raises(SystemExit):
            main(command + ["--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert f"capped at {TOPOLOGY_PROB_CAP} (default: the generator's {ProcgenConfig.topology_prob})" in text, command


def test_bad_topology_prob_is_refused_by_name(tmp_path, capsys):
    check_probability_field_refused("topology_prob")
    check_generator_option_cli(tmp_path, capsys, "--topology-prob", "topology_prob", bad="2", good="0.6")
    out = tmp_path / "c.yaml"
    assert main(["courses", "generate", "--seed", "3", "--topology-prob", "0.8", "--out", str(out)]) == 0
    assert load_course(str(out)).name
    assert generate_course_dict(3, 0.5, ProcgenConfig(topology_prob=0.8))["areas"] == \
        yaml.safe_load(out.read_text())["areas"]
