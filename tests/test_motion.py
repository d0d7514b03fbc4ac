"""Moving obstacles: reflection at the limits, the every-3-actions schedule, continuous motion, re-randomisation.

Independent truth: a brute-force walker that moves in 1 mm increments and
turns at the limits, hand-computed examples, and the paper §6 schedule counted
by hand.
"""

from __future__ import annotations

import numpy as np
import pytest

from scannav.config import WorldConfig
from scannav.world.course import Course, Goal, Mover, Region, Start
from scannav.world.geometry import Geometry, box
from scannav.world.motion import (MoverTable, advance_movers, mover_offsets_m, moves_this_action, reflect_travel,
                                  reset_movers)
from scannav.world.world import WorldBatch

MOVERS = (Mover("wall", (0.0, 1.0, 0.0), -2.0, 1.0, 0.5, s0_m=0.2),
          Mover("net", (0.0, 0.6, 0.8), 0.0, 1.3, 0.3, s0_m=1.3))


def walker(s: float, direction: float, travel: float, lo: float, hi: float, inc: float = 1e-4):
    """Brute force: walk ``travel`` in small increments, turning around whenever a limit is reached."""
    n = int(round(travel / inc))
    for _ in range(n):
        s += direction * inc
        if s >= hi - 1e-12:
            s, direction = 2 * hi - s, -1.0
        elif s <= lo + 1e-12:
            s, direction = 2 * lo - s, 1.0
    return s, direction


def course_with_movers() -> Course:
    rows = [box((10.0, 0.0, 1.5), (0.1, 1.0, 1.0), mover=0), box((12.0, 0.0, 0.5), (0.015, 1.0, 0.5), mover=1)]
    return Course("m", Region((-1, -5, -1), (20, 5, 4)), Geometry.from_rows(rows), (),
                  Start(Region((0, 0, 1.5), (0, 0, 1.5))), Goal(Region((18, -1, 0), (19, 1, 3))), MOVERS,
                  np.array([[0, 0, 1.5], [18, 0, 1.5]]))


def test_reflect_travel_hand_examples():
    assert reflect_travel(0.8, 1.0, 0.5, 0.0, 1.0) == pytest.approx((0.7, -1.0))  # bounce off the top
    assert reflect_travel(0.2, -1.0, 0.5, 0.0, 1.0) == pytest.approx((0.3, 1.0))  # bounce off the bottom
    assert reflect_travel(0.5, 1.0, 0.5, 0.0, 1.0) == pytest.approx((1.0, -1.0))  # exactly at the limit: reversed
    assert reflect_travel(0.5, -1.0, 0.5, 0.0, 1.0) == pytest.approx((0.0, 1.0))
    assert reflect_travel(0.3, 1.0, 2.0, 0.0, 1.0) == pytest.approx((0.3, 1.0))  # a full round trip
    assert reflect_travel(0.4, 1.0, 0.3, 0.4, 0.4) == (0.4, 1.0)  # no travel range: stays put


def test_reflect_travel_matches_brute_force_walker():
    rng = np.random.default_rng(0)
    for _ in range(200):
        lo = rng.uniform(-3, 1)
        hi = lo + rng.uniform(0.2, 3)
        s, d, travel = rng.uniform(lo, hi), rng.choice([-1.0, 1.0]), rng.uniform(0, 5)
        s_ref, d_ref = walker(s, d, travel, lo, hi)
        s_new, d_new = reflect_travel(s, d, travel, lo, hi)
        assert s_new == pytest.approx(s_ref, abs=2e-4)
        if min(s_ref - lo, hi - s_ref) > 1e-3:
            assert d_new == d_ref


def test_schedule_counts_three_actions_per_mover_step():
    assert [moves_this_action(k, 3) for k in range(9)] == [False, False, True] * 3
    assert all(moves_this_action(k, 1) for k in range(5))


def test_world_movers_step_once_every_three_actions_and_stay_in_limits():
    w = WorldBatch(course_with_movers(), WorldConfig(mover_every_n_actions=3), 1)
    w.reset(0, (0.0, 0.0, 1.5), 0.0, np.random.default_rng(4))
    table = w.movers
    s_prev, d_prev = w.mover_s_m[0].copy(), w.mover_dir[0].copy()
    reversals = 0
    for k in range(600):
        w.step(np.array([[-1.0, 0.0, 0.0]]))  # hover far from the movers
        s, d = w.mover_s_m[0], w.mover_dir[0]
        assert np.all(s >= table.s_min_m - 1e-12) and np.all(s <= table.s_max_m + 1e-12)
        if (k + 1) % 3:
            assert np.array_equal(s, s_prev) and np.array_equal(d, d_prev)
        else:
            # each mover covered exactly step_m of path: straight, or up to a limit and back
            for j in range(table.m):
                lo, hi, step = table.s_min_m[j], table.s_max_m[j], table.step_m[j]
                ahead = (hi - s_prev[j]) if d_prev[j] > 0 else (s_prev[j] - lo)
                if step < ahead:
                    assert s[j] == pytest.approx(s_prev[j] + d_prev[j] * step, abs=1e-12) and d[j] == d_prev[j]
                else:
                    limit = hi if d_prev[j] > 0 else lo
                    assert s[j] == pytest.approx(limit - d_prev[j] * (step - ahead), abs=1e-12)
                    assert d[j] == -d_prev[j]
                    reversals += 1
        s_prev, d_prev = s.copy(), d.copy()
    assert reversals > 20
    assert w.action_count[0] == 600


