"""Validate the onboard detector against ground truth on rendered frames (issue: detector figures).

For frames sampled across courses, the ray caster also returns the primitive
hit by every pixel. Ground truth is then exact:

* **true clearance in view** - the smallest distance from the drone centre to
  a visible surface point that is *not* floor (stair treads and the upper
  storey count as floor; walls, ceilings, obstacles do not);
* **true collision** - that clearance below the detector's threshold;
* **floor visible** - at least ``min_floor_px`` pixels see a floor surface;
  the true floor normal is world +z.

The detector only sees the depth image and the attitude; we report precision
and recall of its collision flag, and the share of floor-visible frames whose
estimated normal is within 2 degrees of the truth.

Poses: positions uniform in the course's free space (at least the drone
radius from any surface, so frames near obstacles are common), heading
uniform, small random roll/pitch as the flight model produces, movers at
random offsets.
"""

from __future__ import annotations

import numpy as np

from ..config import CameraConfig
from ..sensors.camera import Camera, camera_pose_world, ray_dirs_optical
from ..world.course import Course
from ..world.distance import signed_distance
from ..world.geometry import SEM_FLOOR
from ..world.motion import MoverTable, mover_offsets_m, reset_movers
from .obstacles import DetectorConfig, ObstacleDetector


def _rot(yaw, pitch, roll):
    cy, sy, cp, sp, cr, sr = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def sample_poses(course: Course, n: int, rng: np.random.Generator, radius_m: float = 0.33,
                 max_tilt_rad: float = 0.15) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` free poses: positions (n, 3), rotations (n, 3, 3), mover offsets (n, M, 3)."""
    lo = np.asarray(course.bounds.lo_m) + radius_m
    hi = np.asarray(course.bounds.hi_m) - radius_m
    table = MoverTable.from_movers(course.movers)
    pos, rot, off = [], [], []
    while len(pos) < n:
        s, _ = reset_movers(table, rng)
        o = mover_offsets_m(table, s).reshape(-1, 3)
        p = rng.uniform(lo, hi)
        d, _ = signed_distance(course.geometry, p[None], o if len(o) else None)
        if d[0] < radius_m:
            continue
        pos.append(p)
        rot.append(_rot(rng.uniform(-np.pi, np.pi), rng.uniform(-max_tilt_rad, max_tilt_rad),
                        rng.uniform(-max_tilt_rad, max_tilt_rad)))
        off.append(o)
    return np.array(pos), np.array(rot), np.array(off).reshape(n, len(course.movers), 3)


def true_view_clearance(depth_m: np.ndarray, prim_id: np.ndarray, pos_world_m: np.ndarray, rot_world_body: np.ndarray,
                        course: Course, cam: CameraConfig) -> tuple[float, int]:
    """(clearance to the nearest visible non-floor point, number of floor pixels) for one frame."""
    origin, rot_wo = camera_pose_world(pos_world_m, rot_world_body, cam)
    rays = ray_dirs_optical(cam).reshape(-1, 3)
    z = depth_m.reshape(-1).astype(np.float64)
    ids = prim_id.reshape(-1)
    hit = ids >= 0
    sem = np.where(hit, course.geometry.semantic[np.maximum(ids, 0)], -1)
    pts = origin + (rays * z[:, None]) @ rot_wo.T
    # A floor-tagged surface counts as floor only below the drone: the underside of the upper
    # storey's slab, seen from the ground floor, is a ceiling to the drone.
    floor = (sem == SEM_FLOOR) & (pts[:, 2] < pos_world_m[2] - 0.05)
    obst = hit & ~floor
    if not obst.any():
        return float("inf"), int(floor.sum())
    return float(np.linalg.norm(pts[obst] - pos_world_m, axis=1).min()), int(floor.sum())


def validate(courses: list[Course], frames_per_course: int, seed: int = 0, cam: CameraConfig | None = None,
             det_cfg: DetectorConfig | None = None, min_floor_px: int = 100) -> dict:
    """Run the validation and return its figures (see module doc)."""
    cam = cam or CameraConfig()
    det_cfg = det_cfg or DetectorConfig()
    rng = np.random.default_rng(seed)
    detector = ObstacleDetector(cam, det_cfg, seed=seed)
    tp = fp = fn = tn = 0
    floor_frames = floor_ok = 0
    per_course = {}
    for course in courses:
        pos, rot, off = sample_poses(course, frames_per_course, rng)
        camera = Camera(course.geometry, cam)
        frame = camera.render(pos, rot, off if off.shape[1] else None, with_ids=True)
        det = detector.detect_batch(frame.depth_m, rot)
        c_tp = c_fp = c_fn = c_floor = c_floor_ok = 0
        for b in range(len(pos)):
            clear, n_floor = true_view_clearance(frame.depth_m[b], frame.prim_id[b], pos[b], rot[b], course, cam)
            truth = clear < det_cfg.threshold_m
            pred = bool(det.collision[b])
            c_tp += truth and pred
            c_fp += pred and not truth
            c_fn += truth and not pred
            tn += (not truth) and (not pred)
            if n_floor >= min_floor_px:
                c_floor += 1
                n = det.floor_normal_world[b]
                ang = np.degrees(np.arccos(np.clip(n[2], -1, 1))) if det.floor_found[b] else 180.0
                c_floor_ok += ang <= 2.0
        tp, fp, fn = tp + c_tp, fp + c_fp, fn + c_fn
        floor_frames, floor_ok = floor_frames + c_floor, floor_ok + c_floor_ok
        per_course[course.name] = {k: int(v) for k, v in {
            "frames": len(pos), "true_collisions": c_tp + c_fn, "tp": c_tp, "fp": c_fp, "fn": c_fn,
            "floor_frames": c_floor, "floor_normal_ok": c_floor_ok}.items()}
    return {
        "frames": sum(v["frames"] for v in per_course.values()),
        "precision": tp / max(tp + fp, 1),
        "recall": tp / max(tp + fn, 1),
        "positives": int(tp + fn),
        "negatives": int(tn + fp),
        "floor_frames": int(floor_frames),
        "floor_normal_within_2deg": floor_ok / max(floor_frames, 1),
        "threshold_m": det_cfg.threshold_m,
        "per_course": per_course,
    }
