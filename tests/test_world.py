"""WorldBatch / World: state handling, validation, determinism, batching, rendering, real courses.

Independent truth: ``scannav.world.distance.signed_distance`` for clearance and
non-penetration, a B=1 world for the batch-independence check, the serial
kernel for the threaded one.
"""

from __future__ import annotations

import numpy as np
import pytest

from scannav.config import WorldConfig
from scannav.world.course import Course, Goal, Mover, Region, Start
from scannav.world.course_yaml import list_courses, load_course
from scannav.world.distance import signed_distance
from scannav.world.flight import CONTACT_TOL_M
from scannav.world.geometry import Geometry, box, cylinder
from scannav.world.motion import advance_movers, mover_offsets_m
from scannav.world.world import World, WorldBatch

STATE = ("pos_world_m", "vel_world_mps", "acc_world_mps2", "yaw_rad", "rot_world_body", "mover_s_m", "mover_dir",
         "action_count")


def small_course() -> Course:
    rows = [box((6.0, 0.0, 1.5), (0.015, 2.0, 1.5)), cylinder((3.0, 1.5, 1.5), 0.2, 1.5),
            box((9.0, -1.0, 1.5), (0.1, 1.0, 1.5), mover=0)]
    return Course("small", Region((-1, -4, -1), (14, 4, 4)), Geometry.from_rows(rows), (),
                  Start(Region((0, 0, 1.5), (0, 0, 1.5)), yaw_rad=0.3), Goal(Region((12, -1, 0), (13, 1, 3))),
                  (Mover("wall", (0, 1, 0), 0.0, 2.0, 0.5),), np.array([[0, 0, 1.5], [12, 0, 1.5]]))


def snapshot(w: WorldBatch) -> dict[str, np.ndarray]:
    return {k: getattr(w, k).copy() for k in STATE}


def sdf_with_offsets(g: Geometry, pts: np.ndarray, offs: np.ndarray) -> np.ndarray:
    """Min signed distance (P,) with per-point mover offsets (P, M, 3): shift the points instead of the shapes."""
    d = np.full(len(pts), np.inf)
    for m in np.unique(g.mover):
        sel = g.mover == m
        sub = Geometry(g.kind[sel], g.center_m[sel], g.half_m[sel], g.yaw_rad[sel], g.color[sel],
                       np.full(int(sel.sum()), -1, dtype=np.int32), g.texture[sel], g.semantic[sel])
        d = np.minimum(d, signed_distance(sub, pts if m < 0 else pts - offs[:, m])[0])
    return d


def test_initial_state_and_shapes():
    w = WorldBatch(small_course(), WorldConfig(), 4)
    assert w.pos_world_m.shape == (4, 3) and np.allclose(w.pos_world_m, [0, 0, 1.5])
    assert w.mover_s_m.shape == (4, 1) and w.mover_dir.shape == (4, 1) and w.action_count.dtype == np.int64
    c, s = np.cos(0.3), np.sin(0.3)
    np.testing.assert_allclose(w.rot_world_body[2], [[c, -s, 0], [s, c, 0], [0, 0, 1]], atol=1e-15)
    assert w.mover_offsets_m().shape == (4, 1, 3)
    res = w.step(np.zeros((4, 3)))
    for name, shape, dtype in [("crashed", (4,), np.bool_), ("out_of_bounds", (4,), np.bool_),
                               ("contact_prim", (4,), np.int64), ("waypoint_world_m", (4, 3), np.float64),
                               ("waypoint_yaw_rad", (4,), np.float64), ("path_m", (4,), np.float64)]:
        arr = getattr(res, name)
        assert arr.shape == shape and arr.dtype == dtype, name
    assert res.trace is None
    with pytest.raises(ValueError, match="n must be"):
        WorldBatch(small_course(), WorldConfig(), 0)


@pytest.mark.parametrize("bad", ["nan", "inf", "shape", "rows", "ragged"])
def test_bad_action_changes_nothing(bad):
    w = WorldBatch(small_course(), WorldConfig(), 3)
    rng = np.random.default_rng(0)
    for i in range(3):
        w.reset(i, (0.5, i - 1.0, 1.5), 0.1 * i, rng)
    w.step(np.ones((3, 3)))
    before = snapshot(w)
    actions = {"nan": np.array([[1, 0, 0], [0, np.nan, 0], [0, 0, 0.0]]),
               "inf": np.array([[1, 0, 0], [0, 0, 0], [0, 0, -np.inf]]),
               "shape": np.zeros((3, 2)), "rows": np.zeros((2, 3)), "ragged": [[0, 0, 0], [0, 0]]}[bad]
    with pytest.raises(ValueError, match="actions"):
        w.step(actions)
    for k, v in before.items():
        assert np.array_equal(getattr(w, k), v), k


