"""Optional dependencies (`pyproject.toml` extras): import one, or say which extra brings it."""

from __future__ import annotations

import importlib
from types import ModuleType

from fit.errors import HairfitError


def require(module: str, extra: str, job: str) -> ModuleType:
    """`module`, imported; or a `HairfitError` naming the extra `job` needs."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise HairfitError(
            f"{job} needs the [{extra}] extra: pip install 'hairfit[{extra}]' "
            f"(from a checkout: pip install -e '.[{extra}]')"
        ) from None
