"""Layer 4, the outputs: dataset, Rerun recording, figures and report text (no YAML, no run layout)."""
