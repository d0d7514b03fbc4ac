"""Doorways on the route (`ProcgenConfig.door_prob`, `scannav courses generate --door-prob`, `scannav train
--door-prob`): the opening a window wall's route takes becomes a door down to its floor, and a corridor gets a
wall across it with a door, as between two parts of a building; without it the only generated doorways are the
corridor's side doors into dead-end rooms.

Independent truths: the loader's checks (every course validates, the route keeps its clearance by the exact
signed distance), the element list (a door reaches its storey's floor and is DOOR_TOP_M high, the route passes
inside it), a ground-truth flight of the privileged route follower, and the old seeds' documents, which must
not change."""

from __future__ import annotations

import math

import numpy as np

from scannav.cli import main
from scannav.world.course_yaml import course_from_dict, load_course
from scannav.world.procgen import ProcgenConfig, generate_course, generate_course_dict
from scannav.world.procgen.config import CORRIDOR_DOOR_MAX_M, DOOR_TOP_M, GAP_MIN_M, STOREY_M

from course_helpers import check_generator_option_cli, check_probability_field_refused, fly_oracle, oracle_step_budget

DOORS = ProcgenConfig(door_prob=1.0, modules=("windows", "trees", "pillars", "corridor"))
DIFFICULTIES = (0.0, 0.25, 0.5, 0.75, 1.0)


def _route_walls(doc: dict) -> list[dict]:
    return [e for e in doc["elements"] if e["type"] == "window_wall" and e["name"].startswith(("window_wall", "door_wall"))]


def test_door_prob_zero_leaves_every_seed_as_it_was():
    zero = ProcgenConfig(door_prob=0.0)
    for k in range(12):
        d = DIFFICULTIES[k % 5]
        assert generate_course_dict(4000 + k, d, zero) == generate_course_dict(4000 + k, d)


def test_every_route_window_wall_has_a_door_the_route_passes_through():
    """Window walls of the windows module, and the walls across corridors (``door_wall``), which only a
    door_prob > 0 adds."""
    walls, n_across = 0, 0
    for k in range(30):
        doc = generate_course_dict(4100 + k, DIFFICULTIES[k % 5], DOORS)
        course = course_from_dict(doc)  # the loader's checks, the route clearance among them
        for wall in _route_walls(doc):
            walls += 1
            n_across += wall["name"].startswith("door_wall")
            if wall["name"].startswith("door_wall"):
                assert GAP_MIN_M - 1e-3 <= wall["windows"][0]["width"] <= CORRIDOR_DOOR_MAX_M + 1e-3, wall
            floor = wall.get("base_z", 0.0)
            assert floor in (0.0, STOREY_M), wall
            doors = [w for w in wall["windows"] if abs(w["z_bottom"] - floor) < 1e-9]
            assert len(doors) == 1, wall
            height = doors[0]["z_top"] - doors[0]["z_bottom"]
            assert DOOR_TOP_M[0] - 1e-3 <= height <= DOOR_TOP_M[1] + 1e-3
            # The route crosses the wall's plane inside the door: 0.6 m from its sides, floor and lintel.
            yaw = math.radians(wall["yaw_deg"])
            along = np.array([math.cos(yaw), math.sin(yaw)])  # the wall's axis (docs/course_format.md)
            normal = np.array([-along[1], along[0]])
            centre = np.asarray(wall["center"], dtype=float)
            route = course.route_m
            side = (route[:, :2] - centre) @ normal
            k = [i for i in range(len(route) - 1) if side[i] * side[i + 1] < 0]
            assert len(k) == 1, wall["name"]
            i = k[0]
            t = side[i] / (side[i] - side[i + 1])
            p = route[i] + t * (route[i + 1] - route[i])
            across = float((p[:2] - centre) @ along) - doors[0]["offset"]
            assert abs(across) <= 0.5 * doors[0]["width"] - 0.6 + 1e-6, (wall["name"], across)
            assert doors[0]["z_bottom"] + 0.6 - 1e-6 <= p[2] <= doors[0]["z_top"] - 0.6 + 1e-6, (wall["name"], p)
    assert walls >= 30 and n_across >= 10, (walls, n_across)  # the check ran on enough walls of both kinds


def test_the_route_follower_flies_door_courses():
    """Ground truth: the privileged follower reaches the goal without contact on at least 19 of 20 courses with
    every route window a door (the whole vocabulary, so doors meet turns, stairs and movers)."""
    cfg = ProcgenConfig(door_prob=1.0)
    results = [fly_oracle(c, oracle_step_budget(c)) for c in
               (generate_course(4200 + k, DIFFICULTIES[k % 5], cfg) for k in range(20))]
    assert sum(ok for ok, _ in results) >= 19, [why for ok, why in results if not ok]


def test_bad_door_prob_is_refused_by_name(tmp_path, capsys):
    check_probability_field_refused("door_prob")
    check_generator_option_cli(tmp_path, capsys, "--door-prob", "door_prob", bad="2", good="0.5")
    out = tmp_path / "c.yaml"
    assert main(["courses", "generate", "--seed", "4107", "--difficulty", "0.5", "--door-prob", "1",
                 "--out", str(out)]) == 0
    assert load_course(str(out)).name


def test_course_format_doc_gives_the_door_heights_of_the_code():
    from pathlib import Path

    text = " ".join((Path(__file__).resolve().parents[1] / "docs" / "course_format.md").read_text().split())
    assert f"{DOOR_TOP_M[0]:.1f} to {DOOR_TOP_M[1]:.1f} m high (`DOOR_TOP_M`)" in text
    assert f"{GAP_MIN_M:.1f} to {CORRIDOR_DOOR_MAX_M:.1f} m wide" in text
