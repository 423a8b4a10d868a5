r"""The drag-free flight of a ball between two bounces (paper §3.1, eq. 10).

With the ball leaving :math:`\vec x_0` at :math:`t = 0` and reaching :math:`\vec x_1` at
:math:`t = \tau` under gravity :math:`-g\,\vec e_z`,

.. math::

    \vec v_0 = \frac{\vec x_1 - \vec x_0}{\tau} + \frac{g\tau}{2}\vec e_z, \qquad
    \vec v(t) = -g\left(t - \frac{\tau}{2}\right)\vec e_z + \frac{\vec x_1 - \vec x_0}{\tau}
    \quad (10), \qquad
    \vec x(t) = \vec x_0 + t\,\vec v_0 - \frac{g t^2}{2}\vec e_z .

Points are arrays of shape ``(..., 3)`` in frame G (metres); times in seconds. All
functions broadcast over leading axes.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

G_STANDARD = 9.81
"""The paper's gravity, m/s^2 (§3.3 uses g = 9.81)."""

DEFAULT_BALL_DIAMETER_M = 0.17
"""The ball's diameter D when none is given, m: the paper's experiment ball (§4.1).

Every command that needs D defaults to this one value, so that the centre of the ball sits
D/2 above the floor at a bounce unless a user says otherwise.
"""

E_Z = np.array([0.0, 0.0, 1.0])
"""The unit vector up (frame G's z axis); the one definition every package uses."""


def _points(x: ArrayLike, name: str) -> NDArray[np.float64]:
    a = np.asarray(x, dtype=np.float64)
    if a.shape[-1:] != (3,):
        raise ValueError(f"{name} must have shape (..., 3), got {a.shape}")
    return a


def launch_velocity(x0: ArrayLike, x1: ArrayLike, tau: ArrayLike, g: float = G_STANDARD):
    r"""Initial velocity of the flight from ``x0`` to ``x1`` in time ``tau`` (§3.1).

    :math:`\vec v_0 = (\vec x_1 - \vec x_0)/\tau + g\tau/2\,\vec e_z`.

    Parameters
    ----------
    x0, x1 : array_like, shape (..., 3)
        Start and end points, metres.
    tau : array_like, shape (...)
        Flight time, seconds (> 0).
    g : float
        Gravity, m/s^2.

    Returns
    -------
    ndarray, shape (..., 3)

    Examples
    --------
    >>> launch_velocity([0, 0, 0], [2, 0, 0], 1.0).round(3).tolist()
    [2.0, 0.0, 4.905]
    """
    x0, x1 = _points(x0, "x0"), _points(x1, "x1")
    tau = np.asarray(tau, dtype=np.float64)[..., None]
    return (x1 - x0) / tau + 0.5 * g * tau * E_Z


def flight_velocity(x0: ArrayLike, x1: ArrayLike, tau: ArrayLike, t: ArrayLike, g: float = G_STANDARD):
    r"""Velocity at time ``t`` after the first bounce, eq. 10.

    :math:`\vec v(t) = -g(t - \tau/2)\,\vec e_z + (\vec x_1 - \vec x_0)/\tau`.

    Examples
    --------
    >>> flight_velocity([0, 0, 0], [2, 0, 0], 1.0, 0.5).tolist()
    [2.0, 0.0, 0.0]
    """
    x0, x1 = _points(x0, "x0"), _points(x1, "x1")
    tau = np.asarray(tau, dtype=np.float64)[..., None]
    t = np.asarray(t, dtype=np.float64)[..., None]
    return (x1 - x0) / tau - g * (t - 0.5 * tau) * E_Z


def flight_position(x0: ArrayLike, x1: ArrayLike, tau: ArrayLike, t: ArrayLike, g: float = G_STANDARD):
    r"""Position at time ``t`` after the first bounce: :math:`\vec x_0 + t\vec v_0 - g t^2/2\,\vec e_z`.

    Examples
    --------
    >>> flight_position([0, 0, 0], [2, 0, 0], 1.0, 1.0).round(12).tolist()
    [2.0, 0.0, 0.0]
    >>> float(flight_position([0, 0, 0], [2, 0, 0], 1.0, 0.5)[2])  # apex g tau^2 / 8
    1.22625
    """
    x0 = _points(x0, "x0")
    v0 = launch_velocity(x0, x1, tau, g)
    t = np.asarray(t, dtype=np.float64)[..., None]
    return x0 + t * v0 - 0.5 * g * t**2 * E_Z


