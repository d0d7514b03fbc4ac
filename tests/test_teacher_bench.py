"""Smoke test of benchmarks/teacher_cost.py --quick (not a timing test): it runs every label kind and both
safety queries, and its last line is the JSON the closing notes quote."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "teacher_cost.py"


def test_teacher_cost_json():
    res = subprocess.run([sys.executable, str(BENCH), "--quick"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["benchmark"] == "teacher_cost" and out["quick"] and out["candidates"] == 125
    for key in ("route_label_ms_per_call", "nearest_safe_label_ms_per_call", "stall_label_ms_per_call",
                "worst_case_label_ms_per_call", "query_full_ms", "query_cutoff_ms"):
        assert out[key] > 0, key
    assert 0 < out["unsafe_share"] < 1 and 0 <= out["stall_share"] < 1
    # Judged over the movers' worst case, at least as many states are unsafe (the same states, same actions).
    assert out["unsafe_share"] <= out["worst_case_unsafe_share"] < 1
    # Where the teacher intervenes, the nearest-safe label stays nearer the flown action than the route's.
    assert out["nearest_safe_label_gap"] < out["route_label_gap"]