def test_reset_state_and_validation():
    w = WorldBatch(small_course(), WorldConfig(), 2)
    w.step(np.ones((2, 3)))
    w.reset(1, (1.0, 0.5, 2.0), 7.0, np.random.default_rng(3))
    assert np.array_equal(w.pos_world_m[1], [1.0, 0.5, 2.0]) and np.all(w.vel_world_mps[1] == 0)
    assert w.yaw_rad[1] == pytest.approx(7.0 - 2 * np.pi) and w.action_count[1] == 0 and w.action_count[0] == 1
    np.testing.assert_allclose(w.rot_world_body[1][:2, :2],
                               [[np.cos(w.yaw_rad[1]), -np.sin(w.yaw_rad[1])],
                                [np.sin(w.yaw_rad[1]), np.cos(w.yaw_rad[1])]], atol=1e-15)
    assert 0 <= w.mover_s_m[1, 0] <= 2.0
    with pytest.raises(ValueError, match="index"):
        w.reset(2, (0, 0, 1), 0.0, None)
    with pytest.raises(ValueError, match="pos_world_m"):
        w.reset(0, (0, np.nan, 1), 0.0, None)
    with pytest.raises(ValueError, match="pos_world_m"):
        w.reset(0, (0, 1), 0.0, None)


def _rollout(seed: int, n: int = 3, steps: int = 25):
    w = WorldBatch(small_course(), WorldConfig(mover_every_n_actions=1), n)
    rng = np.random.default_rng(seed)
    for i in range(n):
        w.reset(i, (0.0, rng.uniform(-1, 1), rng.uniform(1, 2)), rng.uniform(-0.5, 0.5), rng)
    out = []
    for _ in range(steps):
        res = w.step(np.column_stack([np.ones(n), rng.uniform(-1, 1, (n, 2))]))
        out.append(np.concatenate([w.pos_world_m.ravel(), w.rot_world_body.ravel(), w.mover_s_m.ravel(),
                                   res.crashed, res.contact_prim]))
        for i in np.flatnonzero(res.crashed):
            w.reset(i, (0.0, rng.uniform(-1, 1), 1.5), 0.0, rng)
    return np.array(out)


def test_same_seed_same_trajectory():
    a, b, c = _rollout(5), _rollout(5), _rollout(6)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_batch_members_are_independent_and_match_a_single_world():
    course = small_course()
    big = WorldBatch(course, WorldConfig(), 4)
    singles = [World(course, WorldConfig()) for _ in range(4)]
    for i in range(4):
        big.reset(i, (0.0, -1.5 + i, 1.5), 0.2 * i, np.random.default_rng(i))
        singles[i].reset((0.0, -1.5 + i, 1.5), 0.2 * i, np.random.default_rng(i))
    rng = np.random.default_rng(1)
    for _ in range(20):
        act = rng.uniform(-1, 1, (4, 3))
        res = big.step(act)
        for i, s in enumerate(singles):
            r1 = s.step(act[i])
            assert r1.crashed[0] == res.crashed[i] and r1.contact_prim[0] == res.contact_prim[i]
            assert np.array_equal(s.pos_world_m, big.pos_world_m[i])
            assert np.array_equal(s.rot_world_body, big.rot_world_body[i]) and s.yaw_rad == big.yaw_rad[i]
            assert np.array_equal(s.mover_offsets_m(), big.mover_offsets_m()[i])
    with pytest.raises(ValueError, match="action"):
        singles[0].step(np.zeros((1, 3)))


def test_threaded_kernel_matches_serial():
    course = small_course()
    ws, wp = WorldBatch(course, WorldConfig(), 6, parallel=False), WorldBatch(course, WorldConfig(), 6, parallel=True)
    for w in (ws, wp):
        for i in range(6):
            w.reset(i, (0.0, -2.5 + i, 1.5), 0.0, np.random.default_rng(i))
    rng = np.random.default_rng(0)
    for _ in range(15):
        act = rng.uniform(-1, 1, (6, 3))
        r1, r2 = ws.step(act), wp.step(act)
        assert np.array_equal(r1.crashed, r2.crashed) and np.array_equal(r1.path_m, r2.path_m)
        for k, v in snapshot(ws).items():
            assert np.array_equal(getattr(wp, k), v), k


def test_clearance_matches_signed_distance():
    course = small_course()
    w = WorldBatch(course, WorldConfig(), 1)
    rng = np.random.default_rng(2)
    for _ in range(30):
        p = rng.uniform((0, -3, 0.5), (12, 3, 3))
        w.reset(0, p, 0.0, rng)
        d, _ = signed_distance(course.geometry, p[None], w.mover_offsets_m()[0])
        assert w.clearance_m(0) == pytest.approx(d[0] - w.cfg.flight.drone_radius_m, abs=1e-12)


