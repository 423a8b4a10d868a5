r"""The optional quadratic-drag flight: a boundary-value problem between two bounces.

With drag the ball obeys

.. math::

    \ddot{\vec x} = -g\,\vec e_z - k\,\|\dot{\vec x}\|\,\dot{\vec x}, \qquad
    k = \frac{\rho\,C_d\,A}{2m}\ [\mathrm{m^{-1}}],

(about 0.02 /m for the paper's 17 cm ball of ~0.27 kg in air with C_d ≈ 0.47). Eq. 10's closed
form no longer holds; the flight is still fixed by its two end events: the launch velocity
:math:`\vec v_0` is the root of :math:`\vec x(\tau; \vec v_0) = \vec x_1` (shooting), found by
Newton's method from eq. 10's drag-free :math:`\vec v_0`. Integration is a fixed-step RK4 with
``n_steps`` steps from the flight's start to each requested time, so the result is a smooth
function of every parameter (finite-difference Jacobians stay clean). With 128 steps the
integration error is below 1e-9 m for flights up to 3 s at 30 m/s and k <= 0.1 /m.

:func:`fit_drag` estimates k from points observed during the flights (a tracker moved into
frame G, or any 3-D observation), by least squares with the flights held to their bounces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimate.errors import DragFitError
from hitme.ballistics import G_STANDARD, launch_velocity

N_STEPS = 128
E_Z = np.array([0.0, 0.0, 1.0])


def _accel(v: NDArray[np.float64], g: float, k: NDArray[np.float64]) -> NDArray[np.float64]:
    speed = np.linalg.norm(v, axis=-1, keepdims=True)
    return -g * E_Z - k[..., None] * speed * v


def _rk4_step(x, v, h, k, g):
    """One RK4 step of length ``h`` (B, 1) for states (B, 3)."""
    a1 = _accel(v, g, k)
    v2 = v + 0.5 * h * a1
    a2 = _accel(v2, g, k)
    v3 = v + 0.5 * h * a2
    a3 = _accel(v3, g, k)
    v4 = v + h * a3
    a4 = _accel(v4, g, k)
    return (x + h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4),
            v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4))


def integrate(
    x0: ArrayLike, v0: ArrayLike, s: ArrayLike, k: ArrayLike, g: float = G_STANDARD,
    n_steps: int = N_STEPS,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Position and velocity after time ``s`` from ``(x0, v0)`` under gravity and drag ``k``.

    Parameters
    ----------
    x0, v0 : array_like, shape (B, 3)
    s : array_like, shape (B,)
        Elapsed times (may be negative: integrates backwards).
    k : array_like, shape (B,)
        Drag coefficients, 1/m.

    Returns
    -------
    x, v : ndarray, shape (B, 3)

    Examples
    --------
    >>> x, v = integrate([[0, 0, 0]], [[1, 0, 4.905]], [1.0], [0.0], g=9.81)
    >>> x.round(9).tolist(), v.round(9).tolist()
    ([[1.0, 0.0, 0.0]], [[1.0, 0.0, -4.905]])
    """
    x = np.array(x0, dtype=np.float64)
    v = np.array(v0, dtype=np.float64)
    k = np.asarray(k, dtype=np.float64)
    h = (np.asarray(s, dtype=np.float64) / n_steps)[:, None]
    for _ in range(n_steps):
        x, v = _rk4_step(x, v, h, k, g)
    return x, v


