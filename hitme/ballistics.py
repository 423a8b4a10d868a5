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

E_Z = np.array([0.0, 0.0, 1.0])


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


def velocity_error_bound(
    x0: ArrayLike,
    x1: ArrayLike,
    tau: ArrayLike,
    dx: ArrayLike,
    dtau: ArrayLike,
    g: float = G_STANDARD,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    r"""The three terms of the paper's velocity-error bound, eq. 12.

    .. math::

        \|\Delta\vec v\| \le \underbrace{\frac{2}{\tau}\Delta x}_{\epsilon_{position}}
        + \underbrace{\frac{g}{2}\Delta\tau}_{\epsilon_{vertical}}
        + \underbrace{\frac{\|\vec x_1 - \vec x_0\|}{\tau^2}\Delta\tau}_{\epsilon_{horizontal}}

    The position term is eq. 12's ``2 dx / tau``; its true worst case for the norm is
    ``2 sqrt(2) dx / tau`` (``docs/paper-errata.md``, erratum 3).

    Returns
    -------
    eps_position, eps_vertical, eps_horizontal : ndarray, shape (...)
        m/s each; the bound is their sum.

    Examples
    --------
    >>> [round(float(e), 4) for e in velocity_error_bound([0, 0, 0], [4, 4, 0], 1, 0.1, 1 / 30)]
    [0.2, 0.1635, 0.1886]
    """
    x0, x1 = _points(x0, "x0"), _points(x1, "x1")
    tau = np.asarray(tau, dtype=np.float64)
    dx = np.asarray(dx, dtype=np.float64)
    dtau = np.asarray(dtau, dtype=np.float64)
    chord = np.linalg.norm((x1 - x0)[..., :2], axis=-1)
    eps_position = 2.0 * dx / tau
    eps_vertical = 0.5 * g * dtau * np.ones_like(tau)
    eps_horizontal = chord * dtau / tau**2
    return eps_position, eps_vertical, eps_horizontal
