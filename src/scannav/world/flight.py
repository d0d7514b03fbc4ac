"""Flight model: action -> waypoint, low-level tracker, swept ground-truth collision.

Paper §3: the policy outputs a 3-D continuous action (gas, rotation, elevation).
Paper §6: "SCAN is a high-level controller that sends waypoints to a low-level
controller" (RotorS in the paper). This module plays both parts:

1. :func:`action_to_waypoint` turns an action into a waypoint (position, yaw).
2. A tracking controller runs at ``FlightConfig.physics_hz`` for one
   ``action_period_s``: a saturated proportional law on position with a braking
   profile (desired speed ``min(v_max, kp d, sqrt(2 a_brake d))`` towards the
   waypoint at distance ``d``) and an acceleration-limited velocity loop, so
   ``|v| <= max_speed``, ``|a| <= max_accel`` and ``|yaw rate| <= max_yaw_rate``
   hold at every substep and the drone settles without overshoot. The body
   tilts along the thrust direction ``a + g z`` (docs/conventions.md:
   ``pitch = atan(a_fwd / g)`` and ``roll = -atan(a_left / g)`` for one axis).
3. Swept collision by conservative advancement: the drone is a sphere; over a
   substep the sphere centre moves on a straight segment while movers slide
   along their axes. Because a signed distance is 1-Lipschitz in the query
   point and in a shape's translation, primitive ``i`` at clearance ``d_i``
   cannot be touched before the centre and the primitive have together moved
   ``d_i``; the sweep advances by ``min_i d_i / (L + u_i)`` of the substep
   (``L``: drone travel, ``u_i``: its mover's travel) until the substep ends or
   a clearance drops under :data:`CONTACT_TOL_M`. Nothing can tunnel, whatever
   the speed or wall thickness. The same bound with ``L = v_max dt`` certifies
   whole future substeps, so in free space the SDF is evaluated about once per
   action. A per-action broad phase keeps only primitives whose AABB, swept
   over their mover's whole travel, lies within reach (``v_max T + r``).

Units: metres, seconds, radians; world frame x along the course, y left, z up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from ..config import FlightConfig
from .geometry import KIND_BOX, Geometry
from .motion import MV_SMAX, MV_SMIN, MV_STEP, MoverTable, moves_this_action, reflect_travel

GRAVITY_MPS2 = 9.81
"""Gravity used for the attitude (tilt) model, m/s^2."""
CONTACT_TOL_M = 1e-3
"""Clearance below which the sphere is in contact, metres. The sweep stops ``CONTACT_TOL_M / 2`` short of touching."""
POS_GAIN_PER_S = 5.0
"""Position loop gain near the waypoint, 1/s (desired speed = gain * distance)."""
BRAKE_FRACTION = 0.4
"""Share of ``max_accel_mps2`` the braking profile plans with (< 0.5 keeps the linear phase feasible)."""
MAX_SWEEP_ITERS = 64
"""Cap on advancement iterations per substep; when hit (a long graze), the drone stays at the last safe point."""

# Columns of CollisionScene.prim_f (float64) and prim_i (int32).
PF_C, PF_H, PF_COS, PF_SIN, PF_LO, PF_HI = 0, 3, 6, 7, 8, 11  # PF_LO/PF_HI: 3 columns each
PI_KIND, PI_MOVER = 0, 1

# Indices into the float64 parameter vector built by :func:`flight_params`.
(P_DT, P_SUBSTEPS, P_VMAX, P_AMAX, P_YAWRATE, P_RADIUS, P_FWD_MIN, P_FWD_MAX, P_YAW_STEP,
 P_CLIMB, P_ZMIN, P_ZMAX, P_EVERY_N) = range(13)
P_BLO, P_BHI = 13, 16  # course bounds low / high corner, 3 entries each
N_PARAMS = 19


@dataclass(frozen=True)
class CollisionScene:
    """Kernel-ready tables for one course (shared by every drone of a batch)."""

    prim_f: np.ndarray
    """(N, 14) float64: centre (3), half extents (3), cos yaw, sin yaw, swept AABB lo (3), hi (3)."""
    prim_i: np.ndarray
    """(N, 2) int32: kind, mover index (-1 static)."""
    mover_f: np.ndarray
    """(M, 6) float64 from :attr:`MoverTable.packed`."""

    @staticmethod
    def build(geometry: Geometry, movers: MoverTable) -> "CollisionScene":
        """Pack ``geometry``; mover primitives get the AABB swept over their whole travel range."""
        if geometry.n_movers > movers.m:
            raise ValueError(f"geometry references mover {geometry.n_movers - 1} but only {movers.m} movers exist")
        n = geometry.n
        prim_f = np.zeros((n, 14))
        prim_f[:, PF_C:PF_C + 3] = geometry.center_m
        prim_f[:, PF_H:PF_H + 3] = geometry.half_m
        prim_f[:, PF_COS] = np.cos(geometry.yaw_rad)
        prim_f[:, PF_SIN] = np.sin(geometry.yaw_rad)
        lo, hi = geometry.aabb_m()
        moving = geometry.mover >= 0
        if movers.m and np.any(moving):
            ax = movers.axis[geometry.mover[moving]]
            a = ax * movers.s_min_m[geometry.mover[moving], None]
            b = ax * movers.s_max_m[geometry.mover[moving], None]
            lo[moving] += np.minimum(a, b)
            hi[moving] += np.maximum(a, b)
        prim_f[:, PF_LO:PF_LO + 3] = lo
        prim_f[:, PF_HI:PF_HI + 3] = hi
        prim_i = np.column_stack([geometry.kind, geometry.mover]).astype(np.int32).reshape(n, 2)
        return CollisionScene(prim_f, np.ascontiguousarray(prim_i), movers.packed)


def flight_params(cfg: FlightConfig, bounds_lo_m, bounds_hi_m, mover_every_n_actions: int) -> np.ndarray:
    """Pack the flight limits and course bounds into the kernels' float64 parameter vector."""
    if mover_every_n_actions < 1:
        raise ValueError(f"mover_every_n_actions must be >= 1, got {mover_every_n_actions}")
    p = np.zeros(N_PARAMS)
    s = cfg.substeps
    p[P_DT], p[P_SUBSTEPS] = cfg.action_period_s / s, s
    p[P_VMAX], p[P_AMAX], p[P_YAWRATE] = cfg.max_speed_mps, cfg.max_accel_mps2, cfg.max_yaw_rate_radps
    p[P_RADIUS], p[P_FWD_MIN], p[P_FWD_MAX] = cfg.drone_radius_m, cfg.min_forward_step_m, cfg.max_forward_step_m
    p[P_YAW_STEP], p[P_CLIMB] = cfg.max_yaw_step_rad, cfg.max_climb_step_m
    p[P_ZMIN], p[P_ZMAX] = cfg.min_altitude_m, float(bounds_hi_m[2]) - cfg.drone_radius_m
    p[P_EVERY_N] = mover_every_n_actions
    p[P_BLO:P_BLO + 3], p[P_BHI:P_BHI + 3] = bounds_lo_m, bounds_hi_m
    return p


