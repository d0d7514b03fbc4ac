"""Test helpers shared by the course and teacher tests: ground-truth flights of the privileged route follower."""

from __future__ import annotations

import numpy as np

from scannav.config import WorldConfig
from scannav.eval.scripted import MoverAwareFollower
from scannav.world.world import WorldBatch


def teacher_pilot(mover_worst_case: bool = False):
    """``act(pilot, pos_world_m, yaw_rad)`` for :func:`fly_privileged`: the route follower's pursuit, corrected by
    the nearest-safe label (5^3 grid, 3-action hold, 0.45 m) where holding it is unsafe; the teacher's labels
    flown as a pilot. ``mover_worst_case``: both judged whichever way the movers go."""
    from scannav.agent.teacher import candidate_actions, held_action_clearance_m, nearest_safe_action

    cand = candidate_actions()

    def act(pilot, pos, yaw):
        a = pilot.follower.act_pose(pos, yaw)
        if held_action_clearance_m(pilot, pos, yaw, a, 3, mover_worst_case) < 0.45:
            a = nearest_safe_action(pilot, pos, yaw, a, cand, 3, 0.45, mover_worst_case=mover_worst_case)
        return a

    return act


def fly_privileged(course, max_steps: int, act=None, rng: np.random.Generator | None = None
                   ) -> tuple[str, np.ndarray]:
    """Ground-truth flight from the start centre: ("ok" | "crash" | "timeout", the last position, world m).

    ``act(pilot, pos_world_m, yaw_rad)`` gives each action, ``pilot`` being the course's
    :class:`MoverAwareFollower`; None flies the follower itself (pure pursuit, waiting for movers). ``rng``
    None: the movers start at s0; a generator: their phases are drawn first, as an episode draws them."""
    world = WorldBatch(course, WorldConfig(), 1)
    if rng is None:
        world.reset(0, course.start.region.center_m, course.start.yaw_rad, None)
    else:
        world.randomize_movers(0, rng)
        world.reset(0, course.start.region.center_m, course.start.yaw_rad, rng, randomize_movers=False)
    pilot = MoverAwareFollower(course, world, WorldConfig().flight)
    act = act or (lambda p, pos, yaw: p.act_pose(pos, yaw))
    lo, hi = np.asarray(course.goal.region.lo_m), np.asarray(course.goal.region.hi_m)
    for _ in range(max_steps):
        a = act(pilot, world.pos_world_m[0].copy(), float(world.yaw_rad[0]))
        if world.step(np.asarray(a, dtype=np.float32)[None]).crashed[0]:
            return "crash", world.pos_world_m[0].copy()
        if np.all(world.pos_world_m[0] >= lo) and np.all(world.pos_world_m[0] <= hi):
            return "ok", world.pos_world_m[0].copy()
    return "timeout", world.pos_world_m[0].copy()


def fly_oracle(course, max_steps: int) -> tuple[bool, str]:
    """Ground-truth flight of the route follower (mover-aware) from the start centre, movers at s0: (reached the
    goal without contact, why not)."""
    outcome, pos = fly_privileged(course, max_steps)
    return outcome == "ok", {"ok": "", "crash": f"contact at {pos.round(2)}", "timeout": "time out"}[outcome]


def oracle_step_budget(course) -> int:
    """Actions allowed: four times the route at the full 0.6 m step, plus 200 for waiting on movers."""
    length = float(np.linalg.norm(np.diff(course.route_m, axis=0), axis=1).sum())
    return int(4 * length / 0.6) + 200


def check_generator_option_cli(tmp_path, capsys, flag: str, field: str, bad: str, good: str,
                               stored: object = None) -> None:
    """A generator option given on the command line (``flag``, e.g. ``--door-prob``, for
    ``ProcgenConfig.<field>``): ``scannav courses generate`` and ``scannav train`` refuse ``bad`` by the field's
    name and write nothing; ``train`` refuses it without ``--course procgen``; ``good`` reaches the run's stored
    generator config as ``stored`` (default: ``float(good)``); ``--resume`` refuses the flag (a run keeps its own
    course stream)."""
    from scannav import runs
    from scannav.cli import main

    out = tmp_path / "bad.yaml"
    assert main(["courses", "generate", "--seed", "3", flag, bad, "--out", str(out)]) == 2
    assert field in capsys.readouterr().err and not out.exists()
    base = ["train", "--total-steps", "32", "--envs", "2", "--horizon", "16", "--threads", "1", "--no-progress",
            "--runs-dir", str(tmp_path)]
    assert main(base + ["--course", "tiny", flag, good, "--name", "t1"]) == 2
    assert f"{flag} needs --course procgen" in capsys.readouterr().err
    assert main(base + ["--course", "procgen", flag, bad, "--name", "t2"]) == 2
    assert field in capsys.readouterr().err
    assert not (tmp_path / "t1").exists() and not (tmp_path / "t2").exists()
    assert main(base + ["--course", "procgen", "--obs", "depth", "--pool", "2", flag, good, "--name", "ok"]) == 0
    want = float(good) if stored is None else stored
    assert runs.read_run_config(tmp_path / "ok")["procgen"]["generator"][field] == want
    assert main(base + ["--resume", "--name", "ok", flag, good]) == 2
    assert f"{flag} belongs to a fresh run" in capsys.readouterr().err


def check_stream_option_refused(tmp_path, capsys, flag: str, value: str, run_name: str) -> None:
    """A course-stream option (``flag`` = ``value``) is refused by ``train`` without ``--course procgen`` and, with
    ``--resume`` of the existing run ``tmp_path / run_name``, as belonging to a fresh run; nothing is written."""
    from scannav.cli import main

    capsys.readouterr()
    base = ["--runs-dir", str(tmp_path / "x"), "--total-steps", "10", "--no-progress"]
    assert main(["train", "--course", "tiny", flag, value, *base]) == 2
    assert "needs --course procgen" in capsys.readouterr().err
    assert main(["train", "--course", "procgen", "--name", run_name, "--resume", flag, value,
                 "--runs-dir", str(tmp_path), "--no-progress"]) == 2
    assert "belongs to a fresh run" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()  # nothing written


def check_probability_field_refused(field: str) -> None:
    """``ProcgenConfig.<field>`` outside [0, 1], NaN, a bool or a string is refused by name, by the generator and
    by the procgen env config (before any run folder exists)."""
    import pytest

    from scannav.env.procgen_env import ProcgenEnvConfig
    from scannav.world.procgen import ProcgenConfig, ProcgenError, generate_course

    for bad in (-0.1, 1.5, float("nan"), True, "often"):
        with pytest.raises(ProcgenError, match=field):
            generate_course(1, 0.5, ProcgenConfig(**{field: bad}))
        with pytest.raises(ValueError, match=f"generator.{field}"):
            ProcgenEnvConfig(generator=ProcgenConfig(**{field: bad}))
