"""The teacher's movers' worst case (`mover_worst_case`, `scannav train --imitate-movers either`): clearances by
closed form beside one sliding wall, the least of both directions on the dynamic course, labels that no
longer depend on a direction one frame cannot show, a pilot of those labels that still flies the dynamic
course, and the config and CLI with their refusals."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from scannav import runs
from scannav.agent.config import PPOConfig
from scannav.agent.teacher import RouteTeacher, candidate_actions, held_actions_clearance_m
from scannav.cli import main
from scannav.config import WorldConfig
from scannav.env.config import EnvConfig
from scannav.env.vector_env import ScanNavVectorEnv
from scannav.eval.scripted import MoverAwareFollower
from scannav.world.course_yaml import load_course
from scannav.world.world import WorldBatch

HOVER = np.array([-1.0, 0.0, 0.0])  # gas -1: the minimum forward step, 0 m (WorldConfig().flight)
GO = np.array([1.0, 0.0, 0.0])

ONE_WALL = textwrap.dedent("""\
    name: one_wall
    bounds: {lo: [0.0, -4.5, 0.0], hi: [12.0, 4.5, 4.0]}
    elements:
      - {type: floor}
      - {type: boundary_walls}
      - {type: box, name: slider, center: [6.0, 0.0, 2.0], size: [0.2, 4.5, 4.0]}
      - {type: sign, center: [11.95, 0.0, 1.5], width: 1.2, height: 1.0}
    movers:
      - {name: slider, elements: [slider], axis: [0, 1, 0], limits: [-2.25, 2.25], step: 0.5, s0: -2.25}
    areas:
      - {name: a1, lo: [0.0, -4.5, 0.0], hi: [12.0, 4.5, 4.0]}
    start: {lo: [0.7, -0.3, 1.2], hi: [1.3, 0.3, 1.8], yaw_deg: 0}
    goal: {lo: [10.3, -0.8, 0.9], hi: [11.5, 0.8, 2.1]}
    route:
      - [1.0, 0.0, 1.5]
      - [3.0, 2.2, 1.5]
      - [9.0, 2.2, 1.5]
      - [11.0, 0.0, 1.5]
    """)


def _one_wall_follower(tmp_path, s_m: float, direction: float) -> MoverAwareFollower:
    """A 12 m x 9 m hall with one 4.5 m wall across x = 6 sliding along y (0.5 m per action) at ``s_m``."""
    path = tmp_path / "one_wall.yaml"
    path.write_text(ONE_WALL)
    course = load_course(str(path))
    world = WorldBatch(course, WorldConfig(), 1)
    world.reset(0, np.array([1.0, 0.0, 1.5]), 0.0, None)
    world.mover_s_m[0], world.mover_dir[0] = [s_m], [direction]
    return MoverAwareFollower(course, world, WorldConfig().flight)


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_clearance_beside_one_sliding_wall_by_closed_form(tmp_path, direction):
    """Hovering in the wall's plane at (6, 2.2, 1.5), the wall's edge at y = s + 2.25 = 1.25 (s = -1): moving
    in (+y), after 1 action the edge is at 1.75, 0.45 m away; moving out, at 0.75, 1.45 m away (the floor is
    1.5 m, the side wall 2.3 m). Over 3 actions moving in, the wall reaches past the drone (edge at 2.75): the
    drone centre is inside it, 0.1 m from its faces at x = 6 +- 0.1 (signed distance -0.1); moving out the
    edge at 1.25 now is no sample (the samples follow each action), so the least is again 1.45 m. The worst
    case is the moving-in value whatever the true direction."""
    f = _one_wall_follower(tmp_path, -1.0, direction)
    p = np.array([6.0, 2.2, 1.5])
    plain1 = held_actions_clearance_m(f, p, 0.0, HOVER, 1)[0][0]
    plain3 = held_actions_clearance_m(f, p, 0.0, HOVER, 3)[0][0]
    worst1 = held_actions_clearance_m(f, p, 0.0, HOVER, 1, mover_worst_case=True)[0][0]
    worst3 = held_actions_clearance_m(f, p, 0.0, HOVER, 3, mover_worst_case=True)[0][0]
    assert plain1 == pytest.approx(0.45 if direction > 0 else 1.45)
    assert plain3 == pytest.approx(-0.1 if direction > 0 else 1.45)
    assert worst1 == pytest.approx(0.45) and worst3 == pytest.approx(-0.1)
    # The world's own mover state is left as it was.
    assert f.world.mover_s_m[0].tolist() == [-1.0] and f.world.mover_dir[0].tolist() == [direction]


def test_worst_case_is_the_least_of_the_true_and_the_reversed_directions():
    """On the dynamic course (two walls, two nets), at random poses near the movers with their phases drawn,
    the worst case equals the lesser of two plain queries, one with every mover's direction reversed in the
    world itself, for every candidate action; the cutoff keeps clearances below it exact."""
    course = load_course("dynamic")
    world = WorldBatch(course, WorldConfig(), 1)
    rng = np.random.default_rng(3)
    cand = candidate_actions(3)
    lower = 0
    for _ in range(12):
        world.randomize_movers(0, rng)
        pos = np.array([rng.uniform(17.5, 44.0), rng.uniform(-3.0, 3.0), rng.uniform(0.6, 3.0)])
        world.reset(0, pos, float(rng.uniform(-np.pi, np.pi)), rng, randomize_movers=False)
        f = MoverAwareFollower(course, world, WorldConfig().flight)
        yaw = float(world.yaw_rad[0])
        worst, end_w = held_actions_clearance_m(f, pos, yaw, cand, 3, mover_worst_case=True)
        true_dir, end_t = held_actions_clearance_m(f, pos, yaw, cand, 3)
        world.mover_dir[0] *= -1
        reversed_dir = held_actions_clearance_m(f, pos, yaw, cand, 3)[0]
        world.mover_dir[0] *= -1
        np.testing.assert_allclose(worst, np.minimum(true_dir, reversed_dir), atol=1e-12)
        np.testing.assert_array_equal(end_w, end_t)
        cut = held_actions_clearance_m(f, pos, yaw, cand, 3, cutoff_m=0.45, mover_worst_case=True)[0]
        below = worst < 0.45
        np.testing.assert_allclose(cut[below], worst[below], atol=1e-12)
        assert np.all(cut[~below] >= 0.45)
        lower += int(np.sum(worst < true_dir))
    assert lower > 0  # some states are judged worse than their true directions make them


def test_unsafe_weight_no_longer_depends_on_the_wall_s_direction():
    """Full gas toward wall 1 of the dynamic course from 1.2 m in front of it, 1 m off the wall's edge: with the
    wall sliding away the true-direction teacher lets the action be (weight 0) and labels it only when the wall
    slides in; the worst-case teacher labels it both ways, with the same label, safe either way (it sees what one frame shows)."""
    envs = ScanNavVectorEnv("dynamic", num_envs=2, config=EnvConfig(obs_mode="depth"))
    plain = RouteTeacher(envs, only_when_unsafe=True, label="nearest_safe")
    worst = RouteTeacher(envs, only_when_unsafe=True, label="nearest_safe", mover_worst_case=True)
    envs.reset(seed=0)
    w = envs.task.world
    # wall 1 (index 0) at s = -1.25: its edge at y = 1.0; both drones at (18.2, 2.0, 1.5) heading +x.
    w.mover_s_m[:, 0] = -1.25
    w.mover_dir[:, 0] = [-1.0, 1.0]      # drone 0: the wall slides away; drone 1: it slides in
    w.pos_world_m[:] = [18.2, 2.0, 1.5]
    w.yaw_rad[:] = 0.0
    a = np.tile(GO, (2, 1)).astype(np.float32)
    _, w_plain = plain(a)
    lab_w, w_worst = worst(a)
    assert w_plain.tolist() == [0.0, 1.0]
    assert w_worst.tolist() == [1.0, 1.0]
    np.testing.assert_allclose(lab_w[0], lab_w[1])
    f = MoverAwareFollower(envs.course, w, WorldConfig().flight, index=0)
    p = w.pos_world_m[0].copy()
    assert held_actions_clearance_m(f, p, 0.0, GO, 3, mover_worst_case=True)[0][0] < 0.45
    assert held_actions_clearance_m(f, p, 0.0, lab_w[0], 3, mover_worst_case=True)[0][0] >= 0.45  # safe either way


def test_worst_case_pilot_flies_the_dynamic_course():
    """Flown as a pilot (pure pursuit, corrected by the worst-case nearest-safe label where holding it is unsafe
    either way), the labels reach the goal from the start with the movers' phases drawn (measured 12 of 12; the
    true-direction teacher: tests/test_imitation.py): waiting for a gap that is safe either way costs time, not
    the goal."""
    from course_helpers import fly_privileged, teacher_pilot

    act = teacher_pilot(mover_worst_case=True)
    runs_ = [fly_privileged(load_course("dynamic"), 400, act, np.random.default_rng(k))[0] for k in range(8)]
    assert runs_.count("ok") >= 7, runs_


def test_config_and_teacher_refuse_the_worst_case_without_unsafe_mode():
    with pytest.raises(ValueError, match="imitation_mover_worst_case judges the policy's actions"):
        PPOConfig(imitation_coef=1.0, imitation_mover_worst_case=True)
    assert PPOConfig(imitation_coef=1.0, imitation_only_unsafe=True,
                     imitation_mover_worst_case=True).imitation_mover_worst_case
    assert PPOConfig().imitation_mover_worst_case is False
    envs = ScanNavVectorEnv("tiny", num_envs=1, config=EnvConfig(obs_mode="depth"))
    with pytest.raises(ValueError, match="mover_worst_case=True\\) judges the policy's actions"):
        RouteTeacher(envs, mover_worst_case=True)


ARGS = ["--course", "tiny", "--obs", "depth", "--envs", "2", "--horizon", "32", "--threads", "1", "--no-progress",
        "--total-steps", "128"]


def test_cli_flag_reaches_the_run_and_bad_uses_are_refused(tmp_path, capsys):
    rd = str(tmp_path)
    assert main(["train", *ARGS, "--imitate", "2", "--imitate-label", "nearest-safe", "--imitate-movers", "either",
                 "--name", "wc", "--runs-dir", rd]) == 0
    assert runs.read_run_config(tmp_path / "wc")["train"]["ppo"]["imitation_mover_worst_case"] is True
    assert main(["train", *ARGS, "--imitate", "2", "--imitate-when", "unsafe", "--imitate-movers", "known",
                 "--name", "kn", "--runs-dir", rd]) == 0
    assert runs.read_run_config(tmp_path / "kn")["train"]["ppo"]["imitation_mover_worst_case"] is False
    before = sorted(p.name for p in (tmp_path / "wc" / "checkpoints").iterdir())
    for argv, msg in (
        (["--imitate-movers", "either", "--name", "n1"], "--imitate-movers need --imitate C"),
        (["--imitate", "1", "--imitate-movers", "either", "--name", "n2"], "needs --imitate-when unsafe or"),
        (["--imitate", "1", "--imitate-when", "always", "--imitate-movers", "either", "--name", "n3"],
         "needs --imitate-when unsafe or"),
        (["--resume", "--imitate-movers", "either", "--name", "wc"], "belong to a fresh run"),
    ):
        full = ["--total-steps", "256", "--no-progress", *argv] if "--resume" in argv else [*ARGS, *argv]
        assert main(["train", *full, "--runs-dir", rd]) == 2, argv
        assert msg in capsys.readouterr().err, argv
    assert sorted(p.name for p in (tmp_path / "wc" / "checkpoints").iterdir()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kn", "wc"]  # the refused runs wrote no folder
