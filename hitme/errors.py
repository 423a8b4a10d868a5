"""The project's base exception.

Library code raises a subclass of :class:`HitmeError` (each stage defines its own, e.g.
``grid.errors.GridError``); the console entry point (:func:`hitme.cli.run`) turns it into
one line on stderr and exit code 2. Any other exception is a bug and keeps its traceback.
The errors of the pipeline's files (:class:`TableError` and its subclasses) live here too,
beside :mod:`hitme.tables` that raises them, and the stages re-use or subclass them.
"""

from __future__ import annotations


class HitmeError(Exception):
    """A problem the user can fix: bad input, bad arguments, an estimation that failed.

    Parameters
    ----------
    message : str
        What is wrong, in one line.
    source : str, optional
        The file or argument the problem is in; printed first.
    """

    def __init__(self, message: str, source: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.source = source

    def __str__(self) -> str:
        return f"{self.source}: {self.message}" if self.source else self.message


class InputError(HitmeError):
    """A file or value given by the user is unreadable or inconsistent."""


class CalibrationError(InputError):
    """A camera calibration that cannot be computed or would not be trustworthy (too few views,
    all views nearly parallel: :mod:`hitme.calibration`)."""


class EstimationError(HitmeError):
    """A fit or solve could not produce a result (too few points, degenerate geometry)."""


class OverwriteError(HitmeError):
    """An output file exists and the user did not ask to replace it."""


class OutputError(HitmeError):
    """An output cannot be written: it is an input or another output of the command, or
    the file system refused it (no permission, read-only, full, file too large)."""


class VideoError(InputError):
    """A video cannot be opened or decoded, has no video stream or broken timestamps.

    The one class for it in every stage (:mod:`hitme.video` raises it; ``annotate`` and
    ``track`` raise and catch it too).
    """


class TableError(InputError):
    """One of the pipeline's tables (``bounces.csv``, ``truth.csv``, ``run.csv``) is unusable.

    Raised by :mod:`hitme.tables`, the one place that reads them; the message names the file.
    """


class BouncesFileError(TableError):
    """``bounces.csv`` is unusable: missing columns, NaN, bad numbers, an unknown source."""


class TruthFileError(TableError):
    """``truth.csv`` is unusable: missing columns, NaN, overlapping flights, repeated times."""


class RunFileError(TableError):
    """A tracker's ``run.csv`` is unusable: missing columns, NaN, bad time, wrong units."""


class SkippedRowWarning(UserWarning):
    """A bad table row was skipped because the caller asked for ``skip_bad``."""
