"""runs.EpisodeLog.truncate_after: the resume-time clean-up of episodes.csv, checked on hand-written files."""

from __future__ import annotations

import os

from scannav import runs

TERMS = ("collision", "area")


def _write(path, text: str) -> None:
    path.write_text(text)


def _header() -> str:
    return ",".join(runs.episode_columns(TERMS)) + "\n"


def _row(step: int, ret: float = 1.5) -> str:
    return f"{step},0,{ret!r},10,-1.0,1.0,0,1,0,CSS\n"


def test_rows_after_the_step_and_a_torn_last_line_are_dropped(tmp_path):
    p = tmp_path / "episodes.csv"
    log = runs.EpisodeLog(p, TERMS)
    _write(p, _header() + _row(10) + _row(20) + _row(30) + "12")  # "12" is the start of a torn row
    assert log.truncate_after(20) == 2
    assert p.read_text() == _header() + _row(10) + _row(20)
    assert not [f for f in os.listdir(tmp_path) if f != "episodes.csv"]  # no temp file left


def test_rows_of_the_wrong_width_are_dropped(tmp_path):
    p = tmp_path / "episodes.csv"
    log = runs.EpisodeLog(p, TERMS)
    _write(p, _header() + _row(10) + "15,0,1.0\n" + _row(20))
    assert log.truncate_after(100) == 2
    assert p.read_text() == _header() + _row(10) + _row(20)


def test_a_file_that_needs_no_change_is_not_rewritten(tmp_path):
    p = tmp_path / "episodes.csv"
    log = runs.EpisodeLog(p, TERMS)
    _write(p, _header() + "".join(_row(s) for s in range(0, 50_000, 10)))
    ino = os.stat(p).st_ino
    assert log.truncate_after(10**9) == 5000
    assert os.stat(p).st_ino == ino  # not replaced
    assert not [f for f in os.listdir(tmp_path) if f != "episodes.csv"]
    assert log.truncate_after(24_995) == 2500
    assert os.stat(p).st_ino != ino
    assert p.read_text() == _header() + "".join(_row(s) for s in range(0, 25_000, 10))
