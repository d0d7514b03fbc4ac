"""Ray is optional: the local backend imports nothing from it, and it is an extra, not a dependency."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_local_training_never_imports_ray(tmp_path):
    code = f"""
import sys
import scannav.agent.trainer, scannav.agent.config, scannav.reproduce.train
from scannav.cli import main
rc = main(["train", "--course", "tiny", "--obs", "depth", "--envs", "2", "--horizon", "16", "--threads", "1",
           "--total-steps", "32", "--no-progress", "--name", "n", "--runs-dir", {str(tmp_path)!r}])
assert rc == 0, rc
loaded = sorted(m for m in sys.modules if m == "ray" or m.startswith("ray."))
assert not loaded, loaded
print("no ray")
"""
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0 and "no ray" in res.stdout, res.stdout + res.stderr
    assert (tmp_path / "n" / "checkpoints").is_dir()


def test_ray_is_an_extra_that_make_test_installs_and_make_demo_does_not():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert not any(d.startswith("ray") for d in project["dependencies"])
    assert project["optional-dependencies"]["ray"] == ["ray==2.60.0"]
    assert "ray==2.60.0" in project["optional-dependencies"]["dev"]  # make test installs .[dev]
    assert not any("rllib" in d for deps in project["optional-dependencies"].values() for d in deps)
