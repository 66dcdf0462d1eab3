"""The command line's shared contract: help, usage errors, one-line input errors."""

import os
import subprocess
import sys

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


@pytest.mark.parametrize(
    ("env", "asynchronous"), [({}, "False"), ({"JAX_CPU_ENABLE_ASYNC_DISPATCH": "1"}, "True")]
)
def test_the_command_runs_jax_inline_unless_told_otherwise(env, asynchronous):
    code = (
        "from fit.cli import dispatch_inline; dispatch_inline(); import jax; "
        "print(jax.config.read('jax_cpu_enable_async_dispatch'))"
    )
    environ = {k: v for k, v in os.environ.items() if k != "JAX_CPU_ENABLE_ASYNC_DISPATCH"}
    done = subprocess.run(
        [sys.executable, "-c", code], env=environ | env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == asynchronous
