"""Keyframes → pictures: the moderngl toon renderer, meshes over time, previews (`docs/architecture.md`)."""
