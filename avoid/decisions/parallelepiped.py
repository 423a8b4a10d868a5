r"""The parallelepipedic robot method (paper §2.2).

The robot is modelled as the box :math:`|x| \le R_x,\ |y| \le R_y,\ |z| \le R_z` (its six
planes :math:`x = \pm R_x`, :math:`y = \pm R_y`, :math:`z = \pm R_z`); only crossings at
:math:`t > 0` count. From "first position values" :math:`x', y', z'` each axis gets the weight

.. math::

    w(x) = -\frac{\operatorname{sign}(x)}{1 + x^2}, \qquad
    \vec d = \frac{[w(x'), w(y'), w(z')]^T}{\|[w(x'), w(y'), w(z')]^T\|} .

The paper does not say which values :math:`x', y', z'` are ("for each dimension we get four
position values that we sort according to the time they are going to be reached … we get the
first ones", erratum 6). Three readings are implemented (:data:`READINGS`); ``avoid compare
--reading`` runs each, and ``docs/avoid.md`` reports their Tables 1–3:

``"cross-planes"`` (the default)
    For each axis, the *four* planes of the two other axes: :math:`x'` is the ball's x when it
    first crosses one of :math:`y = \pm R_y`, :math:`z = \pm R_z`; likewise :math:`y'` (x and
    z planes) and :math:`z'` (x and y planes). Four position values per dimension, sorted by
    time, the first kept: the text's count (z planes can be crossed twice; all crossings count).
    The weight is largest when the ball crosses the robot's faces near its centre line.
``"first-contact"``
    :math:`(x', y', z') = \vec p(t^*)`, the ball's position when it first crosses any of the
    six planes.
``"own-planes"``
    :math:`x'` is the plane :math:`\pm R_x` the ball first crosses among its own axis' two
    planes (so only its sign matters); undefined for R = 0, where every :math:`x' = 0`.

A dimension whose planes are never crossed has :math:`x' = \pm\infty` and weight 0. When all
three weights vanish (no crossing at all, or :math:`x' = y' = z' = 0`) the method has no
direction: :math:`\vec d = \vec 0` (documented, not an error).
"""

from __future__ import annotations

from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from avoid.decisions.vectors import unit_rows
from avoid.errors import ParameterError
from avoid.trajectories import as_states, check_gravity, position_at
from hitme.ballistics import G_STANDARD


class Reading(StrEnum):
    """The three readings of §2.2's "first position values" (erratum 6; module docstring)."""

    CROSS_PLANES = "cross-planes"
    FIRST_CONTACT = "first-contact"
    OWN_PLANES = "own-planes"


READINGS: tuple[str, ...] = tuple(r.value for r in Reading)


def weight(x: ArrayLike) -> NDArray:
    """The paper's weight :math:`w(x) = -\\operatorname{sign}(x)/(1 + x^2)`; ``w(±inf) = 0``.

    Examples
    --------
    >>> weight([0.0, 1.0, -2.0, np.inf]).tolist()
    [-0.0, -0.5, 0.2, -0.0]
    """
    x = np.asarray(x, dtype=np.float64)
    with np.errstate(over="ignore"):
        return -np.sign(x) / (1.0 + x * x)


def _half_sizes(half_size_m: ArrayLike) -> NDArray:
    R = np.asarray(half_size_m, dtype=np.float64)
    if R.ndim == 0:
        R = np.full(3, float(R))
    if R.shape != (3,) or not (np.isfinite(R).all() and (R >= 0).all()):
        raise ParameterError(f"R must be one number or (R_x, R_y, R_z), finite and >= 0, got {R}")
    return R


