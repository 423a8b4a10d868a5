r"""The 'optimal' decision method (paper §2.1).

The robot is at the origin; the ball follows :math:`\vec p(t) = \vec p_0 + t\vec v_0 - g t^2/2\,
\vec e_z` (:mod:`avoid.trajectories`). Let :math:`t_{opt}` be the time of the trajectory's point
closest to the robot, :math:`\vec r_{opt} = \vec p(t_{opt})` and :math:`\vec v_{opt} =
\vec v(t_{opt})`. With the parameter :math:`\theta \in [0, \pi/2]` the robot moves along

.. math::

    \vec d = -\cos\theta\,\frac{\vec r_{opt}}{\|\vec r_{opt}\|}
             + \sin\theta\,\frac{\vec v_{opt}}{\|\vec v_{opt}\|} .

At an interior closest point :math:`\vec r_{opt} \perp \vec v_{opt}`, so :math:`\|\vec d\| = 1`
and :math:`\vec d\cdot\hat v_{opt} = \sin\theta` — not the :math:`\cos\theta` printed in
Table 1 (erratum 5 of docs/paper-errata.md).

**Exact closest point.** :math:`\tfrac12\,\mathrm d\|\vec p\|^2/\mathrm dt = \vec p\cdot\vec v`
is the cubic

.. math::

    \frac{g^2}{2} t^3 - \frac{3 g v_{0z}}{2} t^2 + (\|\vec v_0\|^2 - g p_{0z})\, t
    + \vec p_0\cdot\vec v_0 = 0 ,

whose real roots are solved in closed form (trigonometric / Cardano, polished by Newton),
vectorised over N states. The closest point over :math:`t \ge 0` (or a horizon
:math:`[0, t_{max}]`) is the candidate — t = 0, the horizon, the real roots inside — with the
least :math:`\|\vec p(t)\|`.

**Gradient descent.** The paper finds :math:`t_{opt}` by gradient descent;
:func:`closest_point_gradient_descent` does so faithfully, one trajectory at a time, and is the
timing baseline of Table 1 (``benchmarks/bench_avoid.py``).

**Degenerate states** (defined results, never an exception):

- the closest point is t = 0 (a ball moving away): :math:`\vec r_{opt}` and :math:`\vec v_{opt}`
  are not perpendicular, and :math:`\vec d` is normalised;
- :math:`\vec v_{opt} = 0` (a ball released at rest whose closest point is its current one):
  the :math:`\sin\theta` term has no direction and is dropped, :math:`\vec d = -\hat r_{opt}`;
- :math:`\vec r_{opt} = 0` (the ball passes through the robot's centre, within
  :data:`CENTRE_TOL_M`): :math:`-\hat r_{opt}`
  is replaced by the horizontal unit vector :math:`\hat e_z\times\hat v_{opt}` (sidestep to the
  right of the ball's path; :math:`\hat e_x` if the ball moves vertically or not at all).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from avoid.decisions.vectors import unit_rows
from avoid.errors import ParameterError
from avoid.trajectories import as_states, check_gravity, position_at, velocity_at
from hitme.ballistics import E_Z, G_STANDARD

CENTRE_TOL_M = 1e-9
"""A closest point nearer than this to the robot counts as its centre (r̂_opt undefined)."""


@dataclass(frozen=True)
class ClosestPoint:
    """The point of each trajectory closest to the robot.

    Attributes
    ----------
    t_s : ndarray, shape (N,)
        Time of the closest point from the state, seconds (>= 0).
    r_m : ndarray, shape (N, 3)
        The closest point :math:`\\vec r_{opt}`, metres.
    v_mps : ndarray, shape (N, 3)
        The ball's velocity there, :math:`\\vec v_{opt}`, m/s.
    """

    t_s: NDArray[np.float64]
    r_m: NDArray[np.float64]
    v_mps: NDArray[np.float64]

    @property
    def distance_m(self) -> NDArray[np.float64]:
        """Distance of the closest point to the robot, metres, shape (N,)."""
        return np.linalg.norm(self.r_m, axis=1)


def check_theta(theta: float) -> float:
    """Return θ as a float after checking it lies in [0, π/2] (radians)."""
    theta = float(theta)
    if not (math.isfinite(theta) and 0.0 <= theta <= math.pi / 2):
        raise ParameterError(f"theta must be in [0, pi/2] radians, got {theta}")
    return theta


def _cubic_coefficients(p0: NDArray, v0: NDArray, g: float) -> tuple[NDArray, NDArray, NDArray]:
    """Monic cubic t^3 + a t^2 + b t + c proportional to p(t)·v(t) (the module's equation)."""
    a = -3.0 * v0[:, 2] / g
    b = 2.0 * (np.einsum("ij,ij->i", v0, v0) - g * p0[:, 2]) / g**2
    c = 2.0 * np.einsum("ij,ij->i", p0, v0) / g**2
    return a, b, c


DOUBLE_ROOT_RTOL = 1e-6
"""Relative size of a complex pair's imaginary part below which it is a (double) real root."""


def cubic_real_roots(a: ArrayLike, b: ArrayLike, c: ArrayLike, polish: int = 1) -> NDArray:
    """Real roots of the monic cubics :math:`t^3 + a t^2 + b t + c`, vectorised.

    Closed form (Numerical Recipes §5.6: trigonometric for three real roots, Cardano with the
    cancellation-free sign choice for one; a double root is returned twice), then ``polish``
    Newton steps on each root (a step is kept only if it reduces the residual).

    Parameters
    ----------
    a, b, c : array_like, shape (N,)

    Returns
    -------
    ndarray, shape (N, 3)
        The real roots, NaN where a cubic has only one (column 0 always holds a root).

    Examples
    --------
    >>> cubic_real_roots([-6.0], [11.0], [-6.0]).round(12).tolist()   # (t-1)(t-2)(t-3)
    [[1.0, 3.0, 2.0]]
    >>> cubic_real_roots([0.0], [1.0], [0.0]).tolist()                # t (t^2 + 1)
    [[0.0, nan, nan]]
    >>> cubic_real_roots([-2.0], [1.0], [0.0]).round(6).tolist()      # t (t - 1)^2
    [[0.0, 1.0, 1.0]]
    """
    a, b, c = (np.asarray(x, dtype=np.float64) for x in (a, b, c))
    Q = (a * a - 3.0 * b) / 9.0
    R = (2.0 * a**3 - 9.0 * a * b + 27.0 * c) / 54.0
    Q3 = Q**3
    three = R * R < Q3
    roots = np.full(a.shape + (3,), np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        # Three real roots.
        sq = np.sqrt(np.where(three, Q, 0.0))
        phi = np.arccos(np.clip(R / np.where(three, np.sqrt(np.abs(Q3)), 1.0), -1.0, 1.0))
        for k, shift in enumerate((0.0, 2 * math.pi, -2 * math.pi)):
            roots[..., k] = np.where(three, -2.0 * sq * np.cos((phi + shift) / 3.0) - a / 3.0,
                                     np.nan)
        # One real root.
        A = -np.where(R < 0, -1.0, 1.0) * np.cbrt(np.abs(R) + np.sqrt(np.maximum(R * R - Q3, 0)))
        B = np.where(A != 0, Q / np.where(A != 0, A, 1.0), 0.0)
        roots[..., 0] = np.where(three, roots[..., 0], A + B - a / 3.0)
        # A double root (and, after rounding, two very close real roots) lands here with a
        # complex pair of negligible imaginary part (√3/2)|A - B|: keep its real part.
        scale = np.maximum(np.maximum(np.abs(A), np.abs(B)), np.abs(a) / 3.0)
        double = ~three & (np.abs(A - B) <= DOUBLE_ROOT_RTOL * scale)
        for k in (1, 2):
            roots[..., k] = np.where(double, -0.5 * (A + B) - a / 3.0, roots[..., k])
    for _ in range(polish):
        t = roots
        P = ((t + a[..., None]) * t + b[..., None]) * t + c[..., None]
        dP = (3.0 * t + 2.0 * a[..., None]) * t + b[..., None]
        step = np.where(dP != 0, P / np.where(dP != 0, dP, 1.0), 0.0)
        better = np.abs(((t - step + a[..., None]) * (t - step) + b[..., None]) * (t - step)
                        + c[..., None]) <= np.abs(P)
        roots = np.where(better, t - step, t)
    return roots


def closest_point(
    position_m: ArrayLike,
    velocity_mps: ArrayLike,
    g: float = G_STANDARD,
    t_max_s: float = math.inf,
) -> ClosestPoint:
    """The exact closest point to the robot of each trajectory, over ``0 <= t <= t_max_s``.

    Parameters
    ----------
    position_m, velocity_mps : array_like, shape (N, 3) or (3,)
        Ball states in frame P (robot at the origin).
    g : float
        Gravity, m/s^2 (> 0).
    t_max_s : float
        Horizon, seconds (> 0; infinite by default, as in §2.1).

    Returns
    -------
    ClosestPoint

    Examples
    --------
    A ball thrown horizontally along -y at 4 m/s from 2 m, 0.5 m up:

    >>> cp = closest_point([0.0, 2.0, 0.5], [0.0, -4.0, 0.0])
    >>> round(float(cp.t_s[0]), 4), cp.r_m[0].round(4).tolist()
    (0.4138, [0.0, 0.3449, -0.3398])
    """
    p0, v0 = as_states(position_m, velocity_mps)
    g = check_gravity(g)
    t_max = float(t_max_s)
    if not t_max > 0:
        raise ParameterError(f"the horizon t_max_s must be > 0, got {t_max_s}")
    a, b, c = _cubic_coefficients(p0, v0, g)
    roots = cubic_real_roots(a, b, c)
    # With one real root the complex pair's real part is also a candidate: it is where a
    # cluster of nearly equal roots (ill-conditioned for any closed form) lies.
    pair = np.where(np.isnan(roots[:, 1]), -0.5 * (roots[:, 0] + a), np.nan)
    roots = np.concatenate([roots, pair[:, None]], axis=1)
    inside = (roots > 0) & (roots < t_max)
    candidates = np.concatenate(
        [np.zeros((len(p0), 1)), np.where(inside, roots, np.nan),
         np.full((len(p0), 1), t_max if math.isfinite(t_max) else np.nan)], axis=1)
    p = position_at(p0[:, None, :], v0[:, None, :], np.nan_to_num(candidates), g)
    f = np.where(np.isnan(candidates), np.inf, np.einsum("ijk,ijk->ij", p, p))
    best = np.argmin(f, axis=1)
    t = np.nan_to_num(candidates[np.arange(len(p0)), best])
    return ClosestPoint(t, position_at(p0, v0, t, g), velocity_at(v0, t, g))


def closest_point_gradient_descent(
    position_m: ArrayLike,
    velocity_mps: ArrayLike,
    g: float = G_STANDARD,
    *,
    step_s2: float = 1e-2,
    tol_s: float = 1e-10,
    max_iter: int = 10_000,
) -> ClosestPoint:
    r"""The closest point by projected gradient descent on :math:`f(t) = \|\vec p(t)\|^2`.

    The paper's method (§2.1), one trajectory at a time in plain Python — the Table 1 baseline.
    From :math:`t = 0`, iterate :math:`t \leftarrow \max(0,\ t - \eta f'(t))` with
    :math:`f'(t) = 2\,\vec p(t)\cdot\vec v(t)`; the step :math:`\eta` starts at ``step_s2``, is
    halved until the step decreases f (Armijo, c = 1e-4) and grows by 1.5 after each accepted
    step. Stops when a step moves t by less than ``tol_s`` or after ``max_iter`` steps. Like any
    descent from t = 0, it finds the first local minimum of f, which for the rare trajectories
    with two minima is not always the global one that :func:`closest_point` returns.

    Parameters
    ----------
    position_m, velocity_mps : array_like, shape (N, 3) or (3,)
    g : float
    step_s2 : float
        Initial step η, s^2/m^2.
    tol_s : float
        Stopping tolerance on the change of t, seconds.
    max_iter : int
        Iteration cap per trajectory.

    Returns
    -------
    ClosestPoint

    Examples
    --------
    >>> cp = closest_point_gradient_descent([0.0, 2.0, 0.5], [0.0, -4.0, 0.0])
    >>> round(float(cp.t_s[0]), 4)
    0.4138
    """
    p0, v0 = as_states(position_m, velocity_mps)
    g = check_gravity(g)
    if not (step_s2 > 0 and tol_s > 0 and max_iter >= 1):
        raise ParameterError("step_s2 and tol_s must be > 0 and max_iter >= 1")
    t_out = np.empty(len(p0))
    for i, (p, v) in enumerate(zip(p0.tolist(), v0.tolist(), strict=True)):
        t_out[i] = _descend_one(*p, *v, g, step_s2, tol_s, max_iter)
    return ClosestPoint(t_out, position_at(p0, v0, t_out, g), velocity_at(v0, t_out, g))


def _descend_one(
    px: float, py: float, pz: float, vx: float, vy: float, vz: float, g: float,
    step_s2: float, tol_s: float, max_iter: int,
) -> float:
    r"""The gradient descent of :func:`closest_point_gradient_descent` for one trajectory.

    Plain Python floats throughout: this is the timing baseline, so each step costs what the
    paper's per-trajectory method costs (no numpy call per step).

    Returns
    -------
    float
        The time :math:`t \ge 0` where the descent stopped, seconds.
    """

    # f and df take the state as default arguments: local variables, the fastest look-up.
    def f(t, px=px, py=py, pz=pz, vx=vx, vy=vy, vz=vz):
        x, y, z = px + vx * t, py + vy * t, pz + vz * t - 0.5 * g * t * t
        return x * x + y * y + z * z

    def df(t, px=px, py=py, pz=pz, vx=vx, vy=vy, vz=vz):
        x, y, z = px + vx * t, py + vy * t, pz + vz * t - 0.5 * g * t * t
        return 2.0 * (x * vx + y * vy + z * (vz - g * t))

    t, eta, ft = 0.0, step_s2, f(0.0)
    for _ in range(max_iter):
        grad = df(t)
        # Backtracking (Armijo, c = 1e-4): halve the step until it decreases f enough.
        while True:
            t_new = max(0.0, t - eta * grad)
            f_new = f(t_new)
            if f_new <= ft - 1e-4 * grad * (t - t_new) or abs(t_new - t) < tol_s:
                break
            eta *= 0.5
        moved = abs(t_new - t)
        t, ft, eta = t_new, f_new, eta * 1.5
        if moved < tol_s:
            break
    return t


def optimal_direction(r_opt_m: ArrayLike, v_opt_mps: ArrayLike, theta: float) -> NDArray:
    r"""The direction :math:`\vec d = -\cos\theta\,\hat r_{opt} + \sin\theta\,\hat v_{opt}` (§2.1).

    Normalised to unit length (a no-op at an interior closest point), with the module's rules
    for :math:`\vec r_{opt} = 0` and :math:`\vec v_{opt} = 0`.

    Parameters
    ----------
    r_opt_m, v_opt_mps : array_like, shape (N, 3) or (3,)
    theta : float
        Radians, in [0, π/2].

    Returns
    -------
    ndarray, shape (N, 3)

    Examples
    --------
    >>> optimal_direction([0.0, 0.0, 0.5], [0.0, -3.0, 0.0], math.pi / 6).round(4).tolist()
    [[0.0, -0.5, -0.866]]
    """
    theta = check_theta(theta)
    r, v = as_states(r_opt_m, v_opt_mps)
    r_hat, r_norm = unit_rows(r)
    v_hat, _ = unit_rows(v)
    side = np.cross(E_Z, v_hat)
    side_hat, side_norm = unit_rows(side)
    side_hat[side_norm == 0] = (1.0, 0.0, 0.0)
    away = np.where((r_norm > CENTRE_TOL_M)[:, None], -r_hat, side_hat)
    d = math.cos(theta) * away + math.sin(theta) * v_hat
    d_hat, d_norm = unit_rows(d)
    # d = 0 only if theta = pi/2 and v_opt = 0: fall back on moving away.
    return np.where((d_norm > 0)[:, None], d_hat, away)


def decide_optimal(
    position_m: ArrayLike,
    velocity_mps: ArrayLike,
    theta: float,
    g: float = G_STANDARD,
    *,
    solver: str = "exact",
) -> tuple[NDArray, ClosestPoint]:
    """The 'optimal' decision (§2.1) for each state.

    Parameters
    ----------
    position_m, velocity_mps : array_like, shape (N, 3) or (3,)
    theta : float
        Radians, in [0, π/2].
    g : float
    solver : {"exact", "gradient"}
        The closed-form closest point, or the paper's gradient descent.

    Returns
    -------
    d : ndarray, shape (N, 3)
        Unit directions.
    closest : ClosestPoint

    Examples
    --------
    >>> d, cp = decide_optimal([0.0, 2.0, 0.5], [0.0, -4.0, 0.0], theta=0.3)
    >>> round(float(d[0] @ cp.v_mps[0] / np.linalg.norm(cp.v_mps[0])), 12) == round(
    ...     math.sin(0.3), 12)
    True
    """
    theta = check_theta(theta)
    if solver == "exact":
        cp = closest_point(position_m, velocity_mps, g)
    elif solver == "gradient":
        cp = closest_point_gradient_descent(position_m, velocity_mps, g)
    else:
        raise ParameterError(f"solver must be 'exact' or 'gradient', got {solver!r}")
    return optimal_direction(cp.r_m, cp.v_mps, theta), cp
