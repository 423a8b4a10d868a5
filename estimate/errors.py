"""The errors of the ``estimate`` stage.

Every problem a user can fix is an :class:`EstimateError` (a :class:`hitme.errors.HitmeError`),
which the console edge prints as one line and exit code 2.
"""

from __future__ import annotations

from hitme.errors import EstimationError, HitmeError, InputError


class EstimateError(HitmeError):
    """Base class of the estimate stage's errors."""


class BouncesError(EstimateError, InputError):
    """``bounces.csv`` is unusable: missing columns, NaN, bad times, mixed throws."""


class ImplausibleFlightError(BouncesError):
    """A flight between two bounces is physically implausible (too fast, too high, too long)."""


class SamplesError(EstimateError, InputError):
    """The timestamps to sample at (``--at run.csv``) or the fit points are unusable."""


class DragFitError(EstimateError, EstimationError):
    """The drag coefficient could not be fitted (too few points, no convergence)."""


class SkippedFlightWarning(UserWarning):
    """A bad bounce or flight was skipped because the caller asked for ``skip_bad``."""
