"""How `hairfit` runs JAX: inline dispatch, and compiles kept on disk between runs.

Every command sets both up before JAX starts (`fit.cli.main`); a batch's worker processes
and the tests set up the same (`fit.batch`, `tests/conftest.py`).
"""

from __future__ import annotations

import os


def dispatch_inline() -> None:
    """Run JAX computations on the calling thread, unless `JAX_CPU_ENABLE_ASYNC_DISPATCH` is set.

    With JAX's default asynchronous dispatch on CPU each call is handed to a worker thread,
    which costs more than a mesh's few microseconds of kernels (`hairfit bench model`); a
    fit, whose solves run for seconds inside one call, is no slower. Acts only before JAX
    starts its CPU backend, so `main` calls it first.
    """
    if "JAX_CPU_ENABLE_ASYNC_DISPATCH" not in os.environ:
        import jax

        jax.config.update("jax_cpu_enable_async_dispatch", False)


COMPILE_CACHE_ENV = "HAIRFIT_COMPILE_CACHE"
COMPILE_CACHE_BYTES = 1 << 30
"""The most the compile cache keeps, least recently used out first."""


def keep_compiles(enabled: bool = True) -> str | None:
    """Keep compiled programs on disk between runs (JAX's persistent compilation cache).

    A fit compiles one solve per topology, stage size and capacity; with the cache a later
    `hairfit` run that needs the same solves reads them back instead of compiling. In
    `platformdirs.user_cache_dir("hairfit")` by default; `HAIRFIT_COMPILE_CACHE` names
    another directory, or `off` for none. A directory JAX was already given
    (`JAX_COMPILATION_CACHE_DIR`) is left as it is; `enabled=False` sets none up (the
    bench's compiles are cold). Acts only before JAX compiles anything, so it runs before
    every command. Returns the directory in use, or None.
    """
    import jax

    if jax.config.jax_compilation_cache_dir:
        return jax.config.jax_compilation_cache_dir
    if not enabled:
        return None
    where = os.environ.get(COMPILE_CACHE_ENV, "").strip()
    if where.lower() == "off":
        return None
    if not where:
        import platformdirs

        where = os.path.join(platformdirs.user_cache_dir("hairfit"), "jax")
    jax.config.update("jax_compilation_cache_dir", where)
    # A size limit makes JAX lock the cache's files: two runs at once can share it.
    jax.config.update("jax_compilation_cache_max_size", COMPILE_CACHE_BYTES)
    # Every compile, not only those over JAX's default second: a fit's ~150 small ones
    # (meshes, pair counts, the reported IoU's silhouette) add up (docs/experiments.md).
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    return where
