"""The annotate stage's errors: one base class, turned into one line and exit 2 at the edge."""

from __future__ import annotations

from hitme.errors import HitmeError


class AnnotateError(HitmeError):
    """Base of every error :mod:`annotate` raises for a problem the user can fix."""


class VideoError(AnnotateError):
    """The video cannot be opened, has no video stream, no frames or broken timestamps."""


class RectificationError(AnnotateError):
    """Too few usable tag corners, unknown tag ids, or a pose that cannot be solved."""


class CameraMovedError(AnnotateError):
    """The tags moved between keyframes by more than the drift tolerance."""


class BallNotFoundError(AnnotateError):
    """No ball, or too few detections to fit a single flight."""
