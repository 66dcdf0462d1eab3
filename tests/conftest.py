"""Shared fixtures; helper functions live in `tests/helpers.py`."""

import jax
import pytest


@pytest.fixture
def x64():
    """Run the test body with float64 as JAX's default (gradient checks)."""
    with jax.enable_x64(True):
        yield
