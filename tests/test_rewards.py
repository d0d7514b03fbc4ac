"""Each reward term on constructed situations (paper §3 rewards)."""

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
