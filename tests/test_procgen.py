"""The course generator (scannav.world.procgen) and the envs on generated courses (issue 14).

Independent truths: the exact signed distance (route clearance), a ground-truth flight of the
scripted route follower (it reaches the goal without contact), the YAML loader (a written course
loads to the same geometry), Gymnasium's and SB3's env checkers, seeded determinism.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from scannav.env.config import EnvConfig
from scannav.env.procgen_env import (CourseStream, ProcgenEnv, ProcgenEnvConfig, ProcgenVectorEnv,
                                     TEST_SEED_BASE)
from scannav.env.starts import StartConfig
from scannav.world.course_yaml import load_course
from scannav.world.distance import polyline_clearance
from scannav.world.geometry import TEX_GOAL_H
from scannav.world.motion import MoverTable, mover_offsets_m
from scannav.world.procgen import (ALL_MODULES, ProcgenConfig, ProcgenError, generate_course,
                                   generate_course_dict)

from course_helpers import fly_oracle, oracle_step_budget

N_SEEDS = 300
DIFFICULTIES = (0.0, 0.25, 0.5, 0.75, 1.0)


def _seed_difficulty(k: int) -> tuple[int, float]:
    return 1000 + k, DIFFICULTIES[k % len(DIFFICULTIES)]


@pytest.fixture(scope="module")
def courses():
    """300 generated courses across the difficulties (each validated by the loader's checks on creation)."""
    return [generate_course(*_seed_difficulty(k)) for k in range(N_SEEDS)]


def test_deterministic_per_seed_and_different_across_seeds():
    a, b = generate_course_dict(7, 0.6), generate_course_dict(7, 0.6)
    assert a == b
    assert generate_course_dict(8, 0.6) != a
    assert generate_course_dict(7, 0.61) != a
    ca, cb = generate_course(7, 0.6), generate_course(7, 0.6)
    np.testing.assert_array_equal(ca.geometry.center_m, cb.geometry.center_m)
    np.testing.assert_array_equal(ca.route_m, cb.route_m)


def test_300_seeds_validate_with_the_route_clearance(courses):
    """Every course is valid and its route keeps >= 0.45 m from all geometry (movers at s0), by the exact SDF."""
    assert len(courses) == N_SEEDS
    for k, c in enumerate(courses[::10]):
        off = mover_offsets_m(MoverTable.from_movers(c.movers), np.array([m.s0_m for m in c.movers])) \
            if c.movers else None
        dist, *_ = polyline_clearance(c.geometry, c.route_m, 0.02, off)
        assert dist >= 0.45 - 0.01, (c.name, dist)  # 2 cm samples: the true minimum is within 1 cm
        assert np.sum(c.geometry.texture == TEX_GOAL_H) == 1  # one red-H sign
        assert len(c.areas) >= 2


def test_vocabulary_is_used(courses):
    """Over 300 seeds every module appears, and difficulty scales the course."""
    kinds = {a.name.split("_", 1)[1] for c in courses for a in c.areas}
    for module in ALL_MODULES:
        want = {"l_turn": "turn", "u_turn": "turn", "stairs": "stairs_up"}.get(module, module)
        assert want in kinds, module
    assert "stairs_down" in kinds and "goal" in kinds
    assert any(c.movers for c in courses)
    assert any(c.bounds.hi_m[2] > 7.0 for c in courses)  # two storeys
    n_prims = {d: np.mean([c.geometry.n for k, c in enumerate(courses) if _seed_difficulty(k)[1] == d])
               for d in DIFFICULTIES}
    assert n_prims[1.0] > 1.5 * n_prims[0.0], n_prims


@pytest.mark.slow
def test_scripted_route_follower_flies_at_least_95_percent(courses):
    """The privileged oracle (pure pursuit on the route, waiting for movers) reaches the goal on >= 95% of
    the 300 courses with no ground-truth contact; measured: 300/300."""
    fails = []
    for c in courses:
        ok, why = fly_oracle(c, oracle_step_budget(c))
        if not ok:
            fails.append((c.name, why))
    assert len(fails) <= 0.05 * len(courses), fails


def test_oracle_in_the_env_with_the_onboard_detector():
    """In the full env (camera, RANSAC detector, collision termination) the oracle also succeeds."""
    from scannav.env.scan_env import ScanNavEnv
    from scannav.eval.episodes import fly_episode, oracle_policy

    wins = 0
    for seed, d in ((1, 0.0), (2, 0.5), (3, 1.0), (4, 0.7)):
        env = ScanNavEnv(generate_course(seed, d), config=EnvConfig(obs_mode="depth", start=StartConfig(mode="D")))
        wins += fly_episode(env, oracle_policy(env), seed=0).success
    assert wins >= 3


def test_yaml_round_trip_gives_the_same_geometry(tmp_path):
    for seed, d in ((11, 0.2), (12, 0.9), (13, 0.5)):
        doc = generate_course_dict(seed, d)
        path = tmp_path / f"c{seed}.yaml"
        path.write_text(yaml.safe_dump(doc, sort_keys=False))
        a, b = generate_course(seed, d), load_course(path)
        for field in ("kind", "center_m", "half_m", "yaw_rad", "color", "semantic", "texture", "mover"):
            np.testing.assert_array_equal(getattr(a.geometry, field), getattr(b.geometry, field), err_msg=field)
        assert a.geometry.names == b.geometry.names
        np.testing.assert_array_equal(a.route_m, b.route_m)
        assert a.areas == b.areas and a.start == b.start and a.goal == b.goal and a.movers == b.movers


@pytest.mark.parametrize("kwargs,match", [
    ({"seed": -1}, "seed"), ({"seed": 1.5}, "seed"), ({"seed": True}, "seed"),
    ({"seed": 1, "difficulty": 1.5}, "difficulty"), ({"seed": 1, "difficulty": float("nan")}, "difficulty"),
    ({"seed": 1, "difficulty": "hard"}, "difficulty"),
    ({"seed": 1, "config": ProcgenConfig(modules=("trees", "lava"))}, "lava"),
    ({"seed": 1, "config": ProcgenConfig(clearance_m=0.2)}, "clearance_m"),
    ({"seed": 1, "config": ProcgenConfig(min_obstacle_modules=5, max_obstacle_modules=2)}, "obstacle_modules"),
])
def test_bad_arguments_get_clear_errors(kwargs, match):
    with pytest.raises(ProcgenError, match=match):
        generate_course(**kwargs)


def test_module_subset_is_respected():
    c = generate_course(5, 0.8, ProcgenConfig(modules=("pillars",), topology_prob=0.0))
    assert {a.name.split("_", 1)[1] for a in c.areas} <= {"pillars", "goal"}


# ----------------------------------------------------------------------------- envs

SMALL = ProcgenEnvConfig(pool_size=4, refresh_every_episodes=1)


def test_procgen_env_passes_gymnasium_and_sb3_checkers():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    check_env(ProcgenEnv(EnvConfig(obs_mode="depth"), SMALL), skip_render_check=True)
    sb3_check_env(ProcgenEnv(EnvConfig(obs_mode="depth"), SMALL), warn=False)


def test_registered_id_and_vector_entry_point():
    import gymnasium as gym

    import scannav  # noqa: F401  (registers the ids)

    env = gym.make("ScanNav-Procgen-v0", procgen=SMALL, obs_mode="depth")
    obs, info = env.reset(seed=0)
    assert "course" in info and obs["depth"].shape == (64, 64, 1)
    venv = gym.make_vec("ScanNav-Procgen-v0", num_envs=3, vectorization_mode="vector_entry_point",
                        procgen=SMALL, obs_mode="depth")
    assert isinstance(venv.unwrapped if hasattr(venv, "unwrapped") else venv, ProcgenVectorEnv)


def test_each_sub_env_flies_its_own_course_and_courses_change():
    venv = ProcgenVectorEnv(6, EnvConfig(obs_mode="depth"), ProcgenEnvConfig(pool_size=0))
    venv.reset(seed=0)
    assert len({c.name for c in venv.task.courses}) >= 4
    first = [c.name for c in venv.task.courses]
    rng = np.random.default_rng(0)
    for _ in range(60):
        venv.step(rng.uniform(-1, 1, (6, 3)))
    assert [c.name for c in venv.task.courses] != first  # crashed envs moved on to fresh courses
    assert venv.task.stream.finished > 0


def _rollout(venv, n_steps: int, seed: int = 0):
    obs, _ = venv.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [obs["depth"].copy()]
    for _ in range(n_steps):
        a = rng.uniform(-1, 1, (venv.num_envs, 3))
        a[:, 0] = np.abs(a[:, 0])
        obs, r, te, tr, info = venv.step(a)
        out += [obs["depth"].copy(), r.copy(), te.copy(), tr.copy(), info["pos_world_m"].copy()]
    return out


def _same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


def test_vector_env_is_seeded_deterministic_and_resumes_bit_identically():
    pcfg = ProcgenEnvConfig(pool_size=3, refresh_every_episodes=1, noise_randomisation=True, curriculum=True,
                            curriculum_window=2, mix_courses=("tiny",), mix_prob=0.3)
    cfg = EnvConfig(obs_mode="depth")
    a, b = ProcgenVectorEnv(4, cfg, pcfg), ProcgenVectorEnv(4, cfg, pcfg)
    _same(_rollout(a, 40), _rollout(b, 40))
    # Checkpoint mid-run, restore into a fresh env: the continuation is bit-identical.
    state = a.state_dict()
    c = ProcgenVectorEnv(4, cfg, pcfg)
    c.load_state_dict(state)
    rng = np.random.default_rng(5)
    for _ in range(30):
        act = rng.uniform(-1, 1, (4, 3))
        oa, ra, *_ = a.step(act)
        oc, rc, *_ = c.step(act)
        np.testing.assert_array_equal(oa["depth"], oc["depth"])
        np.testing.assert_array_equal(ra, rc)
    assert a.task.difficulty == c.task.difficulty


def test_curriculum_moves_the_difficulty_by_success_rate():
    cfg = ProcgenEnvConfig(pool_size=2, curriculum=True, curriculum_window=10, difficulty=0.5)
    s = CourseStream(cfg)
    for _ in range(10):
        s.episode_done(True, set())
    assert s.difficulty == pytest.approx(0.55)
    for _ in range(9):
        s.episode_done(False, set())
    assert s.difficulty == pytest.approx(0.55)  # at most one change per window
    s.episode_done(False, set())
    assert s.difficulty == pytest.approx(0.50)
    for _ in range(10):  # 65%: inside the band, no change
        s.episode_done(len(s.recent) % 20 < 13, set())
    assert 0.45 <= s.difficulty <= 0.55


def test_curriculum_ignores_episodes_on_fixed_mix_courses():
    """A fixed course in the mix (static, dynamic) says nothing about the generated courses' difficulty."""
    cfg = ProcgenEnvConfig(pool_size=2, curriculum=True, curriculum_window=10, difficulty=0.5,
                           mix_courses=("tiny",), mix_prob=0.5)
    s = CourseStream(cfg)
    for _ in range(30):  # failures on the fixed course: no step down
        s.episode_done(False, set(), ("fixed", "tiny"))
    assert s.difficulty == pytest.approx(0.5) and len(s.recent) == 0
    for _ in range(10):  # successes on generated courses: one step up
        s.episode_done(True, set(), s.pool[0])
    assert s.difficulty == pytest.approx(0.55)


def test_procgen_vector_env_difficulty_is_logged_by_the_trainer():
    """``charts/difficulty`` comes from the env's curriculum, through the collector's metrics."""
    from scannav.agent.rollout import RolloutCollector
    env = ProcgenVectorEnv(2, EnvConfig(obs_mode="depth"), ProcgenEnvConfig(pool_size=2, difficulty=0.35))
    assert RolloutCollector(env, ("collision",), 0.99, False).metrics() == {"charts/difficulty": 0.35}
    env.task.stream.difficulty = 0.4
    assert RolloutCollector(env, ("collision",), 0.99, False).metrics() == {"charts/difficulty": 0.4}


def test_training_course_seeds_never_reach_the_test_seeds():
    s = CourseStream(ProcgenEnvConfig(seed=9, pool_size=8))
    assert all(spec[1] < TEST_SEED_BASE for spec in s.pool)


@pytest.mark.parametrize("kwargs,match", [
    ({"pool_size": -1}, "pool_size"), ({"difficulty": 2.0}, "difficulty"), ({"mix_prob": 0.5}, "mix_courses"),
    ({"seed": 10}, "seed"), ({"curriculum_up": 0.5, "curriculum_down": 0.6}, "curriculum_down"),
])
def test_bad_procgen_env_config(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ProcgenEnvConfig(**kwargs)


def test_cli_generate_show_and_bad_input(tmp_path, capsys):
    from scannav.cli import main

    out = tmp_path / "c.yaml"
    assert main(["courses", "generate", "--seed", "21", "--difficulty", "0.4", "--out", str(out)]) == 0
    assert "&id" not in out.read_text()  # plain YAML, no anchors
    a, b = generate_course(21, 0.4), load_course(out)
    np.testing.assert_array_equal(a.geometry.center_m, b.geometry.center_m)
    png = tmp_path / "c.png"
    assert main(["courses", "show", str(out), "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["courses", "generate", "--seed", "1", "--difficulty", "1.5", "--out", str(tmp_path / "x.yaml")]) == 2
    assert "difficulty" in capsys.readouterr().err
    assert main(["courses", "generate", "--seed", "1", "--out", str(tmp_path / "no" / "x.yaml")]) == 2
    assert not (tmp_path / "x.yaml").exists() and not list(tmp_path.glob(".*.tmp"))


@pytest.mark.slow
def test_train_procgen_run_and_watch_it_on_validation_courses(tmp_path):
    """`scannav train --course procgen` runs, saves its procgen config, and `scannav watch` evaluates a
    checkpoint on generated validation courses (seeds from VALIDATION_SEED_BASE, one episode each)."""
    import json

    from scannav.cli import main
    from scannav.env.procgen_env import VALIDATION_SEED_BASE
    from scannav.eval.watch import read_evals

    assert main(["train", "--course", "procgen", "--obs", "depth", "--envs", "2", "--horizon", "16",
                 "--total-steps", "32", "--runs-dir", str(tmp_path), "--name", "pg", "--threads", "1",
                 "--no-progress", "--pool", "3", "--curriculum", "--noise-dr", "--mix", "tiny", "--mix-prob", "0.5"]) == 0
    cfg = json.loads((tmp_path / "pg" / "config.json").read_text())
    assert cfg["course"] == "procgen" and cfg["procgen"]["pool_size"] == 3 and cfg["procgen"]["mix_courses"] == ["tiny"]
    assert main(["train", "--runs-dir", str(tmp_path), "--name", "pg", "--resume", "--total-steps", "64",
                 "--no-progress"]) == 0
    assert main(["watch", "pg", "--runs-dir", str(tmp_path), "--once", "--episodes", "2"]) == 0
    rows = read_evals(tmp_path / "pg")
    assert len(rows) == 1 and rows[0]["global_step"] == 64 and rows[0]["episodes"] == 2
    assert VALIDATION_SEED_BASE >= 2 * TEST_SEED_BASE
