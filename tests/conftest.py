"""Shared fixtures; helper functions live in `tests/helpers.py`."""

import os

import jax
import pytest

from fit.compile_cache import COMPILE_CACHE_BYTES


def pytest_configure(config):
    """Keep the tests' compiled programs in pytest's cache folder (JAX's persistent
    compilation cache, as `hairfit` keeps its own: `fit.compile_cache.keep_compiles`), where both
    workers, the notebooks' kernels and the next run find them; a fresh checkout starts
    with none. Through the environment, which the workers and kernels inherit; a cache
    directory already set there is used as it is. Only compiles over JAX's default second
    are kept (not every one, as `hairfit` keeps them): writing each of the model tests'
    many small compiles costs more than it saves."""
    if getattr(config, "cache", None) is None:  # pytest's cache plugin turned off
        return
    where = os.environ.setdefault(
        "JAX_COMPILATION_CACHE_DIR", str(config.cache.mkdir("jax-compiles"))
    )
    size = os.environ.setdefault("JAX_COMPILATION_CACHE_MAX_SIZE", str(COMPILE_CACHE_BYTES))
    jax.config.update("jax_compilation_cache_dir", where)
    jax.config.update("jax_compilation_cache_max_size", int(size))


@pytest.fixture
def x64():
    """Run the test body with float64 as JAX's default (gradient checks)."""
    with jax.enable_x64(True):
        yield