def test_mover_moves_continuously_during_its_action():
    w = WorldBatch(course_with_movers(), WorldConfig(mover_every_n_actions=3), 1)
    w.reset(0, (0.0, 0.0, 1.5), 0.0, None)  # s0: wall at 0.2 moving +, net at its top limit 1.3
    for _ in range(2):
        res = w.step(np.array([[-1.0, 0.0, 0.0]]), trace=True)
        assert np.ptp(res.trace.mover_offsets_m[0], axis=0).max() == 0  # no step in actions 0, 1
    res = w.step(np.array([[-1.0, 0.0, 0.0]]), trace=True)
    off, n = res.trace.mover_offsets_m[0], w.cfg.flight.substeps
    frac = np.arange(n + 1) / n
    np.testing.assert_allclose(off[:, 0], np.outer(0.2 + 0.5 * frac, MOVERS[0].axis), atol=1e-12)
    np.testing.assert_allclose(off[:, 1], np.outer(1.3 - 0.3 * frac, MOVERS[1].axis), atol=1e-12)  # reversed at top
    np.testing.assert_allclose(w.mover_offsets_m()[0], off[-1], atol=1e-12)


def test_reset_movers_is_seeded_and_covers_the_range():
    table = MoverTable.from_movers(MOVERS)
    a, b = reset_movers(table, np.random.default_rng(9)), reset_movers(table, np.random.default_rng(9))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    c = reset_movers(table, np.random.default_rng(10))
    assert not np.array_equal(a[0], c[0])
    rng = np.random.default_rng(1)
    draws = np.array([reset_movers(table, rng) for _ in range(4000)])  # (K, 2, M)
    s, d = draws[:, 0], draws[:, 1]
    for j in range(table.m):
        lo, hi = table.s_min_m[j], table.s_max_m[j]
        assert np.all((s[:, j] >= lo) & (s[:, j] <= hi))
        counts, _ = np.histogram(s[:, j], bins=8, range=(lo, hi))
        assert np.all(np.abs(counts - 500) < 5 * np.sqrt(500))  # uniform within 5 sigma per bin
        assert set(np.unique(d[:, j])) == {-1.0, 1.0} and abs(np.mean(d[:, j] > 0) - 0.5) < 0.04
    s0, d0 = reset_movers(table, None)
    assert np.array_equal(s0, [0.2, 1.3]) and np.array_equal(d0, [1.0, 1.0])


def test_world_reset_redraws_movers_deterministically():
    w1, w2 = (WorldBatch(course_with_movers(), WorldConfig(), 3) for _ in range(2))
    for w in (w1, w2):
        for i in range(3):
            w.reset(i, (0.0, 0.0, 1.5), 0.0, np.random.default_rng(i))
    assert np.array_equal(w1.mover_s_m, w2.mover_s_m) and np.array_equal(w1.mover_dir, w2.mover_dir)
    assert len({tuple(r) for r in w1.mover_s_m}) == 3  # each drone has its own mover state
    before = w1.mover_s_m[1].copy()
    w1.reset(1, (0.0, 0.0, 1.5), 0.0, np.random.default_rng(50), randomize_movers=False)
    assert np.array_equal(w1.mover_s_m[1], before)


def test_offsets_and_advance_helpers():
    table = MoverTable.from_movers(MOVERS)
    off = mover_offsets_m(table, np.array([[1.0, 0.5], [0.0, -1.0]]))
    np.testing.assert_allclose(off[0], [[0, 1, 0], [0, 0.3, 0.4]])
    np.testing.assert_allclose(off[1], [[0, 0, 0], [0, -0.6, -0.8]])
    with pytest.raises(ValueError, match="s_m"):
        mover_offsets_m(table, np.zeros(3))
    s, d = advance_movers(table, np.array([0.2, 1.3]), np.array([1.0, 1.0]), 2, 3, fraction=0.5)
    np.testing.assert_allclose(s, [0.45, 1.15])
    np.testing.assert_array_equal(d, [1.0, -1.0])
    s, d = advance_movers(table, np.array([0.2, 1.3]), np.array([1.0, 1.0]), 3, 3)
    np.testing.assert_array_equal(s, [0.2, 1.3])


@pytest.mark.parametrize("mover,match", [
    (Mover("a", (1.0, 1.0, 0.0), 0.0, 1.0, 0.1), "unit"),
    (Mover("b", (1.0, 0.0, 0.0), 1.0, 0.0, 0.1, s0_m=0.5), "s_min_m"),
    (Mover("c", (1.0, 0.0, 0.0), 0.0, 1.0, -0.1), "step_m"),
    (Mover("d", (1.0, 0.0, 0.0), 0.0, 1.0, 0.1, s0_m=2.0), "s0_m"),
    (Mover("e", (1.0, 0.0, float("nan")), 0.0, 1.0, 0.1), "finite"),
])
def test_mover_table_validation(mover, match):
    with pytest.raises(ValueError, match=match) as e:
        MoverTable.from_movers([mover])
    assert repr(mover.name) in str(e.value)
