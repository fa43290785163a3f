"""Layer 5, experiments: spec, loader, build, metrics, one module per kind, run directory, runner, batch."""
