"""Each reward term on constructed situations (paper §3 rewards)."""

import numpy as np
import pytest

from scannav.env import rewards as R

CFG = R.RewardConfig()


def test_collision_term():
    assert R.collision_reward(True, CFG) == -1.0
    assert R.collision_reward(False, CFG) == 0.0
    assert R.collision_reward(True, R.RewardConfig(collision=-2.5)) == -2.5


def test_area_crossing_pays_once_per_area():
    best = 0
    r, best = R.area_reward(1, best, CFG)  # area 0 -> area 1
    assert (r, best) == (1.0, 1)
    r, best = R.area_reward(0, best, CFG)  # back into area 0: nothing, best kept
    assert (r, best) == (0.0, 1)
    r, best = R.area_reward(1, best, CFG)  # re-enter area 1: already paid
    assert (r, best) == (0.0, 1)
    r, best = R.area_reward(-1, best, CFG)  # between areas
    assert (r, best) == (0.0, 1)
    r, best = R.area_reward(3, best, CFG)  # skipped area 2: pays for 2 and 3
    assert (r, best) == (2.0, 3)


def test_goal_term():
    assert R.goal_reward(True, CFG) == 5.0
    assert R.goal_reward(False, CFG) == 0.0


def test_motivation_forward_positive_backward_negative():
    fwd = R.motivation_reward(2.0, 2.5, CFG)
    back = R.motivation_reward(2.5, 2.0, CFG)
    assert fwd == pytest.approx(0.5)  # 1.0 per metre x 0.5 m
    assert back == pytest.approx(-0.5)
    assert R.motivation_reward(1.0, 1.0, CFG) == 0.0
    # Potential-based: a round trip earns exactly nothing.
    assert R.motivation_reward(0, 3, CFG) + R.motivation_reward(3, 0, CFG) == 0.0


def test_compose_sums_named_terms_and_rejects_missing():
    terms = {"collision": -1.0, "area": 1.0, "goal": 5.0, "motivation": 0.25}
    assert R.compose(terms) == pytest.approx(5.25)
    with pytest.raises(ValueError, match="motivation"):
        R.compose({"collision": 0.0, "area": 0.0, "goal": 0.0})


def test_motivation_potential_is_arc_length_inside_the_corridor_and_drops_outside():
    cfg = R.RewardConfig()
    assert R.motivation_potential(5.0, 0.0, cfg) == 5.0
    assert R.motivation_potential(5.0, cfg.corridor_m, cfg) == 5.0
    assert R.motivation_potential(5.0, cfg.corridor_m + 0.5, cfg) == pytest.approx(5.0 - cfg.off_route_per_m * 0.5)
    np.testing.assert_allclose(R.motivation_potential(np.array([1.0, 2.0]), np.array([0.0, 3.0]), cfg),
                               [1.0, 2.0 - cfg.off_route_per_m * (3.0 - cfg.corridor_m)])


def test_flying_beside_the_pipe_does_not_pay_like_flying_through_it():
    """The shaping trap the off-route term closes (env/rewards.py): beside the static course's pipe,
    2-2.5 m off the route, the potential must be below that of the pipe's entrance."""
    from scannav.world.course_yaml import load_course
    from scannav.world.route import Route

    cfg = R.RewardConfig()
    route = Route(load_course("static").route_m)
    entrance = np.array([26.5, -2.0, 1.5])
    beside = [np.array(p) for p in ([30.5, 1.0, 0.7], [30.5, 1.7, 1.0], [30.9, 1.9, 0.9])]  # where PPO got stuck
    s_in, d_in = route.project_with_distance(entrance)
    assert d_in < 0.05
    for p in beside:
        s_out, d_out = route.project_with_distance(p)
        assert d_out > 1.5 and s_out > s_in + 3.0   # arc length alone would reward the detour
        assert R.motivation_potential(s_out, d_out, cfg) < R.motivation_potential(s_in, d_in, cfg)