def plane_crossings(
    p0: NDArray, v0: NDArray, R: NDArray, g: float
) -> list[tuple[NDArray, NDArray]]:
    r"""Times at which each trajectory crosses the planes of each axis, t > 0.

    x and y are linear in t (one crossing per plane); z is quadratic (up to two per plane,
    roots of :math:`z_0 + v_{0z} t - g t^2/2 = \pm R_z`).

    Parameters
    ----------
    p0, v0 : ndarray, shape (N, 3)
    R : ndarray, shape (3,)
    g : float

    Returns
    -------
    list of three (times, planes)
        For axis k: ``times`` (N, m) with NaN where there is no crossing at t > 0 (m = 2 for
        x, y and 4 for z) and ``planes`` (m,) the coordinate of each column's plane.
    """
    out = []
    for k in (0, 1):
        planes = np.array([R[k], -R[k]])
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            t = (planes[None, :] - p0[:, k : k + 1]) / v0[:, k : k + 1]
        out.append((np.where((t > 0) & np.isfinite(t), t, np.nan), planes))
    planes = np.array([R[2], R[2], -R[2], -R[2]])
    vz = v0[:, 2:3]
    h = p0[:, 2:3] - np.array([R[2], -R[2]])[None, :]  # z0 - plane, shape (N, 2)
    disc = vz * vz + 2.0 * g * h
    sq = np.sqrt(np.maximum(disc, 0.0))
    # Roots of (g/2) t^2 - vz t - h = 0 without cancellation: q = vz + sign(vz) sq.
    q = vz + np.where(vz >= 0, 1.0, -1.0) * sq
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        t1 = q / g
        t2 = np.where(q != 0, -2.0 * h / q, 0.0)
    t = np.stack([t1, t2], axis=2).reshape(len(p0), 4)  # columns +R, +R, -R, -R
    ok = (np.repeat(disc, 2, axis=1) >= 0) & (t > 0) & np.isfinite(t)
    out.append((np.where(ok, t, np.nan), planes))
    return out


def _first(times: NDArray) -> tuple[NDArray, NDArray]:
    """Earliest non-NaN time per row (inf where none) and its column index."""
    filled = np.where(np.isnan(times), np.inf, times)
    col = np.argmin(filled, axis=1)
    return filled[np.arange(len(times)), col], col


def _first_plane(
    times: NDArray, planes: NDArray, axes: NDArray, p0: NDArray
) -> tuple[NDArray, NDArray]:
    """Like :func:`_first`, but planes crossed at the same rounded time (a tiny R) are
    resolved in favour of the plane on the ball's side, which it physically reaches first."""
    t, col = _first(times)
    near = np.sign(p0[:, axes]) * np.sign(planes)[None, :] > 0
    tied = (np.where(np.isnan(times), np.inf, times) == t[:, None]) & near
    return t, np.where(tied.any(axis=1), np.argmax(tied, axis=1), col)


def first_position_values(
    position_m: ArrayLike,
    velocity_mps: ArrayLike,
    half_size_m: ArrayLike = 0.2,
    g: float = G_STANDARD,
    reading: Reading | str = Reading.CROSS_PLANES,
) -> NDArray:
    """The "first position values" :math:`(x', y', z')` of §2.2 under a reading.

    Parameters
    ----------
    position_m, velocity_mps : array_like, shape (N, 3) or (3,)
        Ball states in frame P (robot at the origin).
    half_size_m : float or array_like, shape (3,)
        :math:`R` or :math:`(R_x, R_y, R_z)`, metres (>= 0).
    g : float
    reading : Reading or its value
        See the module docstring.

    Returns
    -------
    ndarray, shape (N, 3)
        ``±inf`` for a dimension whose planes are never crossed (weight 0).

    Examples
    --------
    A ball thrown along -y from (0.5, 2, 0.5) at 4 m/s and the R = 0.2 box: it first crosses
    z = 0.2 at t = 0.247 s (x' = 0.5, y' = 2 - 4 x 0.247) and y = 0.2 at t = 0.45 s
    (z' = 0.5 - 9.81 x 0.45^2 / 2):

    >>> first_position_values([0.5, 2.0, 0.5], [0.0, -4.0, 0.0], 0.2).round(3).tolist()
    [[0.5, 1.011, -0.493]]
    """
    p0, v0 = as_states(position_m, velocity_mps)
    g = check_gravity(g)
    R = _half_sizes(half_size_m)
    crossings = plane_crossings(p0, v0, R, g)
    if reading not in READINGS:
        raise ParameterError(f"reading must be one of {', '.join(READINGS)}, got {reading!r}")
    return _READING_VALUES[Reading(reading)](p0, v0, g, crossings)