def shoot(
    x0: ArrayLike, x1: ArrayLike, tau: ArrayLike, k: ArrayLike, g: float = G_STANDARD,
    tol_m: float = 1e-12, max_iter: int = 30,
) -> NDArray[np.float64]:
    """Launch velocities that carry the ball from ``x0`` to ``x1`` in ``tau`` under drag ``k``.

    Parameters
    ----------
    x0, x1 : array_like, shape (B, 3)
    tau : array_like, shape (B,)
    k : array_like, shape (B,)

    Returns
    -------
    ndarray, shape (B, 3)

    Raises
    ------
    DragFitError
        When Newton's method does not reach ``tol_m`` (drag far too large for the flight).

    Examples
    --------
    >>> v0 = shoot([[0, 0, 0]], [[3, 0, 0]], [1.0], [0.02], g=9.81)
    >>> x, _ = integrate([[0, 0, 0]], v0, [1.0], [0.02], g=9.81)
    >>> bool(np.abs(x - [3, 0, 0]).max() < 1e-11)
    True
    """
    x0 = np.asarray(x0, dtype=np.float64)
    x1 = np.asarray(x1, dtype=np.float64)
    tau = np.asarray(tau, dtype=np.float64)
    k = np.asarray(k, dtype=np.float64)
    v = launch_velocity(x0, x1, tau, g)
    nb = len(v)
    eps = 1e-6
    for _ in range(max_iter):
        xs = np.concatenate([x0] * 4)
        vs = np.concatenate([v, v + eps * np.eye(3)[0], v + eps * np.eye(3)[1],
                             v + eps * np.eye(3)[2]])
        end, _ = integrate(xs, vs, np.tile(tau, 4), np.tile(k, 4), g)
        end = end.reshape(4, nb, 3)
        miss = end[0] - x1
        if np.abs(miss).max(initial=0.0) < tol_m:
            return v
        jac = np.stack([(end[j + 1] - end[0]) / eps for j in range(3)], axis=-1)
        v = v - np.linalg.solve(jac, miss[..., None])[..., 0]
    end, _ = integrate(x0, v, tau, k, g)
    if np.abs(end - x1).max(initial=0.0) < max(tol_m, 1e-10):
        return v
    raise DragFitError(f"the drag flight did not converge (k = {float(np.max(k)):g} /m)")


def drag_states(
    params: ArrayLike, z: ArrayLike, t: ArrayLike, flight_of: ArrayLike, k: ArrayLike,
    g: float = G_STANDARD,
) -> NDArray[np.float64]:
    """States ``(x, y, z, vx, vy, vz)`` of drag flights at truth times ``t``.

    Parameters
    ----------
    params : array_like, shape (B, F, 6)
        ``(t0, x0, y0, t1, x1, y1)`` of each flight, per batch member (e.g. Monte Carlo draw).
    z : array_like, shape (F, 2)
        End heights of each flight.
    t : array_like, shape (B, N)
        Truth-clock times of the samples, per batch member.
    flight_of : array_like of int, shape (N,)
        The flight of each sample.
    k : array_like, shape (B,)
        Drag coefficient per batch member, 1/m.

    Returns
    -------
    ndarray, shape (B, N, 6)
    """
    p = np.asarray(params, dtype=np.float64)
    z = np.asarray(z, dtype=np.float64)
    times = np.asarray(t, dtype=np.float64)
    flight_of = np.asarray(flight_of)
    nb, nf = p.shape[:2]
    k = np.broadcast_to(np.asarray(k, dtype=np.float64), (nb,))
    x0 = np.concatenate([p[..., 1:3], np.broadcast_to(z[:, :1], (nb, nf, 1))], axis=-1)
    x1 = np.concatenate([p[..., 4:6], np.broadcast_to(z[:, 1:], (nb, nf, 1))], axis=-1)
    tau = p[..., 3] - p[..., 0]
    kf = np.repeat(k, nf)
    v0 = shoot(x0.reshape(-1, 3), x1.reshape(-1, 3), tau.ravel(), kf, g)
    # Integrate each flight once on its own grid of N_STEPS nodes, then reach every sample
    # with one partial RK4 step from the node below it: the same scheme as integrate(), so
    # the state is continuous in s and in every parameter.
    h = (tau.ravel() / N_STEPS)[:, None]
    nodes_x = np.empty((N_STEPS + 1, nb * nf, 3))
    nodes_v = np.empty((N_STEPS + 1, nb * nf, 3))
    nodes_x[0], nodes_v[0] = x0.reshape(-1, 3), v0
    for i in range(N_STEPS):
        nodes_x[i + 1], nodes_v[i + 1] = _rk4_step(nodes_x[i], nodes_v[i], h, kf, g)
    bf = (np.arange(nb)[:, None] * nf + flight_of[None, :]).ravel()
    s = (times - p[:, flight_of, 0]).ravel()
    hs = h[bf, 0]
    node = np.clip(np.floor(s / hs), 0, N_STEPS - 1).astype(int)
    rest = (s - node * hs)[:, None]
    x, v = _rk4_step(nodes_x[node, bf], nodes_v[node, bf], rest, kf[bf], g)
    return np.concatenate([x, v], axis=-1).reshape(nb, len(flight_of), 6)


