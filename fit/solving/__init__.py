"""Target → keyframes: first guess, loss, Optimistix stages, one frame, sequences (`docs/architecture.md`)."""
