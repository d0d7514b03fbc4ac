"""TickedWorld: commanded waypoints flown tick by tick with the world's tracker (no ROS needed)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scannav.config import WorldConfig
from scannav.ros.sim_world import ARRIVE_XY_M, TickedWorld, waypoint_to_action, widened_flight
from scannav.world.course_yaml import load_course
from scannav.world.flight import action_to_waypoint
from scannav.world.world import World


@pytest.fixture(scope="module")
def tiny():
    return load_course("tiny")


def test_waypoint_to_action_inverts_the_widened_mapping():
    wide = widened_flight(WorldConfig().flight, 0.02)
    rng = np.random.default_rng(0)
    for _ in range(300):
        pos = rng.uniform([0, -2, 0.5], [10, 2, 2.5])
        yaw = rng.uniform(-math.pi, math.pi)
        wp = pos + rng.uniform([-3, -3, -0.2], [3, 3, 0.2])
        wp[2] = max(wp[2], wide.min_altitude_m)  # below that the mapping clamps (no action reaches it)
        if math.hypot(*(wp - pos)[:2]) <= ARRIVE_XY_M:
            continue
        a = waypoint_to_action(pos, yaw, wp, 0.0, wide)
        got, got_yaw = action_to_waypoint(a[None], pos[None], np.array([yaw]), wide, math.inf)
        np.testing.assert_allclose(got[0], wp, atol=1e-9)
        # Far from the waypoint the heading is the bearing to it.
        assert got_yaw[0] == pytest.approx(math.atan2(*(wp - pos)[1::-1]), abs=1e-9)


def test_near_the_waypoint_the_commanded_yaw_is_tracked():
    wide = widened_flight(WorldConfig().flight, 0.02)
    pos, wp = np.array([1.0, 0.0, 1.5]), np.array([1.03, 0.01, 1.5])
    a = waypoint_to_action(pos, 0.0, wp, 1.2, wide)
    got, got_yaw = action_to_waypoint(a[None], pos[None], np.array([0.0]), wide, math.inf)
    assert got_yaw[0] == pytest.approx(1.2)
    along = 0.03 * math.cos(1.2) + 0.01 * math.sin(1.2)
    np.testing.assert_allclose(got[0], pos + [along * math.cos(1.2), along * math.sin(1.2), 0.0], atol=1e-12)


def test_flies_to_the_command_within_the_tracker_limits(tiny):
    tw = TickedWorld(tiny)
    f = tw.base_cfg.flight
    p0 = tw.world.pos_world_m
    target = p0 + np.array([1.5, 0.3, 0.2])
    tw.command(target, 0.4)
    prev_v, prev_yaw = tw.world.vel_world_mps, tw.world.yaw_rad
    for _ in range(200):  # 4 s
        tw.tick()
        v, yaw = tw.world.vel_world_mps, tw.world.yaw_rad
        assert np.linalg.norm(v) <= f.max_speed_mps + 1e-9
        assert np.linalg.norm(v - prev_v) <= f.max_accel_mps2 * tw.tick_s + 1e-9
        assert abs(math.remainder(yaw - prev_yaw, 2 * math.pi)) <= f.max_yaw_rate_radps * tw.tick_s + 1e-9
        prev_v, prev_yaw = v, yaw
    assert not tw.crashed
    assert np.linalg.norm(tw.world.pos_world_m[:2] - target[:2]) < ARRIVE_XY_M
    assert tw.world.pos_world_m[2] == pytest.approx(target[2], abs=1e-3)
    assert tw.world.yaw_rad == pytest.approx(0.4, abs=1e-9)
    assert tw.time_s == pytest.approx(200 * tw.tick_s)


def test_movers_keep_their_average_speed():
    course = load_course("dynamic")
    cfg = WorldConfig()
    base = World(course, cfg)
    tw = TickedWorld(course, cfg)
    per_step_actions = cfg.mover_every_n_actions
    ticks_per_action = round(cfg.flight.action_period_s / tw.tick_s)
    for k in range(1, 5):
        for _ in range(per_step_actions):
            base.step(np.array([-1.0, 0.0, 0.0]))  # hover; only the movers matter here
        for _ in range(per_step_actions * ticks_per_action):
            tw.tick()
        np.testing.assert_allclose(tw.world.batch.mover_s_m, base.batch.mover_s_m, atol=1e-9,
                                   err_msg=f"after {k} mover steps")


def test_a_command_into_the_pillar_stops_at_contact(tiny):
    tw = TickedWorld(tiny)
    tw.world.reset(np.array([2.5, 0.4, 1.5]), 0.0, None)
    tw.command(np.array([5.0, 0.4, 1.5]), 0.0)
    crashed_at = None
    for k in range(150):
        tw.tick()
        if tw.crashed and crashed_at is None:
            crashed_at = k
    assert crashed_at is not None
    # Contact with the pillar (surface at x = 3.5 on this line) with the 0.33 m sphere: no penetration.
    assert tw.world.clearance_m() >= -1e-6
    assert tw.world.pos_world_m[0] == pytest.approx(3.5 - tw.base_cfg.flight.drone_radius_m, abs=2e-3)
    tw.reset()
    np.testing.assert_allclose(tw.world.pos_world_m, tiny.start.region.center_m)
    assert not tw.crashed


def test_bad_commands_are_refused(tiny):
    tw = TickedWorld(tiny)
    with pytest.raises(ValueError, match="finite"):
        tw.command(np.array([np.nan, 0, 1]), 0.0)
