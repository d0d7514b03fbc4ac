"""The generator's module vocabulary (``ProcgenConfig.modules``, ``--modules`` of ``scannav courses generate`` and
``scannav train``): names are checked, the chain draws only what is named, and a repeated name is drawn
proportionally more often."""

from __future__ import annotations

import collections

import pytest

from scannav.env.procgen_env import ProcgenEnvConfig
from scannav.world.procgen import (ALL_MODULES, ProcgenConfig, ProcgenError, generate_course_dict, parse_modules)

from course_helpers import check_generator_option_cli


def _area_kinds(doc) -> list[str]:
    """Module kind of each area of a generated course document (areas are named ``area<k>_<kind>``)."""
    return [a["name"].split("_", 1)[1] for a in doc["areas"]]


def test_parse_modules_splits_strips_and_keeps_repeats():
    assert parse_modules("trees, movers,movers") == ("trees", "movers", "movers")
    for bad in ("", "trees,,nets", " , "):
        with pytest.raises(ProcgenError, match="--modules"):
            parse_modules(bad)


@pytest.mark.parametrize("cfg, match", [
    (ProcgenConfig(modules=("trees", "bogus")), r"unknown modules \['bogus'\]"),
    (ProcgenConfig(modules=()), "at least one module"),
    (ProcgenConfig(modules=["trees"]), "tuple of module names"),
    (ProcgenConfig(modules=("movers",), movers=False), "other than movers"),
    (ProcgenConfig(modules=("l_turn", "stairs"), hall_prob=0.3), "one-hall courses"),
])
def test_bad_vocabularies_are_refused_by_name(cfg, match):
    with pytest.raises(ProcgenError, match=match):
        generate_course_dict(3, 0.5, cfg)
    # The env config refuses it too, before a run folder exists, naming its own field.
    with pytest.raises(ValueError, match=r"ProcgenEnvConfig\.generator\.modules"):
        ProcgenEnvConfig(generator=cfg)


def test_chains_draw_only_the_named_modules():
    for seed in range(12):
        doc = generate_course_dict(4000 + seed, (seed % 3) / 2, ProcgenConfig(modules=("pillars", "crates")))
        kinds = _area_kinds(doc)
        assert kinds[-1] == "goal" and set(kinds[:-1]) <= {"pillars", "crates"}, kinds
        # No topology name: the chain runs straight on one storey, every area at floor level.
        assert all(a["lo"][2] == pytest.approx(doc["areas"][0]["lo"][2]) for a in doc["areas"])


def test_a_repeated_name_is_drawn_proportionally_more_often():
    def mover_share(modules):
        c = collections.Counter()
        for seed in range(40):
            c.update(_area_kinds(generate_course_dict(5000 + seed, 1.0, ProcgenConfig(modules=modules))))
        return c["movers"] / (c["movers"] + c["trees"])

    # Measured 0.51 and 0.70 (expected 1/2 and 2/3; about 300 modules each, a binomial sd of 0.03).
    assert 0.40 < mover_share(("trees", "movers")) < 0.60
    assert 0.58 < mover_share(("trees", "movers", "movers")) < 0.76


def test_the_default_vocabulary_is_every_module_once():
    assert ProcgenConfig().modules == ALL_MODULES and len(set(ALL_MODULES)) == len(ALL_MODULES)


def test_modules_on_the_command_line(tmp_path, capsys):
    check_generator_option_cli(tmp_path, capsys, "--modules", "modules", bad="trees,bogus", good="trees,nets,nets",
                               stored=["trees", "nets", "nets"])


def test_generated_file_holds_only_the_named_modules(tmp_path):
    import yaml

    from scannav.cli import main

    out = tmp_path / "c.yaml"
    assert main(["courses", "generate", "--seed", "7", "--difficulty", "0.8", "--modules", "windows,u_turn",
                 "--out", str(out)]) == 0
    kinds = _area_kinds(yaml.safe_load(out.read_text()))
    assert set(kinds) <= {"windows", "turn", "goal"} and "windows" in kinds


def test_help_and_docs_name_every_module():
    import re
    from pathlib import Path

    from scannav.cli._common import MODULES_HELP

    listed = MODULES_HELP.split("the names: ")[1].rstrip(")").split(", ")
    assert tuple(listed) == ALL_MODULES
    doc = (Path(__file__).parents[1] / "docs" / "course_format.md").read_text()
    para = doc.split("**Which modules**")[1].split("\n\n")[0]
    names = re.findall(r"`([a-z_]+)`", para.split("The names are")[1].split("(`ALL_MODULES`")[0])
    assert tuple(names) == ALL_MODULES


def test_every_obstacle_name_has_a_builder():
    # The layout draws from obstacle_vocabulary (names from OBSTACLE_MODULES) and builds through OBSTACLE_BUILDERS.
    from scannav.world.procgen.config import OBSTACLE_MODULES
    from scannav.world.procgen.modules import OBSTACLE_BUILDERS

    assert set(OBSTACLE_BUILDERS) == set(OBSTACLE_MODULES)
