"""Course generation time: ``generate_course(seed, difficulty)`` including the loader's validation.

Issue 14 asks for well under 50 ms per course. Seeds 0..N-1 (N = 300, ``--quick`` 60) over
difficulties 0, 0.5 and 1; prints the median, the 95th percentile and the worst, and the primitives
and route length of the courses. The last line printed is one JSON object.

    python benchmarks/procgen_speed.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from scannav.benchinfo import cpu_model  # noqa: E402
from scannav.world.procgen import generate_course  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="60 courses instead of 300")
    args = p.parse_args()
    n = 60 if args.quick else 300
    generate_course(0, 0.5)  # imports and first-call costs out of the figures
    ms, prims, route = [], [], []
    for k in range(n):
        d = (0.0, 0.5, 1.0)[k % 3]
        t0 = time.perf_counter()
        c = generate_course(k, d)
        ms.append(1000 * (time.perf_counter() - t0))
        prims.append(c.geometry.n)
        route.append(float(np.linalg.norm(np.diff(c.route_m, axis=0), axis=1).sum()))
    ms_a = np.array(ms)
    print(f"{n} courses: median {np.median(ms_a):.1f} ms, p95 {np.percentile(ms_a, 95):.1f} ms, "
          f"max {ms_a.max():.1f} ms; median {np.median(prims):.0f} primitives, route {np.median(route):.0f} m")
    print(json.dumps({"courses": n, "median_ms": round(float(np.median(ms_a)), 2),
                      "p95_ms": round(float(np.percentile(ms_a, 95)), 2), "max_ms": round(float(ms_a.max()), 2),
                      "median_primitives": float(np.median(prims)), "median_route_m": round(float(np.median(route)), 1),
                      "load_avg_1min": round(os.getloadavg()[0], 2), "machine": cpu_model()}))


if __name__ == "__main__":
    main()
