"""`scannav train`: run folder contents, --resume, SIGTERM checkpoint-and-exit, --help, bad input."""

import signal
import subprocess
import sys
import time

import pytest

from scannav import runs
from scannav.cli import main

ARGS = ["--course", "tiny", "--obs", "depth", "--envs", "2", "--horizon", "32", "--threads", "1", "--no-progress"]


def test_train_writes_run_folder_and_resumes(tmp_path, capsys):
    rd = str(tmp_path)
    assert main(["train", *ARGS, "--total-steps", "128", "--name", "r", "--runs-dir", rd]) == 0
    run = tmp_path / "r"
    assert (run / "config.json").is_file() and (run / "episodes.csv").is_file()
    assert any((run / "tb").iterdir())
    cfg = runs.read_run_config(run)
    assert cfg["course"] == "tiny" and cfg["env"]["obs_mode"] == "depth" and cfg["train"]["seed"] == 0
    first = runs.latest_checkpoint(run)
    assert runs.load_checkpoint(first)["counters"]["global_step"] == 128
    # A second fresh run into the same folder is refused; --resume continues it.
    assert main(["train", *ARGS, "--total-steps", "128", "--name", "r", "--runs-dir", rd]) == 2
    assert "already exists" in capsys.readouterr().err
    assert main(["train", "--resume", "--total-steps", "256", "--name", "r", "--runs-dir", rd, "--no-progress"]) == 0
    assert runs.load_checkpoint(runs.latest_checkpoint(run))["counters"]["global_step"] == 256
    assert runs.load_checkpoint(runs.latest_checkpoint(run))["train_config"]["torch_threads"] == 1  # the run's own
    # --threads on --resume overrides the run's thread count (e.g. when a run sharing the cores stopped).
    assert main(["train", "--resume", "--total-steps", "320", "--threads", "2", "--name", "r", "--runs-dir", rd,
                 "--no-progress"]) == 0
    data = runs.load_checkpoint(runs.latest_checkpoint(run))
    assert data["counters"]["global_step"] == 320 and data["train_config"]["torch_threads"] == 2
    assert runs.read_run_config(run)["train"]["torch_threads"] == 2


def test_resume_without_checkpoint_is_a_clear_error(tmp_path, capsys):
    assert main(["train", *ARGS, "--resume", "--name", "nothing", "--runs-dir", str(tmp_path)]) == 2
    assert "no checkpoint" in capsys.readouterr().err


def test_sigterm_saves_a_checkpoint_and_exits_cleanly(tmp_path):
    cmd = [sys.executable, "-m", "scannav", "train", *ARGS, "--total-steps", "1000000", "--checkpoint-every", "1",
           "--name", "s", "--runs-dir", str(tmp_path)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    ckdir = tmp_path / "s" / "checkpoints"
    deadline = time.time() + 300
    while time.time() < deadline and not (ckdir.is_dir() and any(ckdir.glob("*.pt"))):
        if proc.poll() is not None:
            pytest.fail(f"train exited early: {proc.stdout.read()}")
        time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, out
    assert "interrupted" in out
    data = runs.load_checkpoint(runs.latest_checkpoint(tmp_path / "s"))
    assert 0 < data["counters"]["global_step"] < 1_000_000
    assert not list(ckdir.glob("*.tmp*"))


def test_help_documents_every_option(capsys):
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = capsys.readouterr().out
    for opt in ("--course", "--obs", "--total-steps", "--envs", "--seed", "--resume", "--start", "--rollout",
                "--horizon", "--epochs", "--lr", "--clip", "--kl-target", "--ent-coef", "--vf-coef", "--checkpoint-every"):
        assert opt in text