@dataclass(frozen=True)
class DragFit:
    """A fitted drag coefficient.

    Attributes
    ----------
    k_per_m : float
        The coefficient k of ``-k |v| v``, 1/m (>= 0).
    sigma_k_per_m : float
        Its 1-sigma from the fit's curvature (scaled by the residual variance when the points
        carry no sigmas).
    points : int
        Points used (those inside a flight).
    rms_m : float
        RMS of the 3-D residuals at the fitted k.
    rms_drag_free_m : float
        RMS at k = 0, for comparison.
    """

    k_per_m: float
    sigma_k_per_m: float
    points: int
    rms_m: float
    rms_drag_free_m: float

    def as_dict(self) -> dict:
        return dict(self.__dict__)


MIN_FIT_POINTS = 5


def fit_drag(
    params: NDArray[np.float64], z: NDArray[np.float64], t: NDArray[np.float64],
    flight_of: NDArray[np.int64], points_m: NDArray[np.float64],
    sigma_m: NDArray[np.float64] | None = None, g: float = G_STANDARD, k_max: float = 1.0,
) -> DragFit:
    """Least-squares drag coefficient from points observed during the flights.

    Parameters
    ----------
    params : ndarray, shape (F, 6)
        Flights' ``(t0, x0, y0, t1, x1, y1)``; the flights are held to their bounces.
    z : ndarray, shape (F, 2)
        Flights' end heights.
    t : ndarray, shape (M,)
        Truth-clock times of the points (each inside its flight).
    flight_of : ndarray of int, shape (M,)
        The flight of each point.
    points_m : ndarray, shape (M, 3)
        Observed positions in frame G.
    sigma_m : ndarray, shape (M,), optional
        Per-point 1-sigma (isotropic); without it the residual variance scales σ_k.
    k_max : float
        Upper bound of the search, 1/m.

    Raises
    ------
    DragFitError
        Fewer than :data:`MIN_FIT_POINTS` points, or a degenerate fit.
    """
    m = len(t)
    if m < MIN_FIT_POINTS:
        raise DragFitError(f"fitting drag needs at least {MIN_FIT_POINTS} points inside "
                           f"flights, got {m}")
    w = np.ones(m) if sigma_m is None else 1.0 / np.asarray(sigma_m, dtype=np.float64)
    if not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise DragFitError("point sigmas must be finite and > 0")

    def residuals(kv: NDArray[np.float64]) -> NDArray[np.float64]:
        states = drag_states(params[None], z, t[None], flight_of, kv[:1], g)[0]
        return ((states[:, :3] - points_m) * w[:, None]).ravel()

    # One parameter, nearly linear residuals: Gauss-Newton with a central-difference
    # derivative, projected onto [0, k_max].
    r0 = residuals(np.array([0.0]))
    k, h = 0.0, 1e-5
    for _ in range(50):
        jac = (residuals(np.array([k + h])) - residuals(np.array([k - h]))) / (2 * h)
        info = float(jac @ jac)
        if not info > 0:
            raise DragFitError("the points do not constrain the drag coefficient")
        r = residuals(np.array([k]))
        k_new = float(np.clip(k - (jac @ r) / info, 0.0, k_max))
        done = abs(k_new - k) < 1e-12
        k = k_new
        if done:
            break
    else:
        raise DragFitError("the drag fit did not converge in 50 iterations")
    fun = residuals(np.array([k]))
    dof = max(r0.size - 1, 1)
    scale = 1.0 if sigma_m is not None else float(fun @ fun) / dof
    unweighted = fun.reshape(m, 3) / w[:, None]
    return DragFit(
        k_per_m=k, sigma_k_per_m=float(np.sqrt(scale / info)), points=int(m),
        rms_m=float(np.sqrt(np.mean(np.sum(unweighted**2, axis=1)))),
        rms_drag_free_m=float(np.sqrt(np.mean(np.sum((r0.reshape(m, 3) / w[:, None])**2,
                                                     axis=1)))),
    )