def check_actions(actions: np.ndarray, n: int) -> np.ndarray:
    """Return ``actions`` as a contiguous (n, 3) float64 array, or raise ValueError (shape, NaN/inf)."""
    try:
        a = np.asarray(actions, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"actions must be a numeric ({n}, 3) array: {e}") from None
    if a.shape != (n, 3):
        raise ValueError(f"actions has shape {a.shape}, expected ({n}, 3)")
    a = np.ascontiguousarray(a)
    if not np.isfinite(a).all():
        raise ValueError("actions contains NaN or inf")
    return a


def action_to_waypoint(action: np.ndarray, pos_world_m: np.ndarray, yaw_rad: np.ndarray,
                       cfg: FlightConfig, z_max_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Map actions (B, 3) = (gas, rotation, elevation) to waypoints (paper §3).

    Each component is clipped to [-1, 1] first (policies with Gaussian noise emit
    out-of-range values; clipping is the usual Box-space convention).

    * rotation ``r``: new heading ``yaw + r * max_yaw_step_rad`` (positive = left, CCW),
      wrapped to [-pi, pi);
    * gas ``g``: forward step ``min + (g + 1) / 2 * (max - min)`` along the *new* heading;
    * elevation ``e``: ``dz = e * max_climb_step_m``; the waypoint z is clamped to
      ``[min_altitude_m, z_max_m - drone_radius_m]``.

    Returns ``(wp_pos_world_m (B, 3), wp_yaw_rad (B,))``. Raises ValueError on
    wrong shapes or non-finite values.
    """
    pos = np.asarray(pos_world_m, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"pos_world_m has shape {pos.shape}, expected (B, 3)")
    yaw = np.asarray(yaw_rad, dtype=np.float64)
    if yaw.shape != (pos.shape[0],):
        raise ValueError(f"yaw_rad has shape {yaw.shape}, expected ({pos.shape[0]},)")
    a = np.clip(check_actions(action, pos.shape[0]), -1.0, 1.0)
    new_yaw = _wrap(yaw + a[:, 1] * cfg.max_yaw_step_rad)
    step = cfg.min_forward_step_m + 0.5 * (a[:, 0] + 1.0) * (cfg.max_forward_step_m - cfg.min_forward_step_m)
    wp = pos.copy()
    wp[:, 0] += step * np.cos(new_yaw)
    wp[:, 1] += step * np.sin(new_yaw)
    z_top = z_max_m - cfg.drone_radius_m
    wp[:, 2] = np.maximum(np.minimum(pos[:, 2] + a[:, 2] * cfg.max_climb_step_m, z_top), cfg.min_altitude_m)
    return wp, new_yaw


def _wrap(angle_rad):
    """Wrap to [-pi, pi)."""
    return (angle_rad + np.pi) % (2.0 * np.pi) - np.pi


@numba.njit(cache=True, inline="always")
def _wrap1(x: float) -> float:
    return (x + math.pi) % (2.0 * math.pi) - math.pi


@numba.njit(cache=True, inline="always")
def prim_sdf(prim_f: np.ndarray, kind: int, i: int, px: float, py: float, pz: float,
             ox: float, oy: float, oz: float) -> float:
    """Exact signed distance (m) from point p to primitive ``i`` translated by offset o."""
    dx = px - (prim_f[i, 0] + ox)
    dy = py - (prim_f[i, 1] + oy)
    dz = abs(pz - (prim_f[i, 2] + oz)) - prim_f[i, 5]
    if kind == KIND_BOX:
        c, s = prim_f[i, PF_COS], prim_f[i, PF_SIN]
        qx = abs(c * dx + s * dy) - prim_f[i, 3]  # world -> box frame is Rz(-yaw)
        qy = abs(-s * dx + c * dy) - prim_f[i, 4]
        ex, ey, ez = max(qx, 0.0), max(qy, 0.0), max(dz, 0.0)
        return math.sqrt(ex * ex + ey * ey + ez * ez) + min(max(qx, max(qy, dz)), 0.0)
    dr = math.sqrt(dx * dx + dy * dy) - prim_f[i, 3]
    er, ez = max(dr, 0.0), max(dz, 0.0)
    return math.sqrt(er * er + ez * ez) + min(max(dr, dz), 0.0)


@numba.njit(cache=True)
def nearest_primitive(prim_f, prim_i, points_m, offsets_m):
    """Brute force over all primitives: (min signed distance (P,), argmin (P,)) for points (P, 3).

    Movers sit at ``offsets_m`` (M, 3); metres, world frame.
    """
    n_pts = points_m.shape[0]
    dist = np.full(n_pts, np.inf)
    idx = np.full(n_pts, -1, dtype=np.int64)
    for p in range(n_pts):
        for i in range(prim_f.shape[0]):
            m = prim_i[i, PI_MOVER]
            ox = offsets_m[m, 0] if m >= 0 else 0.0
            oy = offsets_m[m, 1] if m >= 0 else 0.0
            oz = offsets_m[m, 2] if m >= 0 else 0.0
            d = prim_sdf(prim_f, prim_i[i, PI_KIND], i, points_m[p, 0], points_m[p, 1], points_m[p, 2], ox, oy, oz)
            if d < dist[p]:
                dist[p], idx[p] = d, i
    return dist, idx


@numba.njit(cache=True, inline="always")
def _set_rotation(rot: np.ndarray, b: int, yaw: float, ax: float, ay: float, az: float) -> None:
    """rot[b] = Rz(yaw) Ry(pitch) Rx(roll) with body z along the thrust direction a + g z.

    In the yaw-aligned frame the thrust is ``(a_fwd, a_left, g + a_z)``; so
    ``tan(pitch) = a_fwd / (g + a_z)`` (positive pitch = nose down, accelerating
    forward) and ``tan(roll) = -a_left cos(pitch) / (g + a_z)``. With ``a_z = 0``
    and one horizontal axis this is the ``atan(a / g)`` of docs/conventions.md.
    """
    c, s = math.cos(yaw), math.sin(yaw)
    af, al, gz = c * ax + s * ay, -s * ax + c * ay, GRAVITY_MPS2 + az
    pitch = math.atan2(af, gz)
    roll = -math.atan2(al * math.cos(pitch), gz)
    cp, sp, cr, sr = math.cos(pitch), math.sin(pitch), math.cos(roll), math.sin(roll)
    # Ry(pitch) @ Rx(roll)
    m00, m01, m02 = cp, sp * sr, sp * cr
    m10, m11, m12 = 0.0, cr, -sr
    rot[b, 0, 0], rot[b, 0, 1], rot[b, 0, 2] = c * m00 - s * m10, c * m01 - s * m11, c * m02 - s * m12
    rot[b, 1, 0], rot[b, 1, 1], rot[b, 1, 2] = s * m00 + c * m10, s * m01 + c * m11, s * m02 + c * m12
    rot[b, 2, 0], rot[b, 2, 1], rot[b, 2, 2] = -sp, cp * sr, cp * cr


@numba.njit(cache=True)
def attitude_batch(rot: np.ndarray, yaw: np.ndarray, acc: np.ndarray) -> None:
    """Fill rot (B, 3, 3) from headings (B,) and accelerations (B, 3) (see :func:`_set_rotation`)."""
    for b in range(yaw.shape[0]):
        _set_rotation(rot, b, yaw[b], acc[b, 0], acc[b, 1], acc[b, 2])


@numba.njit(cache=True, inline="always")
def _mover_offsets_at(mover_f, s0, d0, travel, tau, off) -> None:
    """off (M, 3) = offsets a fraction ``tau`` of the way through this action's mover travel."""
    for m in range(mover_f.shape[0]):
        s, _ = reflect_travel(s0[m], d0[m], travel[m] * tau, mover_f[m, MV_SMIN], mover_f[m, MV_SMAX])
        off[m, 0], off[m, 1], off[m, 2] = mover_f[m, 0] * s, mover_f[m, 1] * s, mover_f[m, 2] * s


@numba.njit(cache=True)
def _fly_one(b, actions, pos, vel, yaw, acc, rot, mover_s, mover_dir, action_count,
             prim_f, prim_i, mover_f, params, brute, cand,
             out_wp, out_wpyaw, out_crashed, out_oob, out_prim, out_path,
             do_trace, tr_pos, tr_vel, tr_yaw, tr_acc, tr_off, tr_t):
    """Fly drone ``b`` through one action period (waypoint, tracking, sweep, movers); updates state in place."""
    dt, n_sub = params[P_DT], int(params[P_SUBSTEPS])
    vmax, amax, yaw_rate_max, radius = params[P_VMAX], params[P_AMAX], params[P_YAWRATE], params[P_RADIUS]
    tol = CONTACT_TOL_M
    # 1. Waypoint (paper §3), same mapping as action_to_waypoint.
    g = min(max(actions[b, 0], -1.0), 1.0)
    rr = min(max(actions[b, 1], -1.0), 1.0)
    e = min(max(actions[b, 2], -1.0), 1.0)
    wyaw = _wrap1(yaw[b] + rr * params[P_YAW_STEP])
    fwd = params[P_FWD_MIN] + 0.5 * (g + 1.0) * (params[P_FWD_MAX] - params[P_FWD_MIN])
    wx, wy = pos[b, 0] + fwd * math.cos(wyaw), pos[b, 1] + fwd * math.sin(wyaw)
    wz = max(min(pos[b, 2] + e * params[P_CLIMB], params[P_ZMAX]), params[P_ZMIN])
    out_wp[b, 0], out_wp[b, 1], out_wp[b, 2], out_wpyaw[b] = wx, wy, wz, wyaw
    # 2. Movers: this action's travel, spread evenly over the substeps (paper §6 schedule).
    n_mv = mover_f.shape[0]
    moving = moves_this_action(action_count[b], int(params[P_EVERY_N]))
    s0, d0 = mover_s[b].copy(), mover_dir[b].copy()
    travel, u_sub = np.zeros(n_mv), np.zeros(n_mv)
    if moving:
        for m in range(n_mv):
            travel[m] = mover_f[m, MV_STEP]
            u_sub[m] = travel[m] / n_sub  # axis is a unit vector
    off = np.zeros((n_mv, 3))
    # 3. Broad phase: the centre moves at most vmax * T this action.
    reach = vmax * dt * n_sub + radius + tol
    p0x, p0y, p0z = pos[b, 0], pos[b, 1], pos[b, 2]
    nc = 0
    for i in range(prim_f.shape[0]):
        if brute or (prim_f[i, PF_LO] - reach <= p0x <= prim_f[i, PF_HI] + reach
                     and prim_f[i, PF_LO + 1] - reach <= p0y <= prim_f[i, PF_HI + 1] + reach
                     and prim_f[i, PF_LO + 2] - reach <= p0z <= prim_f[i, PF_HI + 2] + reach):
            cand[b, nc] = i
            nc += 1
    # 4. Substeps: tracking controller + conservative-advancement sweep.
    px, py, pz, vx, vy, vz, psi = p0x, p0y, p0z, vel[b, 0], vel[b, 1], vel[b, 2], yaw[b]
    ax, ay, az = acc[b, 0], acc[b, 1], acc[b, 2]
    kp, a_brake = POS_GAIN_PER_S, BRAKE_FRACTION * amax
    safe_until = -1.0  # substep time up to which the current motion is certified collision-free
    crashed, oob, prim, path, t_contact = False, False, -1, 0.0, 0.0
    if do_trace:
        _mover_offsets_at(mover_f, s0, d0, travel, 0.0, off)
        tr_pos[b, 0, 0], tr_pos[b, 0, 1], tr_pos[b, 0, 2] = px, py, pz
        tr_vel[b, 0, 0], tr_vel[b, 0, 1], tr_vel[b, 0, 2] = vx, vy, vz
        tr_acc[b, 0, 0], tr_acc[b, 0, 1], tr_acc[b, 0, 2] = ax, ay, az
        tr_yaw[b, 0], tr_t[b, 0] = psi, 0.0
        tr_off[b, 0] = off
    for k in range(n_sub):
        if not crashed:
            ex, ey, ez = wx - px, wy - py, wz - pz
            dist = math.sqrt(ex * ex + ey * ey + ez * ez)
            vdx = vdy = vdz = 0.0
            if dist > 0.0:
                sp = min(vmax, kp * dist, math.sqrt(2.0 * a_brake * dist)) / dist
                vdx, vdy, vdz = ex * sp, ey * sp, ez * sp
            dvx, dvy, dvz = vdx - vx, vdy - vy, vdz - vz
            dvn = math.sqrt(dvx * dvx + dvy * dvy + dvz * dvz)
            sc = 1.0 if dvn <= amax * dt else amax * dt / dvn
            nvx, nvy, nvz = vx + sc * dvx, vy + sc * dvy, vz + sc * dvz
            spd = math.sqrt(nvx * nvx + nvy * nvy + nvz * nvz)
            if spd > vmax:  # convexity already bounds |v|; this only absorbs rounding
                nvx, nvy, nvz = nvx * vmax / spd, nvy * vmax / spd, nvz * vmax / spd
            ax, ay, az = (nvx - vx) / dt, (nvy - vy) / dt, (nvz - vz) / dt
            qx, qy, qz = px + 0.5 * (vx + nvx) * dt, py + 0.5 * (vy + nvy) * dt, pz + 0.5 * (vz + nvz) * dt
            psi = _wrap1(psi + min(max(_wrap1(wyaw - psi), -yaw_rate_max * dt), yaw_rate_max * dt))
            sx, sy, sz = qx - px, qy - py, qz - pz
            seg = math.sqrt(sx * sx + sy * sy + sz * sz)
            if brute or safe_until < k + 1.0:
                t, it = 0.0, 0
                while True:
                    tau = (k + t) / n_sub
                    _mover_offsets_at(mover_f, s0, d0, travel, tau, off)
                    cx, cy, cz = px + t * sx, py + t * sy, pz + t * sz
                    dmin, imin, step_t, horizon = np.inf, -1, np.inf, np.inf
                    for jj in range(nc):
                        i = cand[b, jj]
                        m = prim_i[i, PI_MOVER]
                        um, ox, oy, oz = 0.0, 0.0, 0.0, 0.0
                        if m >= 0:
                            um, ox, oy, oz = u_sub[m], off[m, 0], off[m, 1], off[m, 2]
                        d = prim_sdf(prim_f, prim_i[i, PI_KIND], i, cx, cy, cz, ox, oy, oz) - radius
                        if d < dmin:
                            dmin, imin = d, i
                        free = d - 0.5 * tol
                        if seg + um > 0.0:
                            step_t = min(step_t, free / (seg + um))
                        horizon = min(horizon, free / (vmax * dt + um))
                    db = min(min(cx - params[P_BLO], params[P_BHI] - cx),
                             min(min(cy - params[P_BLO + 1], params[P_BHI + 1] - cy),
                                 min(cz - params[P_BLO + 2], params[P_BHI + 2] - cz)))
                    if seg > 0.0:
                        step_t = min(step_t, (db - 0.5 * tol) / seg)
                    horizon = min(horizon, (db - 0.5 * tol) / (vmax * dt))
                    if dmin < tol or db < tol:
                        crashed, oob, t_contact = True, db < tol, tau
                        prim = imin if dmin < tol else -1
                        qx, qy, qz = cx, cy, cz
                        nvx = nvy = nvz = ax = ay = az = 0.0
                        break
                    safe_until = k + t + horizon
                    t += step_t
                    if t >= 1.0:
                        break
                    it += 1
                    if it >= MAX_SWEEP_ITERS:  # long graze: stop at the last certified point
                        qx, qy, qz = px + t * sx, py + t * sy, pz + t * sz
                        break
            path += math.sqrt((qx - px) ** 2 + (qy - py) ** 2 + (qz - pz) ** 2)
            px, py, pz, vx, vy, vz = qx, qy, qz, nvx, nvy, nvz
            if do_trace:
                tr_t[b, k + 1] = t_contact if crashed else (k + 1.0) / n_sub
                _mover_offsets_at(mover_f, s0, d0, travel, tr_t[b, k + 1], off)
                tr_off[b, k + 1] = off
        elif do_trace:  # after a contact the trace repeats the contact state
            tr_t[b, k + 1] = tr_t[b, k]
            tr_off[b, k + 1] = tr_off[b, k]
        if do_trace:
            tr_pos[b, k + 1, 0], tr_pos[b, k + 1, 1], tr_pos[b, k + 1, 2] = px, py, pz
            tr_vel[b, k + 1, 0], tr_vel[b, k + 1, 1], tr_vel[b, k + 1, 2] = vx, vy, vz
            tr_acc[b, k + 1, 0], tr_acc[b, k + 1, 1], tr_acc[b, k + 1, 2] = ax, ay, az
            tr_yaw[b, k + 1] = psi
    # 5. Write back the state.
    pos[b, 0], pos[b, 1], pos[b, 2] = px, py, pz
    vel[b, 0], vel[b, 1], vel[b, 2] = vx, vy, vz
    acc[b, 0], acc[b, 1], acc[b, 2] = ax, ay, az
    yaw[b] = psi
    _set_rotation(rot, b, psi, ax, ay, az)
    for m in range(n_mv):
        mover_s[b, m], mover_dir[b, m] = reflect_travel(s0[m], d0[m], travel[m],
                                                        mover_f[m, MV_SMIN], mover_f[m, MV_SMAX])
    action_count[b] += 1
    out_crashed[b], out_oob[b], out_prim[b], out_path[b] = crashed, oob, prim, path


@numba.njit(cache=True)
def _all_finite(a: np.ndarray) -> bool:
    for v in a.ravel():
        if not np.isfinite(v):
            return False
    return True


@numba.njit(cache=True)
def fly_batch_serial(actions, pos, vel, yaw, acc, rot, mover_s, mover_dir, action_count,
                     prim_f, prim_i, mover_f, params, brute, cand,
                     out_wp, out_wpyaw, out_crashed, out_oob, out_prim, out_path,
                     do_trace, tr_pos, tr_vel, tr_yaw, tr_acc, tr_off, tr_t):
    """One action for every drone of the batch, single-threaded; returns -1 (nothing changed) on a non-finite action."""
    if not _all_finite(actions):
        return -1
    for b in range(pos.shape[0]):
        _fly_one(b, actions, pos, vel, yaw, acc, rot, mover_s, mover_dir, action_count,
                 prim_f, prim_i, mover_f, params, brute, cand,
                 out_wp, out_wpyaw, out_crashed, out_oob, out_prim, out_path,
                 do_trace, tr_pos, tr_vel, tr_yaw, tr_acc, tr_off, tr_t)
    return 0


@numba.njit(cache=True, parallel=True)
def fly_batch_parallel(actions, pos, vel, yaw, acc, rot, mover_s, mover_dir, action_count,
                       prim_f, prim_i, mover_f, params, brute, cand,
                       out_wp, out_wpyaw, out_crashed, out_oob, out_prim, out_path,
                       do_trace, tr_pos, tr_vel, tr_yaw, tr_acc, tr_off, tr_t):
    """As :func:`fly_batch_serial`, drones spread over the numba threads."""
    if not _all_finite(actions):
        return -1
    for b in numba.prange(pos.shape[0]):
        _fly_one(b, actions, pos, vel, yaw, acc, rot, mover_s, mover_dir, action_count,
                 prim_f, prim_i, mover_f, params, brute, cand,
                 out_wp, out_wpyaw, out_crashed, out_oob, out_prim, out_path,
                 do_trace, tr_pos, tr_vel, tr_yaw, tr_acc, tr_off, tr_t)
    return 0
