"""Shared primitives of the hitme pipeline.

Each concept has one home here and the stage packages (``grid``, ``annotate``,
``estimate``, ``reports``, ``track``, ``avoid``, ``simulate``) import from it, never
from each other's internals:

- :mod:`hitme.errors`     the base exception every stage's errors derive from, and the
  errors of the pipeline's files;
- :mod:`hitme.cli`        the console-script edge: one error line, exit 2, progress bars, the
  conventions of every command (-h, --version, -q, -v, renamed options);
- :mod:`hitme.fileio`     atomic writes, no-overwrite guards, validated CSV reading;
- :mod:`hitme.schemas`    the column contracts of ``bounces.csv``, ``truth.csv``, ``run.csv``,
  and the JSON Schemas of ``grid.json`` and every ``--json`` output;
- :mod:`hitme.tables`     the one reader and writer of those three files, validating once;
- :mod:`hitme.ballistics` the drag-free flight between two bounces (paper eq. 10) and the
  velocity-error bound (eq. 12, and its strict variant);
- :mod:`hitme.drag`       the one drag model: first-order quadratic drag on a flight;
- :mod:`hitme.camera`     the camera model, the one OpenCV <-> paper-frame conversion, and
  the image of a sphere (its outline, centre, radius and their Jacobian);
- :mod:`hitme.camerafile` camera files: hitme's, OpenCV's calibration samples', ROS
  ``camera_info`` and Kalibr camchains, read and checked; hitme's written;
- :mod:`hitme.video`      decoding each frame once with its real timestamp (one ``Frame``),
  writing H.264 with exact timestamps, frame-timing reports;
- :mod:`hitme.tags`       the one AprilTag detector, corners in the ``grid.json`` order;
- :mod:`hitme.tag_refinement` the detected corners refined on the tag's border edges;
- :mod:`hitme.gridfile`   ``grid.json``: the floor grid and its tags, read, checked, written;
- :mod:`hitme.gridlayout` tags laid out on a grid (what ``grid render`` prints).
"""

__version__ = "0.1.0"