def propagate(x: ArrayLike, v: ArrayLike, dt: ArrayLike, g: float = G_STANDARD
              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    r"""The drag-free state ``dt`` after the state ``(x, v)`` (eq. 10's parabola through it).

    :math:`\vec x + \Delta t\,\vec v - g\Delta t^2/2\,\vec e_z` and
    :math:`\vec v - g\Delta t\,\vec e_z`: every state of a drag-free flight lies on one
    parabola, so propagating from any of them gives the same flight.

    Parameters
    ----------
    x, v : array_like, shape (..., 3)
        Position (m) and velocity (m/s).
    dt : array_like, shape (..., 1) or broadcastable
        Elapsed time, s (negative: backwards).

    Returns
    -------
    position, velocity : ndarray, shape (..., 3)

    Examples
    --------
    >>> p, v = propagate([0, 0, 0], [2, 0, 4.905], 1.0)
    >>> p.round(12).tolist(), v.tolist()
    ([2.0, 0.0, 0.0], [2.0, 0.0, -4.905])
    """
    x, v = _points(x, "x"), _points(v, "v")
    dt = np.asarray(dt, dtype=np.float64)
    return x + dt * v - 0.5 * g * dt**2 * E_Z, v - g * dt * E_Z


def horizontal_chord(x0: ArrayLike, x1: ArrayLike) -> NDArray[np.float64]:
    r"""The horizontal chord :math:`\|(\vec x_1 - \vec x_0)_{xy}\|` of a flight, m (eq. 12's
    :math:`\|\vec x_1 - \vec x_0\|` for bounces on the floor).

    Examples
    --------
    >>> float(horizontal_chord([0, 0, 0.1], [3, 4, 0.2]))
    5.0
    """
    x0, x1 = _points(x0, "x0"), _points(x1, "x1")
    return np.linalg.norm((x1 - x0)[..., :2], axis=-1)


def velocity_error_bound(
    chord_m: ArrayLike,
    tau: ArrayLike,
    dx: ArrayLike,
    dtau: ArrayLike,
    g: float = G_STANDARD,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    r"""The three terms of the paper's velocity-error bound, eq. 12 (eq. 13 on a grid).

    .. math::

        \|\Delta\vec v\| \le \underbrace{\frac{2}{\tau}\Delta x}_{\epsilon_{position}}
        + \underbrace{\frac{g}{2}\Delta\tau}_{\epsilon_{vertical}}
        + \underbrace{\frac{\|\vec x_1 - \vec x_0\|}{\tau^2}\Delta\tau}_{\epsilon_{horizontal}}

    The position term is eq. 12's ``2 dx / tau``; its true worst case for the norm is
    ``2 sqrt(2) dx / tau`` (``docs/paper-errata.md``, erratum 3), which
    :func:`velocity_error_bound_strict` uses. On a grid of side L the chord is at most the
    diagonal :math:`\sqrt2 L` (eq. 13).

    Parameters
    ----------
    chord_m : array_like, shape (...)
        :math:`\|\vec x_1 - \vec x_0\|` (:func:`horizontal_chord`), m.
    tau, dx, dtau : array_like, shape (...)
        Flight time, position error and timing error (s, m, s).
    g : float
        Gravity, m/s^2.

    Returns
    -------
    eps_position, eps_vertical, eps_horizontal : ndarray, shape (...)
        m/s each; the bound is their sum.

    References
    ----------
    .. [1] Hit Me If You Can, §3.2, eqs. 11-13.

    Examples
    --------
    >>> chord = horizontal_chord([0, 0, 0], [4, 4, 0])
    >>> [round(float(e), 4) for e in velocity_error_bound(chord, 1, 0.1, 1 / 30)]
    [0.2, 0.1635, 0.1886]
    """
    chord = np.asarray(chord_m, dtype=np.float64)
    tau = np.asarray(tau, dtype=np.float64)
    dx = np.asarray(dx, dtype=np.float64)
    dtau = np.asarray(dtau, dtype=np.float64)
    eps_position = 2.0 * dx / tau
    eps_vertical = 0.5 * g * dtau * np.ones_like(tau)
    eps_horizontal = chord * dtau / tau**2
    return eps_position, eps_vertical, eps_horizontal


def velocity_error_bound_strict(
    chord_m: ArrayLike,
    tau: ArrayLike,
    dx: ArrayLike,
    dtau: ArrayLike,
    g: float = G_STANDARD,
) -> NDArray[np.float64]:
    r"""A bound that truly dominates every velocity error in the perturbation box (erratum 3).

    With :math:`|\delta x_i| \le \Delta x` per component and bounce and
    :math:`|\delta\tau| \le \Delta\tau`, eq. 10 gives exactly
    :math:`\Delta\vec v = \vec c\,(1/\tau' - 1/\tau) + (\delta\vec x_1 - \delta\vec x_0)/\tau'
    + g\,\delta\tau/2\,\vec e_z` with :math:`\tau' = \tau + \delta\tau`, so by the triangle
    inequality

    .. math::

        \|\Delta\vec v\| \le \frac{2\sqrt2\,\Delta x}{\tau - \Delta\tau} + \frac{g\Delta\tau}{2}
        + \frac{\|\vec c\|\,\Delta\tau}{\tau(\tau - \Delta\tau)}:

    eq. 12 with the norm of eq. 11's position vector and the exact rather than first-order
    change of :math:`1/\tau`. Infinite where :math:`\Delta\tau \ge \tau`.

    Parameters
    ----------
    chord_m, tau, dx, dtau, g
        As in :func:`velocity_error_bound`.

    Returns
    -------
    ndarray, shape (...)
        m/s.

    References
    ----------
    .. [1] Hit Me If You Can, §3.2, eqs. 10-12; ``docs/paper-errata.md``, erratum 3.

    Examples
    --------
    >>> round(float(velocity_error_bound_strict(4 * 2**0.5, 1.0, 0.1, 1 / 30)), 4)
    0.6512
    """
    chord = np.asarray(chord_m, dtype=np.float64)
    tau = np.asarray(tau, dtype=np.float64)
    dx = np.asarray(dx, dtype=np.float64)
    dtau = np.asarray(dtau, dtype=np.float64)
    short = tau - dtau
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = (2.0 * np.sqrt(2.0) * dx / short + 0.5 * g * dtau
                 + chord * dtau / (tau * short))
    return np.where(dtau >= tau, np.inf, bound)
