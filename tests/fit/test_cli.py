"""The command line's shared contract: help, usage errors, one-line input errors."""

import os
import subprocess
import sys

import pytest

from fit.cli import main

COMMANDS = [
    "extract",
    "segment",
    "fit",
    "score",
    "preview",
    "export",
    "bench",
    "demo",
    "batch",
    "warmup",
]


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
        "from fit.compile_cache import dispatch_inline; dispatch_inline(); import jax; "
        "print(jax.config.read('jax_cpu_enable_async_dispatch'))"
    )
    environ = {k: v for k, v in os.environ.items() if k != "JAX_CPU_ENABLE_ASYNC_DISPATCH"}
    done = subprocess.run(
        [sys.executable, "-c", code], env=environ | env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == asynchronous


KEEPS_COMPILES = """
import sys, jax, jax.numpy as jnp
from fit.compile_cache import keep_compiles
hits = []
jax.monitoring.register_event_listener(
    lambda name, **_: hits.append(name) if name == "/jax/compilation_cache/cache_hits" else None
)
where = keep_compiles(enabled=sys.argv[1] == "on")
jax.jit(lambda x: jnp.sin(x) * 2.0)(jnp.arange(3.0)).block_until_ready()
print(where, len(hits))
"""


def _keeps_compiles(env: dict, enabled: str = "on") -> tuple[str, int]:
    environ = {k: v for k, v in os.environ.items() if not k.startswith("JAX_COMPILATION_CACHE")}
    environ |= {"JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0"} | env  # cache even this
    done = subprocess.run(
        [sys.executable, "-c", KEEPS_COMPILES, enabled], env=environ, capture_output=True,
        text=True,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    where, hits = done.stdout.split()
    return where, int(hits)


def test_the_command_keeps_its_compiles_for_the_next_run(tmp_path):
    cache = tmp_path / "compiles"
    env = {"HAIRFIT_COMPILE_CACHE": str(cache)}
    assert _keeps_compiles(env) == (str(cache), 0)  # compiled, and kept
    assert any(cache.iterdir())
    where, hits = _keeps_compiles(env)
    assert where == str(cache) and hits >= 1  # read back, not compiled again
    assert _keeps_compiles({"HAIRFIT_COMPILE_CACHE": "off"}) == ("None", 0)
    assert _keeps_compiles(env, enabled="off") == ("None", 0)  # `hairfit bench`: cold
    # A directory given to JAX itself stands, for the bench too.
    mine = {"JAX_COMPILATION_CACHE_DIR": str(tmp_path / "mine")} | env
    assert _keeps_compiles(mine, enabled="off") == (str(tmp_path / "mine"), 0)
    where, hits = _keeps_compiles(mine)
    assert where == str(tmp_path / "mine") and hits >= 1


@pytest.mark.parametrize(
    "args,message",
    [
        (["--children", "two"], "--children takes numbers like 1,2,3,4"),
        (["--children", "0"], "--children takes numbers ≥ 1"),
        (["--solver", "adam"], "--solver must be bfgs or lm"),
    ],
)
def test_warmup_refuses_bad_options_before_compiling(args, message, capsys):
    assert main(["warmup", *args]) == 2
    assert message in capsys.readouterr().err
