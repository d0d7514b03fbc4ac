"""The ``scannav`` command registry (:data:`scannav.cli.COMMANDS`): every command module is listed, the
sub-commands keep their ``--help`` order, and every one of them answers ``--help``."""

from __future__ import annotations

from pathlib import Path

import pytest

import scannav.cli as cli

SUBCOMMANDS = ["demo", "export-mjcf", "courses", "train", "watch", "eval", "plot", "play", "export", "validate", "ship", "ablate", "report",
               "ros"]
"""``scannav --help``'s sub-commands, in order."""


def test_every_command_module_is_registered():
    here = Path(cli.__file__).parent
    modules = sorted(p.stem for p in here.glob("*.py") if not p.stem.startswith("_"))
    assert sorted(cli.COMMANDS) == modules
    assert len(cli.registrars()) == len(cli.COMMANDS)


def test_subcommands_in_help_order():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert list(sub.choices) == SUBCOMMANDS


@pytest.mark.parametrize("command", SUBCOMMANDS)
def test_every_subcommand_has_help(command, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main([command, "--help"])
    assert e.value.code == 0
    assert capsys.readouterr().out.startswith(f"usage: scannav {command}")


def test_a_missing_optional_command_module_is_skipped(monkeypatch):
    monkeypatch.setattr(cli, "COMMANDS", ("demo", "not_there", "mjcf"))
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert list(sub.choices) == ["demo", "export-mjcf"]
