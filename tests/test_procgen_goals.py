"""Goals anywhere on generated courses and the goal observation in the procgen envs (issue 17).

Independent truths: the loader's course checks and the exact signed distance (route clearance), the
same seed's course without the option (the chain and its geometry are unchanged), a flight of the
scripted route follower in the full env, Gymnasium's env checker, seeded determinism and a resume.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from scannav.env.config import EnvConfig
from scannav.env.goal import GOAL_KEY, GoalConfig
from scannav.env.procgen_env import CourseStream, ProcgenEnv, ProcgenEnvConfig, ProcgenVectorEnv
from scannav.env.procgen_stream import ANYWHERE, _spec
from scannav.env.scan_env import ScanNavEnv
from scannav.env.starts import StartConfig
from scannav.world.course_yaml import load_course
from scannav.world.distance import polyline_clearance
from scannav.world.geometry import TEX_GOAL_H
from scannav.world.motion import MoverTable, mover_offsets_m
from scannav.world.procgen import ProcgenConfig, ProcgenError, generate_course, generate_course_dict, write_course_yaml
from scannav.world.route import Route

ANY = ProcgenConfig(goal_anywhere=True)
DIFFICULTIES = (0.0, 0.25, 0.5, 0.75, 1.0)
N_SEEDS = 60


def _length(route: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(route, axis=0), axis=1).sum())


@pytest.fixture(scope="module")
def pairs():
    """(normal, goals-anywhere) courses of the same seeds across the difficulties."""
    out = []
    for k in range(N_SEEDS):
        seed, d = 3000 + k, DIFFICULTIES[k % len(DIFFICULTIES)]
        out.append((generate_course(seed, d), generate_course(seed, d, ANY)))
    return out


def test_goals_anywhere_courses_validate_and_cut_the_same_chain(pairs):
    starts_mid, goals_early = 0, 0
    for normal, c in pairs:
        assert c.name.endswith("_anywhere")
        assert np.sum(c.geometry.texture == TEX_GOAL_H) == 0  # no H sign: the goal is known from `goal` only
        # The same chain: every primitive of the normal course but its sign, unchanged.
        keep = normal.geometry.texture != TEX_GOAL_H
        np.testing.assert_array_equal(c.geometry.center_m, normal.geometry.center_m[keep])
        np.testing.assert_array_equal(c.geometry.half_m, normal.geometry.half_m[keep])
        assert c.bounds == normal.bounds and c.movers == normal.movers
        # Start and goal at the ends of a route section of >= 6 m (or the whole route), on the route.
        assert c.start.region.contains(c.route_m[0]) and c.goal.region.contains(c.route_m[-1])
        np.testing.assert_allclose(c.route_m[-1], c.goal.region.center_m, atol=1e-3)
        assert _length(c.route_m) >= min(6.0, _length(normal.route_m)) - 1e-2
        assert np.linalg.norm(c.route_m[-1] - c.route_m[0]) >= 2.5
        s, dist = Route(normal.route_m).project_with_distance(c.route_m[[0, -1]])
        assert np.all(dist < 1e-2), dist  # both ends lie on the generated route
        starts_mid += s[0] > 1.0
        goals_early += s[1] < _length(normal.route_m) - 1.0
        # Yaw along the route's horizontal tangent at the start.
        d = Route(c.route_m).point_at(0.5) - c.route_m[0]
        if np.hypot(d[0], d[1]) > 0.3:
            err = (c.start.yaw_rad - math.atan2(d[1], d[0]) + math.pi) % (2 * math.pi) - math.pi
            assert abs(err) < 0.01, (c.name, err)
        # Areas: the consecutive modules the section passes through, in route order.
        names = [a.name for a in normal.areas]
        k0 = names.index(c.areas[0].name)
        assert [a.name for a in c.areas] == names[k0:k0 + len(c.areas)]
        assert c.areas[0].region.contains(c.route_m[0]) and c.areas[-1].region.contains(c.route_m[-1])
    for normal, c in pairs[::6]:  # the exact signed distance, 2 cm samples: the route keeps 0.45 m
        off = mover_offsets_m(MoverTable.from_movers(c.movers), np.array([m.s0_m for m in c.movers])) \
            if c.movers else None
        dist, *_ = polyline_clearance(c.geometry, c.route_m, 0.02, off)
        assert dist >= 0.45 - 0.01, (c.name, dist)
    assert starts_mid >= 0.7 * len(pairs) and goals_early >= 0.7 * len(pairs)  # anywhere, not only the ends


def test_goals_anywhere_is_deterministic_and_leaves_the_normal_course_alone(tmp_path):
    a, b = generate_course_dict(7, 0.6, ANY), generate_course_dict(7, 0.6, ANY)
    assert a == b
    assert generate_course_dict(8, 0.6, ANY) != a
    normal = generate_course_dict(7, 0.6)
    assert normal == generate_course_dict(7, 0.6, ProcgenConfig(goal_anywhere=False))
    assert a["bounds"] == normal["bounds"] and a.get("movers") == normal.get("movers")
    assert [e for e in a["elements"]] == [e for e in normal["elements"] if e["type"] != "sign"]
    # A YAML round trip gives the same course.
    path = write_course_yaml(a, tmp_path / "any.yaml")
    c, d = generate_course(7, 0.6, ANY), load_course(path)
    np.testing.assert_array_equal(c.geometry.center_m, d.geometry.center_m)
    np.testing.assert_array_equal(c.route_m, d.route_m)
    assert c.areas == d.areas and c.start == d.start and c.goal == d.goal
    with pytest.raises(ProcgenError, match="goal_anywhere_min_m"):
        generate_course(1, 0.5, ProcgenConfig(goal_anywhere=True, goal_anywhere_min_m=0.0))


def test_scripted_oracle_reaches_the_goal_on_most_goals_anywhere_courses():
    """The privileged route follower (waiting for movers) in the full env with the onboard detector, from
    the section's start: it reaches the goal box; measured 60/60 on seeds 5000..5059 (the bar leaves room)."""
    from scannav.eval.episodes import fly_episode, oracle_policy

    cfg = EnvConfig(obs_mode="depth", goal_obs=True, start=StartConfig(mode="D"))
    wins, fails = 0, []
    for k in range(20):
        course = generate_course(5000 + k, DIFFICULTIES[k % len(DIFFICULTIES)], ANY)
        env = ScanNavEnv(course, config=cfg)
        rec = fly_episode(env, oracle_policy(env), seed=0)
        wins += rec.success
        if not rec.success:
            fails.append((course.name, rec.crash, rec.collision, rec.truncated))
    assert wins >= 18, fails


