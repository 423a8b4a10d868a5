"""The errors of the ``report`` stage.

Every problem a user can fix is a :class:`ReportError` (a :class:`hitme.errors.HitmeError`),
which the console edge prints as one line and exit code 2.
"""

from __future__ import annotations

from hitme.errors import HitmeError


class ReportError(HitmeError):
    """Base class of the report stage's errors."""


class RunFileError(ReportError):
    """A tracker's ``run.csv`` is unusable: missing columns, NaN, bad time, wrong units."""


class TruthError(ReportError):
    """The truth (``truth.csv`` or ``bounces.csv``) is unusable."""


class AssociationError(ReportError):
    """A run and the truth cannot be matched: no overlap in time, offset not found."""
