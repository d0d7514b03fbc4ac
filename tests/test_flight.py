"""Flight model: action mapping, tracking controller limits, attitude, swept collision.

Independent truth: closed-form waypoints, the numpy SDF of
``scannav.world.distance`` (shares no code with the numba sweep), and dense
re-sampling of every substep segment so a tunnelling sweep would be caught.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from scannav.config import FlightConfig, WorldConfig
from scannav.world.course import Course, Goal, Mover, Region, Start
from scannav.world.distance import signed_distance
from scannav.world.flight import CONTACT_TOL_M, CollisionScene, action_to_waypoint, nearest_primitive
from scannav.world.geometry import Geometry, box, cylinder
from scannav.world.motion import MoverTable, advance_movers, mover_offsets_m
from scannav.world.world import WorldBatch

# A config that defeats any check made only at substep positions: 5 Hz physics,
# 30 m/s, a 5 cm sphere, so one substep spans 6 m -- far more than a 3 cm wall.
FAST = FlightConfig(max_forward_step_m=20.0, physics_hz=5.0, action_period_s=1.0, max_speed_mps=30.0,
                    max_accel_mps2=300.0, drone_radius_m=0.05, min_altitude_m=0.1)


def make_course(rows, movers=(), lo=(-1.0, -5.0, -1.0), hi=(30.0, 5.0, 4.0)) -> Course:
    g = Geometry.from_rows(rows)
    return Course("test", Region(lo, hi), g, (), Start(Region((0, 0, 1.5), (0, 0, 1.5))),
                  Goal(Region((28, -1, 0), (29, 1, 3))), tuple(movers), np.array([[0, 0, 1.5], [28, 0, 1.5]]))


def world(course: Course, flight: FlightConfig = FlightConfig(), n: int = 1, every_n: int = 3) -> WorldBatch:
    return WorldBatch(course, WorldConfig(flight=flight, mover_every_n_actions=every_n), n)


def _subset(g: Geometry, sel: np.ndarray) -> Geometry:
    """The primitives ``sel`` of ``g`` as a static table."""
    return Geometry(g.kind[sel], g.center_m[sel], g.half_m[sel], g.yaw_rad[sel], g.color[sel],
                    np.full(int(sel.sum()), -1, dtype=np.int32), g.texture[sel], g.semantic[sel])


def sdf_with_offsets(g: Geometry, pts: np.ndarray, offs: np.ndarray) -> np.ndarray:
    """Min signed distance (P,) with a different mover offset (P, M, 3) per point, via distance.signed_distance.

    Translating a shape by o is translating the query point by -o, so each mover's
    primitives are queried once with shifted points.
    """
    d = np.full(len(pts), np.inf)
    for m in np.unique(g.mover):
        sel = g.mover == m
        q = pts if m < 0 else pts - offs[:, m]
        d = np.minimum(d, signed_distance(_subset(g, sel), q)[0])
    return d


def check_swept_clearance(w: WorldBatch, s_before, d_before, count_before, res, b: int = 0, dense: int = 6) -> None:
    """Every trace entry and ``dense`` points inside every substep segment keep the sphere out of the geometry."""
    tr = res.trace
    r = w.cfg.flight.drone_radius_m
    table, every_n = w.movers, w.cfg.mover_every_n_actions
    pos, tf = tr.pos_world_m[b], tr.time_frac[b]
    u = np.arange(dense + 1) / dense
    pts = (pos[:-1, None] + u[None, :, None] * (pos[1:] - pos[:-1])[:, None]).reshape(-1, 3)
    times = (tf[:-1, None] + u[None, :] * (tf[1:] - tf[:-1])[:, None]).reshape(-1)
    s = np.array([advance_movers(table, s_before[b], d_before[b], count_before[b], every_n, t)[0] for t in times])
    d = sdf_with_offsets(w.course.geometry, pts, mover_offsets_m(table, s.reshape(len(pts), table.m)))
    k = int(np.argmin(d))
    assert d[k] >= r - 1e-6, f"sphere penetrates by {r - d[k]:.3g} m at substep {k // (dense + 1)}"
    d_entries = sdf_with_offsets(w.course.geometry, pos, tr.mover_offsets_m[b])
    assert d_entries.min() >= r - 1e-6


def step_checked(w: WorldBatch, actions) -> object:
    s, d, c = w.mover_s_m.copy(), w.mover_dir.copy(), w.action_count.copy()
    res = w.step(np.asarray(actions, dtype=np.float64).reshape(w.n, 3), trace=True)
    for b in range(w.n):
        check_swept_clearance(w, s, d, c, res, b)
    return res


# --------------------------------------------------------------------------- action -> waypoint

def test_action_to_waypoint_closed_form():
    cfg = FlightConfig()
    pos = np.array([[1.0, 2.0, 1.5], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    yaw = np.array([0.3, 0.0, -1.0])
    act = np.array([[1.0, 0.5, -1.0], [0.0, 0.0, 0.0], [-1.0, -1.0, 0.5]])
    wp, wyaw = action_to_waypoint(act, pos, yaw, cfg, z_max_m=4.0)
    # gas +1 -> 0.6 m along the new heading 0.3 + 0.5 * 0.5; elevation -1 -> -0.3 m
    assert wyaw[0] == pytest.approx(0.55)
    assert wp[0] == pytest.approx([1 + 0.6 * math.cos(0.55), 2 + 0.6 * math.sin(0.55), 1.2])
    # gas 0 -> half the step, straight ahead
    assert wp[1] == pytest.approx([0.3, 0.0, 1.0]) and wyaw[1] == 0.0
    # gas -1 -> min step 0 (no backwards flight); heading -1 - 0.5; +0.15 m
    assert wp[2] == pytest.approx([0.0, 0.0, 1.15]) and wyaw[2] == pytest.approx(-1.5)
    cfg2 = dataclasses.replace(cfg, min_forward_step_m=0.2)
    wp2, _ = action_to_waypoint(np.array([[0.0, 0.0, 0.0]]), np.zeros((1, 3)) + [0, 0, 1], np.zeros(1), cfg2, 4.0)
    assert wp2[0, 0] == pytest.approx(0.4)


def test_action_clipping_wrap_and_altitude_clamp():
    cfg = FlightConfig()
    pos, yaw = np.array([[0.0, 0.0, 3.5], [0.0, 0.0, 0.4]]), np.array([3.0, 0.0])
    wp, wyaw = action_to_waypoint(np.array([[5.0, 7.0, 9.0], [-3.0, -2.0, -4.0]]), pos, yaw, cfg, z_max_m=4.0)
    wp_c, wyaw_c = action_to_waypoint(np.array([[1.0, 1.0, 1.0], [-1.0, -1.0, -1.0]]), pos, yaw, cfg, z_max_m=4.0)
    assert np.array_equal(wp, wp_c) and np.array_equal(wyaw, wyaw_c)
    assert wyaw[0] == pytest.approx(3.5 - 2 * math.pi)  # wrapped to [-pi, pi)
    assert wp[0, 2] == pytest.approx(4.0 - cfg.drone_radius_m)  # top: bounds minus radius
    assert wp[1, 2] == pytest.approx(cfg.min_altitude_m)


@pytest.mark.parametrize("bad", [np.array([[np.nan, 0, 0]]), np.array([[0, np.inf, 0]]), np.zeros(3),
                                 np.zeros((1, 2)), np.zeros((2, 3))])
def test_action_to_waypoint_rejects_bad_input(bad):
    with pytest.raises(ValueError, match="actions"):
        action_to_waypoint(bad, np.zeros((1, 3)), np.zeros(1), FlightConfig(), 4.0)


def test_kernel_waypoint_matches_action_to_waypoint():
    w = world(make_course([box((20, 0, 1.5), (0.1, 1, 1))]), n=5)
    rng = np.random.default_rng(3)
    for _ in range(6):
        act = rng.uniform(-1.5, 1.5, (5, 3))
        wp, wyaw = action_to_waypoint(act, w.pos_world_m, w.yaw_rad, w.cfg.flight, w.course.bounds.hi_m[2])
        res = w.step(act)
        np.testing.assert_allclose(res.waypoint_world_m, wp, atol=1e-12)
        np.testing.assert_allclose(res.waypoint_yaw_rad, wyaw, atol=1e-12)


# --------------------------------------------------------------------------- SDF

def test_numba_sdf_matches_numpy_reference():
    rng = np.random.default_rng(0)
    rows = []
    for k in range(40):
        c = rng.uniform(-2, 2, 3)
        rows.append(box(c, rng.uniform(0.01, 1, 3), rng.uniform(-4, 4), mover=k % 3 - 1) if k % 2 else
                    cylinder(c, rng.uniform(0.01, 1), rng.uniform(0.01, 1), mover=k % 3 - 1))
    g = Geometry.from_rows(rows)
    movers = MoverTable.from_movers([Mover("a", (1, 0, 0), -1, 1, 0.1), Mover("b", (0, 0.6, 0.8), -1, 1, 0.1)])
    scene = CollisionScene.build(g, movers)
    pts = rng.uniform(-3.5, 3.5, (3000, 3))
    off = rng.uniform(-1, 1, (2, 3))
    d, i = nearest_primitive(scene.prim_f, scene.prim_i, pts, off)
    d_ref, i_ref = signed_distance(g, pts, off)
    np.testing.assert_allclose(d, d_ref, atol=1e-12)
    assert np.mean(i == i_ref) > 0.999 and (d < 0).any() and (d > 0).any()
    # closed form: 0.5 m beyond a yawed box's local +x face, and above a cylinder's cap
    g2 = Geometry.from_rows([box((1, 2, 3), (0.4, 0.2, 0.1), yaw_rad=0.7), cylinder((0, 0, 0), 0.3, 0.5)])
    s2 = CollisionScene.build(g2, MoverTable.from_movers([]))
    p = np.array([[1 + 0.9 * math.cos(0.7), 2 + 0.9 * math.sin(0.7), 3.0], [0.1, 0.1, 1.25]])
    d2, _ = nearest_primitive(s2.prim_f, s2.prim_i, p, np.zeros((0, 3)))
    np.testing.assert_allclose(d2, [0.5, 0.75], atol=1e-12)


# --------------------------------------------------------------------------- tracking controller

def test_tracking_converges_without_overshoot():
    """One long action: the tracker settles on a 0.6 m / 0.5 rad / +0.3 m waypoint within 2 cm."""
    cfg = FlightConfig(action_period_s=2.0)  # four default action periods
    w = world(make_course([box((20, 0, 1.5), (0.1, 1, 1))]), cfg)
    res = w.step(np.array([[1.0, 1.0, 1.0]]), trace=True)
    wp = res.waypoint_world_m[0]
    assert not res.crashed[0]
    assert np.linalg.norm(w.pos_world_m[0] - wp) < 0.02
    assert np.linalg.norm(w.vel_world_mps[0]) < 0.05
    assert w.yaw_rad[0] == pytest.approx(0.5, abs=1e-9)
    # no overshoot: the remaining distance along the start->waypoint line never goes negative
    p = res.trace.pos_world_m[0]
    u = (wp - p[0]) / np.linalg.norm(wp - p[0])
    assert np.all((wp - p) @ u >= -1e-3)
    assert np.all(np.diff(np.linalg.norm(wp - p, axis=1)) <= 1e-9)  # monotone approach
    assert res.path_m[0] == pytest.approx(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def test_hover_actions_bring_the_drone_to_rest():
    w = world(make_course([box((20, 0, 1.5), (0.1, 1, 1))]))
    w.step(np.array([[1.0, 0.0, 0.0]]))
    assert np.linalg.norm(w.vel_world_mps[0]) > 0.3
    for _ in range(4):  # gas -1, no turn/climb: the waypoint is the current position
        w.step(np.array([[-1.0, 0.0, 0.0]]))
    assert np.linalg.norm(w.vel_world_mps[0]) < 0.01
    p = w.pos_world_m.copy()
    w.step(np.array([[-1.0, 0.0, 0.0]]))
    assert np.linalg.norm(w.pos_world_m - p) < 0.01


@pytest.mark.parametrize("cfg", [FlightConfig(), FlightConfig(max_forward_step_m=4.0, max_climb_step_m=1.0)])
def test_speed_accel_and_yaw_rate_limits_hold(cfg):
    w = world(make_course([box((60, 0, 1.5), (0.1, 1, 1))], hi=(80.0, 30.0, 6.0), lo=(-80.0, -30.0, -1.0)), cfg)
    rng = np.random.default_rng(1)
    dt = cfg.action_period_s / cfg.substeps
    vmax_seen = amax_seen = 0.0
    for _ in range(40):
        act = np.column_stack([np.ones(1), rng.choice([-1.0, 1.0], 1), rng.uniform(-1, 1, 1)])
        res = w.step(act, trace=True)
        assert not res.crashed[0]
        tr = res.trace
        v, p, yaw, a = tr.vel_world_mps[0], tr.pos_world_m[0], tr.yaw_rad[0], tr.acc_world_mps2[0]
        speed = np.linalg.norm(v, axis=1)
        accel = np.linalg.norm(np.diff(v, axis=0), axis=1) / dt
        assert speed.max() <= cfg.max_speed_mps + 1e-9
        assert accel.max() <= cfg.max_accel_mps2 + 1e-6
        np.testing.assert_allclose(a[1:], np.diff(v, axis=0) / dt, atol=1e-9)
        dyaw = np.abs((np.diff(yaw) + np.pi) % (2 * np.pi) - np.pi)
        assert dyaw.max() <= cfg.max_yaw_rate_radps * dt + 1e-12
        np.testing.assert_allclose(np.diff(p, axis=0), 0.5 * (v[1:] + v[:-1]) * dt, atol=1e-12)
        vmax_seen, amax_seen = max(vmax_seen, speed.max()), max(amax_seen, accel.max())
    assert amax_seen == pytest.approx(cfg.max_accel_mps2)  # the limit binds ...
    if cfg.max_forward_step_m > 1:
        assert vmax_seen == pytest.approx(cfg.max_speed_mps)  # ... and so does the speed limit


def test_attitude_follows_thrust_direction():
    w = world(make_course([box((20, 0, 1.5), (0.1, 1, 1))]))
    R = w.rot_world_body[0]
    assert np.allclose(R, np.eye(3))  # hovering, yaw 0
    w.step(np.array([[1.0, 0.0, 0.5]]))
    w.step(np.array([[1.0, 1.0, 0.5]]))  # sharp left turn: lateral acceleration in the body frame
    R, a, yaw = w.rot_world_body[0], w.acc_world_mps2[0], w.yaw_rad[0]
    a_left = -math.sin(yaw) * a[0] + math.cos(yaw) * a[1]
    assert abs(a_left) > 0.1 and R[2, 1] * a_left < 0  # left accel -> bank left: left side down, negative roll (FLU)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.linalg.det(R) == pytest.approx(1.0)
    thrust = a + [0, 0, 9.81]
    np.testing.assert_allclose(R[:, 2], thrust / np.linalg.norm(thrust), atol=1e-12)
    assert math.atan2(R[1, 0], R[0, 0]) == pytest.approx(yaw, abs=1e-12)  # body x keeps the heading
    # single-axis check of docs/conventions.md: pure forward accel -> pitch = atan(a / g), nose down
    w2 = world(make_course([box((20, 0, 1.5), (0.1, 1, 1))]))
    w2.step(np.array([[1.0, 0.0, 0.0]]))
    a_f = w2.acc_world_mps2[0, 0]
    assert a_f != 0 and w2.acc_world_mps2[0, 1:] == pytest.approx([0, 0])
    pitch = -math.asin(w2.rot_world_body[0][2, 0])
    assert pitch == pytest.approx(math.atan(a_f / 9.81), abs=1e-12)


# --------------------------------------------------------------------------- swept collision

@pytest.mark.parametrize("cfg", [FlightConfig(), FAST], ids=["default", "fast"])
def test_full_speed_into_3cm_wall_crashes_at_the_wall(cfg):
    wall_x = 8.0
    course = make_course([box((wall_x, 0, 1.5), (0.015, 4.9, 2.4))])
    w = world(course, cfg)
    for k in range(60):
        res = step_checked(w, [[1.0, 0.0, 0.0]])
        if res.crashed[0]:
            break
        assert w.pos_world_m[0, 0] < wall_x
    assert res.crashed[0] and not res.out_of_bounds[0] and res.contact_prim[0] == 0
    x = w.pos_world_m[0, 0]
    assert wall_x - 0.015 - cfg.drone_radius_m - CONTACT_TOL_M <= x <= wall_x - 0.015 - cfg.drone_radius_m
    assert np.all(w.vel_world_mps == 0)
    assert w.clearance_m(0) < CONTACT_TOL_M


def test_fast_drone_through_net_never_touches_a_strand():
    """3 cm strands 0.25 m apart; a 5 cm sphere crossing 6 m per substep either threads a gap or stops on a strand."""
    rows = [box((6.0, y, 1.5), (0.015, 0.015, 1.5)) for y in np.arange(-2.0, 2.01, 0.25)]
    rows += [box((6.0, 0.0, z), (0.015, 2.0, 0.015)) for z in np.arange(0.25, 3.0, 0.25)]
    course = make_course(rows)
    rng = np.random.default_rng(7)
    crashes = 0
    for trial in range(12):
        w = world(course, FAST)
        w.reset(0, (0.0, rng.uniform(-1.5, 1.5), rng.uniform(0.5, 2.5)), rng.uniform(-0.05, 0.05), None)
        for _ in range(4):
            res = step_checked(w, [[1.0, 0.0, rng.uniform(-0.2, 0.2)]])
            if res.crashed[0]:
                crashes += not res.out_of_bounds[0]  # past the net it ends at the far bound
                assert res.out_of_bounds[0] or 0 <= res.contact_prim[0] < len(rows)
                break
    assert crashes >= 6  # the mesh is denser than it is open for a 10 cm sphere


def _obstacle_field(seed: int = 11):
    rng = np.random.default_rng(seed)
    rows = []
    for k in range(40):
        c = (rng.uniform(2, 14), rng.uniform(-4, 4), rng.uniform(0, 3))
        rows.append(box(c, (0.015, rng.uniform(0.3, 2), rng.uniform(0.3, 2)), rng.uniform(-3, 3)) if k % 2 else
                    cylinder(c, rng.uniform(0.015, 0.3), rng.uniform(0.3, 2)))
    rows.append(box((9.0, -2.0, 1.5), (0.015, 2.0, 1.5), mover=0))  # thin moving wall sliding in y
    return make_course(rows, movers=[Mover("wall", (0, 1, 0), 0.0, 4.0, 1.5)], hi=(16.0, 5.0, 4.0))


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), fast=st.booleans())
def test_property_random_flights_never_penetrate(seed, fast):
    rng = np.random.default_rng(seed)
    cfg = FAST if fast else FlightConfig()
    w = world(_obstacle_field(), cfg, every_n=1 if fast else 3)
    w.reset(0, (rng.uniform(0.0, 1.5), rng.uniform(-4, 4), rng.uniform(0.5, 3.0)), rng.uniform(-1, 1), rng)
    if w.clearance_m(0) < 0.01:
        return
    for _ in range(6 if fast else 15):
        res = step_checked(w, [[1.0, rng.uniform(-1, 1), rng.uniform(-1, 1)]])
        if res.crashed[0]:
            if not res.out_of_bounds[0]:  # the reported contact is real (movers as at the contact time)
                tr = res.trace
                k = int(np.argmax(tr.time_frac[0] == tr.time_frac[0, -1]))
                d = sdf_with_offsets(w.course.geometry, tr.pos_world_m[0, k][None], tr.mover_offsets_m[0, k][None])
                assert d[0] - cfg.drone_radius_m < CONTACT_TOL_M
            break
        assert w.clearance_m(0) >= 0.5 * CONTACT_TOL_M - 1e-9


@pytest.mark.parametrize("step_m,radius", [(1.0, 0.33), (3.0, 0.05)])
def test_moving_wall_sweeps_into_hovering_drone(step_m, radius):
    """A 3 cm wall moving +x hits a drone hovering in its path; a fast one must not pass through it."""
    cfg = dataclasses.replace(FlightConfig(), drone_radius_m=radius, physics_hz=5.0 if step_m > 2 else 50.0)
    course = make_course([box((0.0, 0.0, 1.5), (0.015, 3.0, 2.0), mover=0)],
                         movers=[Mover("wall", (1, 0, 0), 0.0, 12.0, step_m, s0_m=1.0)], lo=(-2, -5, -1))
    w = world(course, cfg, every_n=1)
    w.reset(0, (6.0, 0.0, 1.5), 0.0, None)
    for _ in range(10):
        res = step_checked(w, [[-1.0, 0.0, 0.0]])
        assert np.allclose(w.pos_world_m[0], (6.0, 0.0, 1.5))  # hovering: it never moves
        if res.crashed[0]:
            break
    assert res.crashed[0] and res.contact_prim[0] == 0
    k = int(np.argmax(res.trace.time_frac[0] == res.trace.time_frac[0, -1]))
    d, _ = signed_distance(course.geometry, res.trace.pos_world_m[0, k][None], res.trace.mover_offsets_m[0, k])
    assert radius - 1e-6 <= d[0] <= radius + CONTACT_TOL_M  # it stopped at contact, wall in front


def test_leaving_the_bounds_is_a_crash_at_the_boundary():
    course = make_course([box((20, 0, 1.5), (0.1, 1, 1))], hi=(5.0, 5.0, 4.0))
    w = world(course)
    for _ in range(40):
        res = w.step(np.array([[1.0, 0.0, 0.0]]))
        if res.crashed[0]:
            break
    assert res.crashed[0] and res.out_of_bounds[0] and res.contact_prim[0] == -1
    assert 5.0 - CONTACT_TOL_M <= w.pos_world_m[0, 0] <= 5.0


def test_broad_phase_equals_brute_force():
    course = _obstacle_field(seed=5)
    a, b = world(course, n=6, every_n=1), world(course, n=6, every_n=1)
    rng = np.random.default_rng(2)
    for w in (a, b):
        for i in range(6):
            w.reset(i, (0.5, -3 + i, 1.5), 0.0, np.random.default_rng(i))
    crashes = 0
    for _ in range(30):
        act = np.column_stack([np.ones(6), rng.uniform(-0.7, 0.7, 6), rng.uniform(-1, 1, 6)])
        ra, rb = a.step(act), b.step(act, brute_force=True)
        np.testing.assert_array_equal(ra.crashed, rb.crashed)
        np.testing.assert_array_equal(ra.contact_prim, rb.contact_prim)
        tol = np.where(ra.crashed, CONTACT_TOL_M, 1e-12)[:, None]
        assert np.all(np.abs(a.pos_world_m - b.pos_world_m) <= tol)
        crashes += ra.crashed.sum()
        for i in np.flatnonzero(ra.crashed):
            for w in (a, b):
                w.reset(i, (0.5, -3 + i, 1.5), 0.0, np.random.default_rng(100 + i))
    assert crashes > 0
