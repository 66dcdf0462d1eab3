"""Drawn frame → target: decoding, ink and regions, one lock, the fitter's target (`docs/architecture.md`)."""
