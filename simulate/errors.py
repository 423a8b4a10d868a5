"""The simulator's errors: one base class, raised to the console edge as one line."""

from __future__ import annotations

from hitme.errors import HitmeError


class SimulateError(HitmeError):
    """Base of every error the simulator raises for a problem the user can fix."""


class ConfigError(SimulateError):
    """A scene configuration value is invalid (negative diameter, unknown key, bad type)."""


class SceneError(SimulateError):
    """A valid-looking configuration describes an impossible scene.

    Examples: a camera that cannot see the grid, a throw that never lands, a bounce
    outside the grid.
    """
