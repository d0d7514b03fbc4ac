"""The goal observation of the goal-conditioned navigator (issue 17) in ScanNavEnv and the vector env.

Independent truths: body-frame vectors worked out by hand from hand-built rotations (yaw, roll, pitch),
the reach radius on either side of its boundary, Gymnasium's env checker, seeded determinism and a
checkpoint resume, and the env with ``goal_obs`` off (the paper's SCAN) flying exactly as with it on.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from scannav.env.config import EnvConfig
from scannav.env.goal import GOAL_KEY, GoalConfig, WaypointTracker, goal_observation
from scannav.env.noise import NoiseConfig
from scannav.env.scan_env import ScanNavEnv
from scannav.env.starts import StartConfig
from scannav.env.vector_env import ScanNavVectorEnv

GOAL = EnvConfig(obs_mode="depth", goal_obs=True)


def rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


# ----------------------------------------------------------------------------- the vector itself

def test_goal_vector_by_hand_with_yaw_and_roll():
    """Yaw 90 deg then roll 90 deg: body x = world +y, body y = world +z, body z = world +x (by hand)."""
    rot = rz(math.pi / 2) @ rx(math.pi / 2)
    np.testing.assert_allclose(rot, [[0, 0, 1], [1, 0, 0], [0, 1, 0]], atol=1e-12)  # the columns above
    pos, target = np.array([1.0, 2.0, 3.0]), np.array([4.0, 2.0, 7.0])  # offset (3, 0, 4) in the world
    g = goal_observation(pos[None], rot[None], target[None], 10.0)[0]
    # offset . body x = 0, . body y = 4, . body z = 3: (0, 4, 3) / 5, distance 5.
    np.testing.assert_allclose(g, [0.0, 0.8, 0.6, 5.0], atol=1e-6)
    assert g.dtype == np.float32


def test_goal_vector_by_hand_with_yaw_and_pitch():
    """Yaw 180 deg, nose down 30 deg: a target level and straight ahead appears above the nose."""
    rot = rz(math.pi) @ ry(math.radians(30.0))  # positive about y (left) tips the nose down
    np.testing.assert_allclose(rot[:, 0], [-math.cos(math.radians(30)), 0.0, -0.5], atol=1e-12)  # nose
    g = goal_observation(np.zeros((1, 3)), rot[None], np.array([[-2.0, 0.0, 0.0]]), 10.0)[0]
    np.testing.assert_allclose(g, [math.cos(math.radians(30)), 0.0, 0.5, 2.0], atol=1e-6)
    # Straight up in the world, for the same attitude: (sin 30, 0, cos 30) in the body frame.
    g = goal_observation(np.zeros((1, 3)), rot[None], np.array([[0.0, 0.0, 3.0]]), 10.0)[0]
    np.testing.assert_allclose(g, [-0.5, 0.0, math.cos(math.radians(30)), 3.0], atol=1e-6)


def test_goal_distance_is_clipped_and_on_target_is_zero():
    g = goal_observation(np.zeros((2, 3)), np.stack([np.eye(3)] * 2), np.array([[50.0, 0, 0], [0, 0, 0]]), 10.0)
    np.testing.assert_allclose(g, [[1, 0, 0, 10.0], [0, 0, 0, 0.0]])


def test_noise_from_one_generator_per_drone_is_that_drones_own():
    cfg = GoalConfig(direction_noise_std=0.2, distance_noise_std_m=0.5)
    pos, rot, tgt = np.zeros((3, 3)), np.stack([rz(0.3 * k) for k in range(3)]), np.array([[3.0, 1, 0]] * 3)
    rows = goal_observation(pos, rot, tgt, 10.0, cfg, [np.random.default_rng(k) for k in range(3)])
    for k in range(3):
        one = goal_observation(pos[k], rot[k], tgt[k], 10.0, cfg, np.random.default_rng(k))[0]
        np.testing.assert_array_equal(rows[k], one)
        assert abs(np.linalg.norm(rows[k][:3]) - 1.0) < 1e-6 and 0.0 <= rows[k][3] <= 10.0
    with pytest.raises(ValueError, match="rng"):
        goal_observation(pos, rot, tgt, 10.0, cfg)
    with pytest.raises(ValueError, match="2 generators for 3 drones"):
        goal_observation(pos, rot, tgt, 10.0, cfg, [np.random.default_rng(0)] * 2)


def test_waypoints_advance_exactly_at_the_radius():
    t = WaypointTracker(3, reach_radius_m=1.0)
    for i in range(3):
        t.reset(i, np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [20.0, 0.0, 0.0]]))
    passed = t.update(np.array([[0.999999, 0.0, 0.0], [1.0, 0.0, 0.0], [1.000001, 0.0, 0.0]]))
    np.testing.assert_array_equal(passed, [1, 1, 0])  # inside and on the radius advance; just outside does not
    np.testing.assert_array_equal(t.index, [1, 1, 0])
    t.update(np.array([[19.5, 0, 0], [9.5, 0, 0], [0.0, 0, 0]]))  # drone 0 is past waypoint 1: only 1 on
    np.testing.assert_array_equal(t.index, [1, 2, 1])
    t.update(np.array([[10.0, 0, 0], [20.0, 0, 0], [0.0, 0, 0]]))
    np.testing.assert_array_equal(t.index, [2, 2, 1])
    assert t.done.tolist() == [False, True, False]  # the last one stays the target, now reached


@pytest.mark.parametrize("offset,index", [(0.999, 1), (1.001, 0)])
def test_env_target_advances_at_the_reach_radius(offset, index):
    env = ScanNavEnv("tiny", config=GOAL)
    start = env.course.start.region.center_m
    wps = [start + [offset, 0.0, 0.0], start + [3.0, 0.0, 0.0]]
    obs, info = env.reset(seed=0, options={"start_pos_world_m": start, "waypoints": wps})
    assert info["waypoint_index"] == index
    np.testing.assert_allclose(info["target_world_m"], wps[index])
    np.testing.assert_allclose(obs[GOAL_KEY][3], np.linalg.norm(wps[index] - start), atol=1e-5)


# ----------------------------------------------------------------------------- ScanNavEnv

def test_observation_space_and_check_env():
    from gymnasium.utils.env_checker import check_env

    env = ScanNavEnv("tiny", config=GOAL)
    box = env.observation_space[GOAL_KEY]
    np.testing.assert_array_equal(box.low, [-1, -1, -1, 0])
    np.testing.assert_array_equal(box.high, [1, 1, 1, env.cfg.world.camera.max_range_m])
    assert box.shape == (4,) and box.dtype == np.float32
    check_env(env, skip_render_check=True)
    noisy = EnvConfig(obs_mode="depth", goal_obs=True,
                      goal=GoalConfig(direction_noise_std=0.1, distance_noise_std_m=0.3, max_distance_m=4.0))
    env = ScanNavEnv("tiny", config=noisy)
    assert env.observation_space[GOAL_KEY].high[3] == np.float32(4.0)
    check_env(env, skip_render_check=True)  # includes: equal seeds give equal (noisy) observations


def test_goal_obs_is_the_body_frame_vector_to_the_tracked_target():
    env = ScanNavEnv("tiny", config=GOAL)
    obs, info = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(25):
        obs, r, term, trunc, info = env.step(np.array([1.0, rng.uniform(-0.3, 0.3), 0.0]))
        w = env.task.world
        d_body = w.rot_world_body[0].T @ (info["target_world_m"] - w.pos_world_m[0])
        n = np.linalg.norm(d_body)
        np.testing.assert_allclose(obs[GOAL_KEY][:3], d_body / n, atol=1e-6)
        np.testing.assert_allclose(obs[GOAL_KEY][3], min(n, 10.0), rtol=1e-6)
        np.testing.assert_allclose(info["target_world_m"], env.task.tracker.waypoints[0][info["waypoint_index"]])
        if term or trunc:
            break


def test_default_waypoints_follow_the_route_from_the_first_one_ahead_of_the_start():
    from scannav.env.goal import route_waypoints

    cfg = EnvConfig(obs_mode="depth", goal_obs=True, goal=GoalConfig(waypoint_spacing_m=2.0))
    env = ScanNavEnv("corridor", config=cfg)
    wps, s = route_waypoints(env.course.route_m, 2.0, env.course.goal.region.center_m)
    np.testing.assert_allclose(env.task.default_waypoints_m, wps)
    np.testing.assert_allclose(wps[-1], env.course.goal.region.center_m)  # the last is the goal's centre
    for seed in range(6):  # RSP starts lie mid-route: the target is the first waypoint beyond the start
        _, info = env.reset(seed=seed)
        s0 = float(env.task.route.project(info["pos_world_m"]))
        k = info["waypoint_index"]
        assert s[k] > s0 and (k == 0 or s[k - 1] <= s0 + 1e-6 or
                              np.linalg.norm(wps[k - 1] - info["pos_world_m"]) <= 1.0)


def test_randomised_spacing_draws_each_episodes_list_within_its_range_and_is_seeded():
    from scannav.env.goal import route_arclength_m

    cfg = EnvConfig(obs_mode="depth", goal_obs=True, start=StartConfig(mode="D"),
                    goal=GoalConfig(waypoint_spacing_m=1.5, waypoint_spacing_max_m=4.0))
    env, twin = ScanNavEnv("static", config=cfg), ScanNavEnv("static", config=cfg)
    total = float(route_arclength_m(env.course.route_m)[-1])
    counts = []
    for seed in range(12):
        env.reset(seed=seed)
        twin.reset(seed=seed)
        wps = env.task.tracker.waypoints[0]
        np.testing.assert_array_equal(wps, twin.task.tracker.waypoints[0])  # seeded
        np.testing.assert_allclose(wps[-1], env.course.goal.region.center_m)
        gaps = np.linalg.norm(np.diff(wps[:-1], axis=0), axis=1)  # inner points: equal arc-length steps
        assert len(gaps) and gaps.max() <= 4.0 + 1e-9  # a chord is never longer than its arc
        counts.append(len(wps))
    # Every count lies between the coarsest and the densest resampling, and the draws differ.
    assert total / 4.0 - 1 <= min(counts) and max(counts) <= total / 1.5 + 1
    assert len(set(counts)) >= 4
    # The fixed default list (waypoint_spacing_m) is untouched, and a fixed config never draws.
    fixed = ScanNavEnv("static", config=EnvConfig(obs_mode="depth", goal_obs=True, start=StartConfig(mode="D"),
                                                  goal=GoalConfig(waypoint_spacing_m=1.5)))
    np.testing.assert_allclose(fixed.task.default_waypoints_m, env.task.default_waypoints_m)
    for seed in range(3):
        fixed.reset(seed=seed)
        np.testing.assert_array_equal(fixed.task.tracker.waypoints[0], fixed.task.default_waypoints_m)


@pytest.mark.parametrize("lo,hi", [(5.0, 4.0), (2.0, float("nan")), (2.0, float("inf"))])
def test_bad_spacing_range_is_refused(lo, hi):
    with pytest.raises(ValueError, match="waypoint_spacing_max_m"):
        GoalConfig(waypoint_spacing_m=lo, waypoint_spacing_max_m=hi)


def _state_equal(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_state_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_state_equal(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    return a == b


@pytest.mark.parametrize("waypoints,match", [
    ([[1.0, 2.0]], "shape"),
    ([], "shape"),
    ([[1.0, 2.0, 3.0, 4.0]], "shape"),
    ([[1.0, float("nan"), 1.0]], "not finite"),
    ([[1.0, 0.0, 1.0], [1.0, 0.0, float("inf")]], "point 1 is not finite"),
    ([[1.0, 0.0, 1.0], [500.0, 0.0, 1.0]], "point 1 .* outside the course bounds"),
    ([["a", "b", "c"]], "numbers"),
    ([[1, 2, 3], [1, 2]], "waypoints"),
    ("home", "waypoints"),
])
def test_bad_waypoint_options_raise_and_change_nothing(waypoints, match):
    env, twin = ScanNavEnv("tiny", config=GOAL), ScanNavEnv("tiny", config=GOAL)
    env.reset(seed=1)
    twin.reset(seed=1)
    before = copy.deepcopy(env.task.state_dict())
    with pytest.raises(ValueError, match=match):
        env.reset(seed=5, options={"waypoints": waypoints})
    with pytest.raises(ValueError, match=match):  # with a good start option too
        env.reset(options={"start_pos_world_m": env.course.start.region.center_m, "waypoints": waypoints})
    assert _state_equal(env.task.state_dict(), before)
    a = np.array([0.8, 0.1, 0.0])
    oa, ra, *_ = env.step(a)
    ob, rb, *_ = twin.step(a)
    np.testing.assert_array_equal(oa[GOAL_KEY], ob[GOAL_KEY])
    np.testing.assert_array_equal(oa["depth"], ob["depth"])
    assert ra == rb


def test_waypoints_need_goal_obs():
    env = ScanNavEnv("tiny", config=EnvConfig(obs_mode="depth"))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="goal_obs"):
        env.reset(options={"waypoints": [[1.0, 0.0, 1.5]]})
    venv = ScanNavVectorEnv("tiny", num_envs=2, config=EnvConfig(obs_mode="depth"))
    with pytest.raises(ValueError, match="goal_obs"):
        venv.set_waypoints(0, [[1.0, 0.0, 1.5]])


def test_waypoint_option_with_a_start_option_sets_the_episode_list_only():
    env = ScanNavEnv("tiny", config=GOAL)
    start = env.course.start.region.center_m
    wps = [start + [2.0, 0.5, 0.0], start + [4.0, -0.5, 0.2]]
    obs, info = env.reset(seed=0, options={"start_pos_world_m": start, "start_yaw_rad": 0.0, "waypoints": wps})
    np.testing.assert_allclose(info["pos_world_m"], start)
    np.testing.assert_allclose(info["target_world_m"], wps[0])
    np.testing.assert_allclose(obs[GOAL_KEY][:3], np.array([2.0, 0.5, 0.0]) / np.hypot(2.0, 0.5), atol=1e-6)
    _, info = env.reset(seed=0)  # the next episode without the option: the default list again
    assert any(np.allclose(info["target_world_m"], w) for w in env.task.default_waypoints_m)


def test_success_is_still_the_course_goal_region():
    """Reaching the last waypoint away from the goal region ends nothing; the goal region still does."""
    from scannav.eval.episodes import fly_episode, oracle_policy

    cfg = EnvConfig(obs_mode="depth", goal_obs=True, start=StartConfig(mode="D"))
    env = ScanNavEnv("tiny", config=cfg)
    start = env.course.start.region.center_m
    _, info = env.reset(seed=0, options={"waypoints": [start + [0.5, 0.0, 0.0]]})
    assert env.task.tracker.done[0]  # its only waypoint is reached at once
    _, _, term, trunc, info = env.step(np.array([-1.0, 0.0, 0.0]))
    assert not (term or trunc or info["success"])
    rec = fly_episode(env, oracle_policy(env), seed=0)
    assert rec.success


# ----------------------------------------------------------------------------- goal_obs off is the paper's env

def test_goal_obs_off_has_no_key_and_flies_bit_identically():
    """With camera noise and RSP starts (both drawing from the env's generators), the env with goal_obs on
    gives exactly the images, rewards and poses of the env with it off: its noise has generators of its own."""
    noise = NoiseConfig(enabled=True)
    off = ScanNavVectorEnv("tiny", num_envs=3, config=EnvConfig(obs_mode="rgbd", noise=noise))
    on = ScanNavVectorEnv("tiny", num_envs=3, config=EnvConfig(obs_mode="rgbd", noise=noise, goal_obs=True,
                                                               goal=GoalConfig(direction_noise_std=0.2)))
    oa, ia = off.reset(seed=4)
    ob, ib = on.reset(seed=4)
    assert set(oa) == {"rgb", "depth"} and set(ob) == {"rgb", "depth", GOAL_KEY}
    assert "goal" not in off.single_observation_space.spaces and "waypoint_index" not in ia
    rng = np.random.default_rng(1)
    for _ in range(40):
        a = rng.uniform(-1, 1, (3, 3))
        oa, ra, ta, tra, ia = off.step(a)
        ob, rb, tb, trb, ib = on.step(a)
        for k in ("rgb", "depth"):
            np.testing.assert_array_equal(oa[k], ob[k])
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(ta, tb)
        np.testing.assert_array_equal(ia["pos_world_m"], ib["pos_world_m"])
        assert ib["waypoint_index"].shape == (3,) and ib["target_world_m"].shape == (3, 3)
    assert GOAL_KEY not in off.task.state_dict()


# ----------------------------------------------------------------------------- vector env

NOISY = EnvConfig(obs_mode="depth", goal_obs=True,
                  goal=GoalConfig(direction_noise_std=0.1, distance_noise_std_m=0.2, waypoint_spacing_m=1.5))


def _rollout(venv, n: int, seed: int):
    obs, _ = venv.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [obs[GOAL_KEY].copy()]
    for _ in range(n):
        a = rng.uniform(-1, 1, (venv.num_envs, 3))
        a[:, 0] = np.abs(a[:, 0])
        obs, r, te, tr, info = venv.step(a)
        out += [obs[GOAL_KEY].copy(), obs["depth"].copy(), r.copy(), te.copy(), info["waypoint_index"].copy()]
    return out


def test_vector_env_goal_obs_is_seeded_deterministic_and_resumes_bit_identically():
    a, b = ScanNavVectorEnv("tiny", 3, config=NOISY), ScanNavVectorEnv("tiny", 3, config=NOISY)
    ra, rb = _rollout(a, 40, 2), _rollout(b, 40, 2)
    for x, y in zip(ra, rb):
        np.testing.assert_array_equal(x, y)
    assert max(int(w.max()) for w in ra[5::5]) >= 1  # waypoints were passed
    other = _rollout(ScanNavVectorEnv("tiny", 3, config=NOISY), 1, 3)
    assert not np.array_equal(other[0], ra[0])
    state = copy.deepcopy(a.state_dict())
    c = ScanNavVectorEnv("tiny", 3, config=NOISY)
    c.reset(seed=99)
    c.load_state_dict(state)
    rng = np.random.default_rng(7)
    for _ in range(30):
        act = rng.uniform(-1, 1, (3, 3))
        oa, r1, t1, _, ia = a.step(act)
        oc, r2, t2, _, ic = c.step(act)
        np.testing.assert_array_equal(oa[GOAL_KEY], oc[GOAL_KEY])
        np.testing.assert_array_equal(oa["depth"], oc["depth"])
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(ia["target_world_m"], ic["target_world_m"])
    off = ScanNavVectorEnv("tiny", 3, config=EnvConfig(obs_mode="depth"))
    with pytest.raises(ValueError, match="goal_obs"):
        off.load_state_dict(state)


def test_vector_env_set_waypoints_applies_from_the_next_episode():
    venv = ScanNavVectorEnv("tiny", 2, config=GOAL)
    start = venv.course.start.region.center_m
    venv.set_waypoints(1, [start + [2.0, 0.0, 0.0]])
    _, info = venv.reset(seed=0)
    np.testing.assert_allclose(info["target_world_m"][1], start + [2.0, 0.0, 0.0])
    assert any(np.allclose(info["target_world_m"][0], w) for w in venv.task.default_waypoints_m)
    for bad, match in (([[1.0, 2.0]], "shape"), ([[1e4, 0.0, 1.0]], "outside")):
        with pytest.raises(ValueError, match=match):
            venv.set_waypoints(0, bad)
    with pytest.raises(ValueError, match="env index"):
        venv.set_waypoints(2, [start])
    venv.set_waypoints(1, None)
    _, info = venv.reset(seed=0)
    assert any(np.allclose(info["target_world_m"][1], w) for w in venv.task.default_waypoints_m)


def test_set_waypoints_mid_episode():
    env = ScanNavEnv("tiny", config=GOAL)
    with pytest.raises(RuntimeError, match="before reset"):
        env.set_waypoints([[1.0, 0.0, 1.5]])
    env.reset(seed=0)
    env.step(np.array([0.5, 0.0, 0.0]))
    pos = env.task.world.pos_world_m[0].copy()
    before = copy.deepcopy(env.task.state_dict())
    with pytest.raises(ValueError, match="outside the course bounds"):
        env.set_waypoints([[1e4, 0.0, 1.5]])
    assert _state_equal(env.task.state_dict(), before)
    obs = env.set_waypoints([pos + [0.0, 2.0, 0.0]])  # 2 m to the left, in the world
    w = env.task.world
    expect = w.rot_world_body[0].T @ np.array([0.0, 2.0, 0.0])
    np.testing.assert_allclose(obs[GOAL_KEY], [*(expect / 2.0), 2.0], atol=1e-6)
    _, _, _, _, info = env.step(np.array([0.0, 0.0, 0.0]))
    np.testing.assert_allclose(info["target_world_m"], pos + [0.0, 2.0, 0.0])
