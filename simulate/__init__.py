"""Synthetic experiments with exact ground truth: overhead and webcam footage of bounced balls.

``simulate experiment -o DIR`` (:func:`simulate.experiment.run_experiment`); file formats in
``docs/simulate.md``.
"""

__version__ = "0.1.0"
