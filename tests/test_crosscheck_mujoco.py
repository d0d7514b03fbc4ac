"""Cross-check scannav's numba depth camera against MuJoCo's ray caster on every shipped course.

The two share no ray-intersection code: scannav's :class:`Camera` uses its own
slab / quadratic kernels with frustum culling, :class:`MjRayCaster` hands the
MJCF export of the same course to ``mujoco.mj_multiRay``. On each shipped
course, from poses along the route (various headings, small tilts like the
flight model's, movers at random offsets on the dynamic course), at least 99%
of the pixels must agree within 1 cm (the design notes' acceptance figure);
the rest may only be pixels grazing an edge.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from scannav.config import CameraConfig
from scannav.sensors.camera import Camera
from scannav.world.course_yaml import load_course
from scannav.world.geometry import KIND_BOX, Geometry
from scannav.world.mjcf import MjRayCaster, export_mjcf

COURSES = ("static", "dynamic", "unknown")
N_POSES = 6
TOL_M = 0.01
MIN_AGREE = 0.99


def _rot(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """rot_world_body = Rz(yaw) @ Ry(pitch) @ Rx(roll) (docs/conventions.md)."""
    cy, sy, cp, sp, cr, sr = (math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch),
                              math.cos(roll), math.sin(roll))
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1.0]])
    ry = np.array([[cp, 0, sp], [0, 1.0, 0], [-sp, 0, cp]])
    rx = np.array([[1.0, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def _clearance_m(geometry: Geometry, offsets_m: np.ndarray, p: np.ndarray) -> float:
    """Smallest distance from point p to any primitive's surface region (negative: inside one)."""
    c = np.array(geometry.center_m)
    moving = geometry.mover >= 0
    if moving.any():
        c[moving] += offsets_m[geometry.mover[moving]]
    d = p - c
    best = np.inf
    for i in range(geometry.n):
        h = geometry.half_m[i]
        if geometry.kind[i] == KIND_BOX:
            cy, sy = math.cos(geometry.yaw_rad[i]), math.sin(geometry.yaw_rad[i])
            local = np.array([cy * d[i, 0] + sy * d[i, 1], -sy * d[i, 0] + cy * d[i, 1], d[i, 2]])
            q = np.abs(local) - h
        else:
            q = np.array([math.hypot(d[i, 0], d[i, 1]) - h[0], abs(d[i, 2]) - h[2]])
        out = np.linalg.norm(np.maximum(q, 0.0))
        best = min(best, out if out > 0 else float(np.max(q)))
    return best


def _route_points(route_m: np.ndarray, fractions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points at arc-length fractions along the polyline, and the heading of their segment."""
    seg = np.diff(route_m, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    pts, yaws = [], []
    for f in fractions:
        s = f * cum[-1]
        k = int(np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1))
        t = (s - cum[k]) / seg_len[k] if seg_len[k] > 0 else 0.0
        pts.append(route_m[k] + t * seg[k])
        yaws.append(math.atan2(seg[k, 1], seg[k, 0]) if np.linalg.norm(seg[k, :2]) > 1e-9 else 0.0)
    return np.array(pts), np.array(yaws)


def _poses(course, rng: np.random.Generator):
    """N_POSES (pos, rot, offsets) along the route with the camera at least 5 cm from every surface."""
    fractions = np.linspace(0.04, 0.96, N_POSES)
    pts, yaws = _route_points(np.asarray(course.route_m, dtype=np.float64), fractions)
    geometry = course.geometry
    out = []
    for p, yaw0 in zip(pts, yaws):
        for _ in range(100):
            if course.movers:
                s = np.array([rng.uniform(mv.s_min_m, mv.s_max_m) for mv in course.movers])
                offsets = np.array([mv.axis for mv in course.movers], dtype=np.float64) * s[:, None]
            else:
                offsets = np.zeros((0, 3))
            yaw = yaw0 + rng.uniform(-1.2, 1.2)
            rot = _rot(yaw, rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2))
            cam = p + rot @ np.asarray(CameraConfig().mount_pos_body_m)
            if _clearance_m(geometry, offsets, cam) > 0.05 and _clearance_m(geometry, offsets, p) > 0.05:
                out.append((p, rot, offsets))
                break
        else:
            raise AssertionError(f"course {course.name}: no free pose found near route point {p}")
    return out


@pytest.fixture(scope="module", params=COURSES)
def course(request):
    return load_course(request.param)


@pytest.mark.parametrize("cfg", [CameraConfig(), CameraConfig(mount_pitch_down_deg=20.0, hfov_deg=80.0)],
                         ids=["default", "pitched"])
def test_numba_camera_agrees_with_mujoco(course, cfg):
    rng = np.random.default_rng(sum(map(ord, course.name)) + int(cfg.mount_pitch_down_deg))
    cam = Camera(course.geometry, cfg)
    ref = MjRayCaster(course.geometry, cfg)
    for k, (pos, rot, offsets) in enumerate(_poses(course, rng)):
        offs = offsets if len(offsets) else None
        got = np.asarray(cam.render_one(pos, rot, offs).depth_m).reshape(cfg.height_px, cfg.width_px)
        want = ref.render_depth(pos, rot, offs)
        err = np.abs(got.astype(np.float64) - want)
        agree = float(np.mean(err <= TOL_M))
        bad = np.argwhere(err > TOL_M)
        detail = ""
        if len(bad):
            v, u = bad[np.argmax(err[err > TOL_M])]
            detail = (f"; worst pixel (v={v}, u={u}): scannav {got[v, u]:.4f} m, mujoco {want[v, u]:.4f} m "
                      f"(mujoco primitive {ref.last_primitive[v, u]})")
        assert agree >= MIN_AGREE, (f"course {course.name}, pose {k} pos={pos.round(3).tolist()}: only "
                                    f"{100 * agree:.2f}% of pixels within {TOL_M} m{detail}")
        # The frame must actually see geometry, or agreement would be trivial.
        assert np.mean(want < cfg.max_range_m) > 0.2, f"course {course.name}, pose {k}: frame sees almost nothing"


def test_shipped_course_exports_to_loadable_mjcf(course, tmp_path):
    out = export_mjcf(course, tmp_path / f"{course.name}.xml")
    m = mujoco.MjModel.from_xml_path(str(out))
    assert m.ngeom == course.geometry.n
    assert m.nmocap == 1 + len({int(k) for k in course.geometry.mover if k >= 0})
