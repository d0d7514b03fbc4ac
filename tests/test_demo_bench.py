"""benchmarks/demo_time.py's output check (not a timing test): it passes a complete demo folder and
names what is wrong with an incomplete one or one flown by the scripted fallback."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "demo_time.py"


@pytest.fixture(scope="module")
def dt():
    spec = importlib.util.spec_from_file_location("demo_time", BENCH)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["demo_time"] = mod
    spec.loader.exec_module(mod)
    yield mod
    sys.modules.pop("demo_time", None)


TABLE = """| course | controller | episodes | success | ground-truth crash |
|---|---|---|---|---|
| static | SCAN static.pt | 10 | 100% | 0% |
| dynamic | {dyn} | 10 | 80% | 20% |
"""


def _demo_dir(tmp_path: Path, dyn: str = "SCAN dynamic.pt", skip: str = "") -> Path:
    out = tmp_path / "demo"
    out.mkdir()
    for name in ("static_top.png", "static_planes.png", "static.mp4", "dynamic_top.png", "dynamic_planes.png",
                 "dynamic.mp4"):
        if name != skip:
            (out / name).write_bytes(b"x")
    (out / "success_table.md").write_text(TABLE.format(dyn=dyn))
    return out


def test_complete_demo_output_gives_the_success_rows(dt, tmp_path):
    assert dt._check_outputs(_demo_dir(tmp_path)) == {"static": "100%", "dynamic": "80%"}


def test_missing_video_is_named(dt, tmp_path):
    with pytest.raises(RuntimeError, match="dynamic.mp4"):
        dt._check_outputs(_demo_dir(tmp_path, skip="dynamic.mp4"))


def test_scripted_fallback_is_not_a_demo_of_scan(dt, tmp_path):
    with pytest.raises(RuntimeError, match="dynamic was flown by 'scripted"):
        dt._check_outputs(_demo_dir(tmp_path, dyn="scripted route follower"))
