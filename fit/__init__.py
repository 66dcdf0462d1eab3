"""hairfit's world-facing side: drawn frames, keyframe files, solvers, previews, the CLI.

`fit` imports `model` (the pure JAX forward model); `model` never imports `fit`.
"""

from fit.errors import HairfitError

__all__ = ["HairfitError"]