class RecordingCamera:
    def render(self, pos_world_m, rot_world_body, mover_offsets_m, with_ids=False):
        self.args = (pos_world_m, rot_world_body, mover_offsets_m, with_ids)
        return "frame"


def test_render_passes_the_whole_batch_to_the_camera():
    w = WorldBatch(small_course(), WorldConfig(), 3)
    w.step(np.ones((3, 3)))
    cam = RecordingCamera()
    assert w.render(cam, with_ids=True) == "frame"
    pos, rot, off, ids = cam.args
    assert np.array_equal(pos, w.pos_world_m) and np.array_equal(rot, w.rot_world_body) and ids is True
    assert np.array_equal(off, w.mover_offsets_m())


def test_render_with_the_real_camera_sees_the_wall_ahead():
    from scannav.sensors.camera import Camera

    course = small_course()
    w = WorldBatch(course, WorldConfig(), 2)
    w.reset(0, (2.0, -1.0, 1.5), 0.0, None)  # facing the 3 cm wall at x = 6 - 0.015
    w.reset(1, (2.0, -1.0, 1.5), np.pi, None)  # facing backwards: the bound is not geometry
    frame = w.render(Camera(course.geometry, w.cfg.camera))
    cam = w.cfg.camera
    h, wd = cam.height_px, cam.width_px
    centre = frame.depth_m[0, h // 2 - 1:h // 2 + 1, wd // 2 - 1:wd // 2 + 1]
    np.testing.assert_allclose(centre, 6.0 - 0.015 - 2.0 - cam.mount_pos_body_m[0], atol=1e-3)
    assert np.all(frame.depth_m[1] == cam.max_range_m)


# --------------------------------------------------------------------------- shipped courses

@pytest.mark.parametrize("name", list_courses())
def test_shipped_course_random_flights_never_penetrate(name):
    course = load_course(name)
    cfg = WorldConfig()
    w = WorldBatch(course, cfg, 4)
    rng = np.random.default_rng(0)
    r = cfg.flight.drone_radius_m
    start = course.start.region
    for i in range(4):
        w.reset(i, rng.uniform(start.lo_m, start.hi_m), course.start.yaw_rad, rng)
        assert w.clearance_m(i) > 0
    crashes = 0
    for _ in range(40):
        s0, d0, c0 = w.mover_s_m.copy(), w.mover_dir.copy(), w.action_count.copy()
        act = np.column_stack([np.ones(4), rng.uniform(-0.6, 0.6, 4), rng.uniform(-1, 1, 4)])
        res = w.step(act, trace=True)
        tr = res.trace
        for i in range(4):
            s = np.array([advance_movers(w.movers, s0[i], d0[i], c0[i], cfg.mover_every_n_actions, t)[0]
                          for t in tr.time_frac[i]])
            d = sdf_with_offsets(course.geometry, tr.pos_world_m[i], 
                                 mover_offsets_m(w.movers, s.reshape(len(s), w.movers.m)))
            assert d.min() >= r - 1e-6, f"{name}: drone {i} penetrates by {r - d.min():.3g} m"
            if res.crashed[i]:
                crashes += 1
                if not res.out_of_bounds[i]:
                    assert d[-1] - r < CONTACT_TOL_M
                w.reset(i, rng.uniform(start.lo_m, start.hi_m), course.start.yaw_rad, rng)
    assert crashes > 0  # the random pilot does hit things: the checks above were exercised


@pytest.mark.parametrize("every_n", [1, 3])
def test_dynamic_course_movers_follow_the_schedule(every_n):
    course = load_course("dynamic")
    w = WorldBatch(course, WorldConfig(mover_every_n_actions=every_n), 1)
    w.reset(0, course.start.region.center_m, 0.0, np.random.default_rng(1))
    table = w.movers
    moved = []
    for k in range(30):
        s = w.mover_s_m[0].copy()
        w.step(np.array([[-1.0, 0.0, 0.0]]))
        moved.append(not np.array_equal(s, w.mover_s_m[0]))
        assert np.all(w.mover_s_m[0] >= table.s_min_m) and np.all(w.mover_s_m[0] <= table.s_max_m)
    assert moved == [(k + 1) % every_n == 0 for k in range(30)]


def test_dynamic_obstacles_are_slightly_slower_than_the_uav_at_every_action():
    """Default schedule (paper §4.1: constant speed, slightly slower than the UAV): each action moves a
    wall 0.5 m (< the UAV's 0.6 m forward step) and a net 0.2 m (< its 0.3 m climb step)."""
    cfg = WorldConfig()
    assert cfg.mover_every_n_actions == 1
    course = load_course("dynamic")
    fl = cfg.flight
    for m in course.movers:
        limit = fl.max_climb_step_m if abs(m.axis[2]) > 0.5 else fl.max_forward_step_m
        assert 0.5 * limit <= m.step_m < limit, (m.name, m.step_m)
