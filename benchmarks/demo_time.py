"""``make demo`` wall-clock on a fresh checkout (issue 7: under 3 minutes, install included).

Full mode clones the repository's committed HEAD into a temporary folder (so
uncommitted files cannot help), then times the two halves of ``make demo`` there:

1. ``install``: ``make .venv/.installed-runtime``, i.e. a new ``.venv`` and
   ``pip install -e .`` of the runtime dependencies (pip's cache and the local
   package index are used as they would be on this machine: a cold download on
   another machine is slower);
2. ``flights``: ``make demo`` on that venv: both shipped policies fly their
   courses, the success table, trajectory PNGs and videos are written.

It checks the outputs: ``success_table.md``, and for static and dynamic a top
view, the XY/XZ/YZ planes and an MP4, and that the table names the SCAN
policies (not the scripted fallback). ``--quick`` skips the clone and install
and times ``python -m scannav demo --episodes 2`` with this interpreter (under
a minute). The last line printed is one JSON object.

    python benchmarks/demo_time.py [--quick] [--keep]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from scannav.benchinfo import cpu_model

REPO = Path(__file__).resolve().parents[1]
TARGET_S = 180.0
COURSES = ("static", "dynamic")
EXPECTED = tuple(f"{c}{suffix}" for c in COURSES for suffix in ("_top.png", "_planes.png", ".mp4"))


def _run(cmd: list[str], cwd: Path, log: Path) -> float:
    """Run ``cmd`` in ``cwd`` with its output appended to ``log``; seconds taken (raises on failure)."""
    t0 = time.perf_counter()
    with open(log, "a") as f:
        proc = subprocess.run(cmd, cwd=cwd, stdout=f, stderr=subprocess.STDOUT)
    dt = time.perf_counter() - t0
    if proc.returncode != 0:
        tail = "".join(log.read_text().splitlines(keepends=True)[-20:])
        raise RuntimeError(f"{' '.join(cmd)} failed with exit code {proc.returncode} in {cwd}:\n{tail}")
    return dt


def _check_outputs(out_dir: Path) -> dict[str, str]:
    """The success table's rows {course: success}; raises if a promised file or a SCAN row is missing."""
    missing = [name for name in EXPECTED + ("success_table.md",) if not (out_dir / name).is_file()]
    if missing:
        raise RuntimeError(f"demo outputs missing in {out_dir}: {missing}")
    rows = {}
    for line in (out_dir / "success_table.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) > 3 and cells[0] in COURSES:
            if "SCAN" not in cells[1]:
                raise RuntimeError(f"course {cells[0]} was flown by {cells[1]!r}, not a shipped SCAN policy")
            rows[cells[0]] = cells[3]
    if set(rows) != set(COURSES):
        raise RuntimeError(f"success table rows {sorted(rows)}, expected {list(COURSES)}")
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="no clone or install: time the flights (2 episodes each)")
    ap.add_argument("--keep", action="store_true", help="keep the temporary checkout (its path is printed)")
    args = ap.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="scannav-demo-bench-"))
    log = tmp / "demo.log"
    res: dict = {"benchmark": "demo_time", "quick": args.quick, "target_s": TARGET_S}
    try:
        if args.quick:
            out = tmp / "out"
            env_cmd = [sys.executable, "-m", "scannav", "demo", "--episodes", "2", "--out", str(out)]
            res["flights_s"] = _run(env_cmd, REPO, log)
            res["install_s"] = None
            res["wall_s"] = res["flights_s"]
            res["episodes_per_course"] = 2
        else:
            head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True,
                                  check=True).stdout.strip()
            clone = tmp / "scannav"
            t0 = time.perf_counter()
            _run(["git", "clone", "-q", str(REPO), str(clone)], tmp, log)
            res["clone_s"] = time.perf_counter() - t0
            res["install_s"] = _run(["make", ".venv/.installed-runtime"], clone, log)
            res["flights_s"] = _run(["make", "demo"], clone, log)
            res["wall_s"] = res["clone_s"] + res["install_s"] + res["flights_s"]
            res["commit"] = head
            res["episodes_per_course"] = 10
            out = clone / "out" / "demo"
        res["success"] = _check_outputs(out)
        res["meets_target"] = None if args.quick else bool(res["wall_s"] <= TARGET_S)
    finally:
        if args.keep:
            print(f"kept {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)
    res["machine"] = {"cpu": cpu_model(), "cpu_count": os.cpu_count(), "loadavg_1min_after": os.getloadavg()[0]}

    if not args.quick:
        print(f"clone    : {res['clone_s']:6.1f} s")
        print(f"install  : {res['install_s']:6.1f} s  (new .venv, pip install -e .)")
    print(f"flights  : {res['flights_s']:6.1f} s  ({res['episodes_per_course']} episodes per course, "
          f"success {res['success']})")
    if not args.quick:
        print(f"make demo: {res['wall_s']:6.1f} s  (target <= {TARGET_S:.0f} s: "
              f"{'met' if res['meets_target'] else 'NOT met'})")
    print(f"machine  : {res['machine']['cpu']} x{res['machine']['cpu_count']}, "
          f"load average (1 min) {res['machine']['loadavg_1min_after']:.2f} after")
    print(json.dumps(res, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
