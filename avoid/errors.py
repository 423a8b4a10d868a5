"""Errors of the ``avoid`` stage.

Every error the library raises for a user's mistake is an :class:`AvoidError`; the console
entry point (:func:`hitme.cli.run`) prints it as one line and exits 2.
"""

from __future__ import annotations

from hitme.errors import HitmeError


class AvoidError(HitmeError):
    """Base class of the decision stage's errors."""


class StateError(AvoidError):
    """A ball state (position, velocity) is malformed: wrong shape, NaN or infinite."""


class ParameterError(AvoidError):
    """A method parameter is out of its domain (θ outside [0, π/2], R < 0, g <= 0, ...)."""
