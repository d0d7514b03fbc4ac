"""Onboard detector vs ground truth on rendered frames across the static, dynamic and unknown courses.

Prints precision/recall of the collision flag (against true clearance in the
camera's view) and the share of floor-visible frames whose RANSAC floor
normal is within 2 degrees. The last line is one JSON object.

    python benchmarks/detector_validation.py [--quick] [--frames-per-course 400]
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "2")

from scannav.perception.validate import validate  # noqa: E402
from scannav.world.course_yaml import load_course  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="60 frames per course")
    p.add_argument("--frames-per-course", type=int, default=400, help="frames per course (default 400 → 1,200 frames)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    n = 60 if args.quick else args.frames_per_course
    t0 = time.perf_counter()
    res = validate([load_course(c) for c in ("static", "dynamic", "unknown")], n, seed=args.seed)
    res["seconds"] = round(time.perf_counter() - t0, 1)
    for name, v in res["per_course"].items():
        print(f"{name:8s} frames={v['frames']} true collisions={v['true_collisions']} fp={v['fp']} fn={v['fn']} "
              f"floor frames={v['floor_frames']} normal ok={v['floor_normal_ok']}")
    print(f"precision {res['precision']:.3f}  recall {res['recall']:.3f}  floor normal <=2deg {res['floor_normal_within_2deg']:.3f}")
    print(json.dumps(res))


if __name__ == "__main__":
    main()