# The three readings of the module docstring, one function each: (p0, v0, g, crossings) in
# (N, 3) states and plane_crossings' output, (x', y', z') out, shape (N, 3).
_Crossings = list[tuple[NDArray, NDArray]]


def _cross_planes_values(p0: NDArray, v0: NDArray, g: float, crossings: _Crossings) -> NDArray:
    """``"cross-planes"``: x' is x where the ball first crosses a y or z plane, and so on."""
    values = np.empty((len(p0), 3))
    for k in range(3):
        others = np.concatenate([crossings[j][0] for j in range(3) if j != k], axis=1)
        t, _ = _first(others)
        finite = np.isfinite(t)
        with np.errstate(over="ignore", invalid="ignore"):
            xk = position_at(p0, v0, np.where(finite, t, 0.0), g)[:, k]
        # A crossing so late that the position overflows (a speed of 1e-308 m/s toward the
        # plane: t ~ 1e308 s) is never.
        values[:, k] = np.where(finite & np.isfinite(xk), xk, np.inf)
    return values


def _first_contact_values(p0: NDArray, v0: NDArray, g: float, crossings: _Crossings) -> NDArray:
    """``"first-contact"``: the ball's position where it first crosses any of the six planes."""
    axes = np.repeat([0, 1, 2], [len(c[1]) for c in crossings])
    planes = np.concatenate([c[1] for c in crossings])
    t, col = _first_plane(np.concatenate([c[0] for c in crossings], axis=1), planes, axes, p0)
    finite = np.isfinite(t)
    with np.errstate(over="ignore", invalid="ignore"):
        p = position_at(p0, v0, np.where(finite, t, 0.0), g)
    finite &= np.isfinite(p).all(axis=1)  # as in _cross_planes_values: never
    # On the crossed plane the coordinate is the plane's, exactly: computing it would
    # leave rounding noise whose sign decides w(0) for R = 0.
    p[np.arange(len(p0)), axes[col]] = planes[col]
    return np.where(finite[:, None], p, np.inf)


def _own_planes_values(p0: NDArray, v0: NDArray, g: float, crossings: _Crossings) -> NDArray:
    """``"own-planes"``: x' is the plane ``±R_x`` the ball first crosses (g is not needed)."""
    values = np.empty((len(p0), 3))
    for k, (times, planes) in enumerate(crossings):
        t, col = _first_plane(times, planes, np.full(len(planes), k), p0)
        values[:, k] = np.where(np.isfinite(t), planes[col], np.inf)
    return values


_READING_VALUES = {
    Reading.CROSS_PLANES: _cross_planes_values,
    Reading.FIRST_CONTACT: _first_contact_values,
    Reading.OWN_PLANES: _own_planes_values,
}


def decide_parallelepiped(
    position_m: ArrayLike,
    velocity_mps: ArrayLike,
    half_size_m: ArrayLike = 0.2,
    g: float = G_STANDARD,
    reading: Reading | str = Reading.CROSS_PLANES,
) -> NDArray:
    """The parallelepipedic robot decision (§2.2) for each state.

    Parameters
    ----------
    position_m, velocity_mps : array_like, shape (N, 3) or (3,)
    half_size_m : float or array_like, shape (3,)
        :math:`R` or :math:`(R_x, R_y, R_z)`, metres (>= 0).
    g : float
    reading : Reading or its value

    Returns
    -------
    ndarray, shape (N, 3)
        Unit directions, or the zero vector where every weight vanishes.

    Examples
    --------
    >>> decide_parallelepiped([0.5, 2.0, 0.5], [0.0, -4.0, 0.0], 0.2).round(4).tolist()
    [[-0.6464, -0.3997, 0.6499]]
    """
    w = weight(first_position_values(position_m, velocity_mps, half_size_m, g, reading))
    return unit_rows(w)[0] + 0.0  # + 0.0: no negative zeros

