"""Smoke test of benchmarks/scale_throughput.py at a tiny size (not a timing test): it runs the local
backend and Ray with 1 and 2 workers, and its last line is the JSON the README and docs/scale.md quote."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "scale_throughput.py"


@pytest.mark.slow
def test_scale_throughput_json():
    res = subprocess.run([sys.executable, str(BENCH), "--course", "tiny", "--obs", "depth", "--envs-per-worker", "1",
                          "--horizon", "8", "--epochs", "1", "--updates", "1"], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    for key in ("local_steps_per_s", "ray_1_steps_per_s", "ray_2_steps_per_s", "ray_overhead", "learner_samples_per_s"):
        assert out[key] > 0, key
    assert out["ray_overhead"] == pytest.approx(out["ray_1_steps_per_s"] / out["local_steps_per_s"], rel=0.01)
    assert len(out["worker_steps_per_s"]["ray_2"]) == 2
    p = out["projection_steps_per_s"]
    assert p["64"] >= p["1"] and p["64"] <= out["bound_steps_per_s"]
    assert out["bytes_per_step"] == 64 * 64 * 4
