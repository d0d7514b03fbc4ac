"""Start samplers (paper §3.1): D, RSP collision-free draws, CSS update/alternation/argmin, sharing."""

import multiprocessing as mp

import numpy as np
import pytest

from scannav.env.starts import CSSTable, StartConfig, StartSampler
from scannav.world.course import Area, Course, Goal, Region, Start
from scannav.world.distance import signed_distance
from scannav.world.geometry import Geometry, SEM_FLOOR, box


def _course():
    rows = [
        box((10, 0, -0.05), (10.5, 3, 0.05), semantic=SEM_FLOOR, name="floor"),
        box((5, 0.8, 1.5), (0.4, 0.4, 1.5), name="pillar"),
        box((12, -1.0, 1.5), (0.3, 0.6, 1.5), name="block"),
    ]
    g = Geometry.from_rows(rows)
    return Course(
        name="t", bounds=Region((0, -3, 0), (20, 3, 4)), geometry=g,
        areas=(Area("a1", Region((0, -3, 0), (10, 3, 4))), Area("a2", Region((10, -3, 0), (20, 3, 4)))),
        start=Start(Region((0.8, -0.2, 1.3), (1.2, 0.2, 1.7)), 0.0), goal=Goal(Region((18, -3, 0), (20, 3, 4))),
        movers=(), route_m=np.array([[1, 0, 1.5], [19, 0, 1.5]]),
    )


def test_css_update_is_mean_of_latest_two():
    t = CSSTable(4)
    t.update(2, 10.0)
    assert t.values()[2] == 5.0  # (0 + 10) / 2
    t.update(2, -4.0)
    assert t.values()[2] == 0.5  # (5 - 4) / 2
    np.testing.assert_array_equal(t.counts(), [0, 0, 2, 0])
    with pytest.raises(ValueError, match="subset"):
        t.update(4, 1.0)
    with pytest.raises(ValueError, match="finite"):
        t.update(0, float("nan"))


def test_css_argmin_ties_pick_earliest():
    t = CSSTable(3)
    assert t.argmin() == 0
    t.update(0, 2.0)
    assert t.argmin() == 1
    t.update(1, 1.0)
    t.update(2, -1.0)
    assert t.argmin() == 2


def test_css_alternates_rsp_and_argmin_subset():
    course = _course()
    cfg = StartConfig(mode="CSS", n_subsets=4)
    s = StartSampler(course, cfg)
    for k in (0, 1, 3):
        s.table.update(k, 3.0)  # subset 2 is now the worst (value 0)
    rng = np.random.default_rng(0)
    kinds, subsets = [], []
    for _ in range(8):
        st = s.sample(rng)
        kinds.append(st.kind)
        subsets.append(st.subset)
    assert kinds == ["RSP", "CSS"] * 4
    assert all(k == 2 for k, kind in zip(subsets, kinds) if kind == "CSS")
    # The CSS start lies inside subset 2's arc-length range.
    st = [s.sample(rng) for _ in range(2)][1]
    assert st.kind == "CSS" and s.subset_of(s.route.project(st.pos_world_m)) in (1, 2, 3)


def test_episode_done_updates_the_start_subset():
    s = StartSampler(_course(), StartConfig(mode="RSP", n_subsets=4))
    st = s.sample(np.random.default_rng(1))
    s.episode_done(st, 8.0)
    assert s.table.values()[st.subset] == 4.0


def test_rsp_starts_are_collision_free_and_spread():
    course = _course()
    cfg = StartConfig(mode="RSP", n_subsets=4)
    s = StartSampler(course, cfg)
    rng = np.random.default_rng(3)
    starts = [s.sample(rng) for _ in range(200)]
    pos = np.array([st.pos_world_m for st in starts])
    d, _ = signed_distance(course.geometry, pos, None)
    assert d.min() >= cfg.min_clearance_m - 1e-9
    assert set(st.subset for st in starts) == {0, 1, 2, 3}
    assert pos[:, 0].min() < 4 and pos[:, 0].max() > 14


def test_mode_d_is_course_start_and_deterministic():
    course = _course()
    s = StartSampler(course, StartConfig(mode="D", d_fixed=True))
    st = s.sample(np.random.default_rng(0))
    np.testing.assert_allclose(st.pos_world_m, [1.0, 0.0, 1.5])
    assert st.kind == "D" and st.subset == -1
    # Default D: uniform in the start region, heading within the jitter; seeded.
    cfg = StartConfig(mode="D")
    draws = [StartSampler(course, cfg).sample(np.random.default_rng(k)) for k in range(200)]
    pos = np.array([d.pos_world_m for d in draws])
    lo, hi = np.asarray(course.start.region.lo_m), np.asarray(course.start.region.hi_m)
    assert (pos >= lo).all() and (pos <= hi).all()
    assert (pos.max(0) - pos.min(0) > 0.8 * (hi - lo)).all()  # spans the region
    yaw = np.array([d.yaw_rad for d in draws]) - course.start.yaw_rad
    assert np.abs(yaw).max() <= cfg.d_yaw_jitter_rad and yaw.std() > 0.3 * cfg.d_yaw_jitter_rad
    again = StartSampler(course, cfg).sample(np.random.default_rng(3))
    np.testing.assert_array_equal(again.pos_world_m, draws[3].pos_world_m)
    a = StartSampler(course, StartConfig(mode="RSP")).sample(np.random.default_rng(7))
    b = StartSampler(course, StartConfig(mode="RSP")).sample(np.random.default_rng(7))
    np.testing.assert_array_equal(a.pos_world_m, b.pos_world_m)


def test_bad_config():
    with pytest.raises(ValueError, match="mode"):
        StartConfig(mode="random")
    with pytest.raises(ValueError, match="subsets"):
        StartSampler(_course(), StartConfig(n_subsets=4), CSSTable(5))


def _worker(table, k, n):
    for _ in range(n):
        table.update(k % table.n_subsets, 1.0)


def test_shared_table_across_processes_loses_no_update():
    table = CSSTable(2, shared=True)
    procs = [mp.get_context("fork").Process(target=_worker, args=(table, k, 200)) for k in range(4)]
    for p in procs:
        p.start()
    for p in procs:
        p.join()
    np.testing.assert_array_equal(table.counts(), [400, 400])
    assert table.values()[0] == pytest.approx(1.0, abs=1e-12)  # converges to G = 1 from 0


def test_state_dict_round_trip():
    a = CSSTable(3)
    a.update(1, 6.0)
    b = CSSTable(3, shared=True)
    b.load_state_dict(a.state_dict())
    np.testing.assert_array_equal(b.values(), a.values())
    np.testing.assert_array_equal(b.counts(), a.counts())