# ----------------------------------------------------------------------------- the course stream

def test_goal_anywhere_prob_mixes_courses_without_moving_the_stream():
    base = CourseStream(ProcgenEnvConfig(pool_size=12))
    mixed = CourseStream(ProcgenEnvConfig(pool_size=12, goal_anywhere_prob=0.5))
    assert all(len(s) == 3 for s in base.pool)
    assert [s[:3] for s in mixed.pool] == base.pool  # the same seeds and difficulties, drawn the same way
    kinds = [s[3:] == (ANYWHERE,) for s in mixed.pool]
    assert 2 <= sum(kinds) <= 10
    for s, anywhere in zip(mixed.pool, kinds):
        assert mixed.course(s).name.endswith("_anywhere") == anywhere
        assert _spec(list(s)) == s  # the checkpoint form round-trips
    assert all(len(s) == 4 for s in CourseStream(ProcgenEnvConfig(pool_size=3, goal_anywhere_prob=1.0)).pool)
    with pytest.raises(ValueError, match="goal_anywhere_prob"):
        ProcgenEnvConfig(goal_anywhere_prob=1.5)


# ----------------------------------------------------------------------------- the procgen envs

PCFG = ProcgenEnvConfig(pool_size=3, refresh_every_episodes=1, goal_anywhere_prob=0.5, noise_randomisation=True,
                        mix_courses=("tiny",), mix_prob=0.2)
GOAL = EnvConfig(obs_mode="depth", goal_obs=True,
                 goal=GoalConfig(direction_noise_std=0.05, distance_noise_std_m=0.1, waypoint_spacing_m=2.0))


def test_procgen_env_with_goal_obs_passes_check_env():
    from gymnasium.utils.env_checker import check_env

    env = ProcgenEnv(GOAL, ProcgenEnvConfig(pool_size=2, goal_anywhere_prob=1.0))
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert obs[GOAL_KEY].shape == (4,) and info["course"].endswith("_anywhere")
    start = env.course.start.region.center_m
    obs, info = env.reset(seed=1, options={"waypoints": [start + [1.5, 0.0, 0.0]]})
    np.testing.assert_allclose(info["target_world_m"], start + [1.5, 0.0, 0.0])


def _rollout(venv, n: int, seed: int):
    obs, _ = venv.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [obs[GOAL_KEY].copy()]
    for _ in range(n):
        a = rng.uniform(-1, 1, (venv.num_envs, 3))
        a[:, 0] = np.abs(a[:, 0])
        obs, r, te, tr, info = venv.step(a)
        out += [obs[GOAL_KEY].copy(), obs["depth"].copy(), r.copy(), info["target_world_m"].copy()]
    return out


def test_procgen_vector_env_goal_obs_per_course_deterministic_and_resumes():
    a, b = ProcgenVectorEnv(4, GOAL, PCFG), ProcgenVectorEnv(4, GOAL, PCFG)
    for x, y in zip(_rollout(a, 40, 0), _rollout(b, 40, 0)):
        np.testing.assert_array_equal(x, y)
    # Each sub-env follows its own course's waypoints, ending at that course's goal centre.
    info = a._pose_info()
    for i, t in enumerate(a.task.tasks):
        assert any(np.allclose(info["target_world_m"][i], w) for w in t.default_waypoints_m)
        np.testing.assert_allclose(t.default_waypoints_m[-1], t.course.goal.region.center_m)
    state = copy.deepcopy(a.state_dict())
    c = ProcgenVectorEnv(4, GOAL, PCFG)
    c.load_state_dict(state)
    rng = np.random.default_rng(3)
    for _ in range(30):
        act = rng.uniform(-1, 1, (4, 3))
        oa, ra, *_ = a.step(act)
        oc, rc, *_ = c.step(act)
        np.testing.assert_array_equal(oa[GOAL_KEY], oc[GOAL_KEY])
        np.testing.assert_array_equal(oa["depth"], oc["depth"])
        np.testing.assert_array_equal(ra, rc)
    with pytest.raises(ValueError, match="new generated course"):
        a.set_waypoints(0, [[0.0, 0.0, 1.0]])
    assert "goal" not in ProcgenVectorEnv(2, EnvConfig(obs_mode="depth"), PCFG).single_observation_space.spaces
