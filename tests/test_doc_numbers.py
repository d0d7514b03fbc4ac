"""The numbers the docs state are the code's (issue 16): the ScanNavEnv env card, the package docstring and
docs/course_format.md, each read back and compared with the defaults and the shipped courses.

A check fails when a default changes without its doc, and also when the doc is reworded so that the
sentence holding the number is gone (then update the pattern here with the new wording).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import scannav
from scannav.config import WorldConfig
from scannav.env.config import EnvConfig
from scannav.env.scan_env import ScanNavEnv
from scannav.world.course_yaml import list_courses, load_course

DOCS = Path(__file__).resolve().parents[1] / "docs"
NUM = r"([-+]?\d+(?:\.\d+)?)"


def flat(text: str) -> str:
    """``text`` with every run of whitespace (line breaks and docstring indentation) as one space."""
    return " ".join(text.split())


def numbers(text: str, pattern: str) -> tuple[float, ...]:
    """The numbers captured by ``pattern`` in ``text`` (whitespace-flattened); fails if it does not match."""
    m = re.search(pattern, flat(text))
    assert m is not None, f"the docs no longer say {pattern!r}; reword the check with them"
    return tuple(float(g) for g in m.groups())


CARD = flat(ScanNavEnv.__doc__)


def test_env_card_rewards_are_the_reward_defaults():
    r = EnvConfig().reward
    assert numbers(CARD, rf"collision \({NUM} on an onboard-detected collision\)") == (r.collision,)
    assert numbers(CARD, rf"area \({NUM} on first entering each next area\)") == (r.area,)
    assert numbers(CARD, rf"goal \({NUM} on reaching the goal region\)") == (r.goal,)
    assert numbers(CARD, rf"motivation \({NUM} per metre of change of the route potential") == (r.motivation_per_m,)
    assert numbers(CARD, rf"less {NUM} m for every metre beyond {NUM} m off the route") == (r.off_route_per_m,
                                                                                              r.corridor_m)


def test_env_card_observation_and_episode_end_are_the_defaults():
    cfg = EnvConfig()
    assert numbers(CARD, rf"{NUM}x{NUM} by default") == (cfg.world.camera.height_px, cfg.world.camera.width_px)
    assert numbers(CARD, rf"``detector.threshold_m``, {NUM} m") == (cfg.detector.threshold_m,)
    assert cfg.max_steps is None  # the card describes the default limit
    factor, extra = numbers(CARD, rf"\(default: {NUM} times the steps of the route at full gas, plus {NUM}\)")
    env = ScanNavEnv("tiny", config=cfg)
    try:
        steps = env.task.route.length_m / cfg.world.flight.max_forward_step_m
        assert env.task.max_steps == int(factor * steps) + extra
    finally:
        env.close()


def test_env_card_names_every_shipped_course():
    m = re.search(r"``course``: name of a shipped course \(([^)]*)\)", CARD)
    assert m is not None
    assert sorted(re.findall(r'"(\w+)"', m.group(1))) == sorted(list_courses())


def test_package_docstring_names_every_gymnasium_id():
    ids = re.findall(r"``(ScanNav-\w+-v\d+)``", flat(scannav.__doc__))
    assert sorted(ids) == sorted([*scannav.COURSE_IDS, scannav.PROCGEN_ID])


@pytest.fixture(scope="module")
def course_format() -> str:
    return (DOCS / "course_format.md").read_text()


def test_course_format_mover_schedule_and_dynamic_steps(course_format):
    (every,) = numbers(course_format, rf"UAV actions \(default {NUM}: every action")
    assert every == WorldConfig().mover_every_n_actions == 1
    wall, net, n = numbers(course_format, rf"The moving walls step {NUM} m and the moving nets {NUM} m, every UAV "
                                          rf"action \(`WorldConfig.mover_every_n_actions` = {NUM}, the default\)")
    assert n == WorldConfig().mover_every_n_actions
    steps = {m.name: m.step_m for m in load_course("dynamic").movers}
    assert {k: v for k, v in steps.items() if "wall" in k} == {"moving_wall_1": wall, "moving_wall_2": wall}
    assert {k: v for k, v in steps.items() if "net" in k} == {"moving_net_1": net, "moving_net_2": net}


def test_course_format_lists_every_shipped_course_with_its_primitive_count(course_format):
    rows = dict(re.findall(r"^\| `(\w+)` \| .* \| (\d+) \|$", course_format, flags=re.M))
    assert sorted(rows) == sorted(list_courses())
    assert {name: int(n) for name, n in rows.items()} == {name: load_course(name).geometry.n for name in rows}
