"""Errors of the ``grid`` stage: every one is a :class:`hitme.errors.HitmeError`, so the console
entry point prints it as one line and exits 2."""

from __future__ import annotations

from hitme.errors import HitmeError


class GridError(HitmeError):
    """Base of the grid stage's errors."""


class LayoutError(GridError):
    """The requested grid or page layout cannot be made (tags too large, page too small)."""
