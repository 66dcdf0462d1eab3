"""The command line's shared contract: help, usage errors, one-line input errors."""

import pytest

from fit.cli import main

COMMANDS = ["extract", "fit", "score", "preview", "export", "bench", "demo"]


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_has_help(command, capsys):
    assert main([command, "--help"]) == 0
    assert "Usage: hairfit " + command in capsys.readouterr().out


def test_usage_errors_exit_2_with_a_message(capsys):
    assert main(["export", "--bogus"]) == 2
    assert "No such option: --bogus" in capsys.readouterr().err
    assert main(["export"]) == 2
    assert "Missing argument" in capsys.readouterr().err


def test_bad_xy_is_one_line(capsys, tmp_path):
    frame = tmp_path / "f.png"
    frame.write_bytes(b"not a png")
    assert main(["extract", str(frame), "--seed", "12"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("hairfit: error: ")


def test_unknown_bench_section(capsys):
    assert main(["bench", "everything"]) == 2
    assert "unknown section 'everything'" in capsys.readouterr().err
