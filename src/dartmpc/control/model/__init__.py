"""The controller model: the error-state dynamics and their parameters, the compiled
per-cycle kernels, the discrete LQR."""
