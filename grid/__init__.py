"""Experiment-grid design, evaluation, validation and rendering (paper §3.2-3.3)."""
