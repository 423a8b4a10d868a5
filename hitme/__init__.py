"""Shared primitives of the hitme pipeline.

Each concept has one home here and the stage packages (``grid``, ``annotate``,
``estimate``, ``reports``, ``track``, ``avoid``, ``simulate``) import from it, never
from each other's internals:

- :mod:`hitme.errors`     the base exception every stage's errors derive from;
- :mod:`hitme.cli`        the console-script edge: one error line, exit 2, progress bars;
- :mod:`hitme.fileio`     atomic writes, no-overwrite guards, validated CSV reading;
- :mod:`hitme.schemas`    the column contracts of ``bounces.csv``, ``truth.csv``, ``run.csv``;
- :mod:`hitme.ballistics` the drag-free flight between two bounces (paper eq. 10);
- :mod:`hitme.camera`     camera files, and the one OpenCV <-> paper-frame conversion.
"""

__version__ = "0.1.0"
