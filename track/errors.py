"""The errors of the ``track`` stage.

Every problem a user can fix is a :class:`TrackError`; the console script prints it as one
line and exits 2 (:func:`hitme.cli.run`). A video that cannot be read is
:class:`hitme.errors.VideoError`, the one class every stage raises for it.
"""

from __future__ import annotations

from hitme import errors as hitme_errors
from hitme.errors import HitmeError


class TrackError(HitmeError):
    """Base of every error the tracker raises for bad input or a failed estimation."""


class HistogramFileError(TrackError):
    """A histogram file is missing, unreadable, or holds arrays of the wrong shape."""


class NoBallError(TrackError):
    """No ball was detected in any of the frames searched."""

    def __init__(self, frames_searched: int, source: str | None = None) -> None:
        super().__init__(
            f"no ball detected in any of the {frames_searched} frames searched "
            "(check the histogram, the threshold, or pass --allow-empty)",
            source,
        )
        self.frames_searched = frames_searched


class CalibrationError(TrackError, hitme_errors.CalibrationError):
    """A calibration or curve fit could not be computed (too few points, no pattern found)."""
