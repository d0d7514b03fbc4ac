"""The detector-figures script (benchmarks/detector_validation.py) at a small size, plus its ground truth."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from scannav.config import CameraConfig
from scannav.perception.validate import true_view_clearance, validate
from scannav.sensors.camera import Camera
from scannav.world.course import Area, Course, Goal, Region, Start
from scannav.world.geometry import SEM_FLOOR, Geometry, box
from scannav.world.course_yaml import load_course


def test_ground_truth_clearance_is_the_nearest_non_floor_point():
    rows = [box((5, 0, -0.05), (6, 6, 0.05), semantic=SEM_FLOOR, name="floor"),
            box((4.0, 0, 1.5), (0.1, 2, 1.5), name="wall")]  # wall face at x = 3.9
    g = Geometry.from_rows(rows)
    course = Course("t", Region((-1, -6, 0), (11, 6, 4)), g, (Area("a", Region((-1, -6, 0), (11, 6, 4))),),
                    Start(Region((0, -0.1, 1.4), (0.2, 0.1, 1.6))), Goal(Region((9, -1, 0), (10, 1, 3))), (),
                    np.array([[0.1, 0, 1.5], [9.5, 0, 1.5]]))
    cam = CameraConfig()
    pos, rot = np.array([0.5, 0.0, 1.5]), np.eye(3)
    f = Camera(g, cam).render_one(pos, rot, with_ids=True)
    clear, n_floor = true_view_clearance(f.depth_m[0], f.prim_id[0], pos, rot, course, cam)
    assert abs(clear - 3.4) < 0.02  # straight ahead to the wall face; the floor is not an obstacle
    assert n_floor > 100


def test_validation_at_small_size_meets_loose_bars():
    """Bars far below the measured figures, so RANSAC's rounding on another CPU cannot flip the verdict
    (issue 13). Measured on AMD EPYC (AVX2), 40 frames per course, seeds 3 / 4 / 5: precision 1.00 / 1.00 /
    1.00 (bar 0.8), recall 1.00 on 3 / 1 / 4 positives (bar 0.7 from 5 positives), floor normal within
    2 deg on 0.99 / 1.00 / 1.00 of the floor frames (bar 0.9); on the Xeon the README's 1.00 / 1.00 / 0.991."""
    courses = [load_course(c) for c in ("static", "dynamic", "unknown")]
    res = validate(courses, 40, seed=3)
    assert res["frames"] == 120
    assert res["floor_frames"] > 60
    assert res["precision"] >= 0.8 and res["floor_normal_within_2deg"] >= 0.9
    if res["positives"] >= 5:
        assert res["recall"] >= 0.7
    json.dumps(res)  # the script's last line must serialise


def test_script_prints_json_last():
    script = Path(__file__).parents[1] / "benchmarks" / "detector_validation.py"
    out = subprocess.run([sys.executable, str(script), "--frames-per-course", "10"], capture_output=True, text=True,
                         timeout=600, check=True).stdout.strip().splitlines()
    res = json.loads(out[-1])
    assert {"precision", "recall", "floor_normal_within_2deg", "frames"} <= set(res)
