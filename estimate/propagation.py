r"""First-order propagation of the bounce uncertainties to the truth, and its Monte Carlo check.

The measured parameters are, per bounce row :math:`r` of the validated table,
:math:`\theta_r = (t_r, x_r, y_r)` with a 3x3 covariance :math:`\Sigma_r`, plus optional global
parameters shared by every sample (the tracker's clock offset, a fitted drag coefficient). All
are independent of each other, so the parameter covariance :math:`\Sigma_\theta` is block
diagonal. A truth sample :math:`\mathbf s_i = (\vec x, \vec v)(t_i)` lies on flight :math:`f`
between rows :math:`r_0` and :math:`r_1` and depends only on :math:`\theta_{r_0}`,
:math:`\theta_{r_1}` and the globals, so its Jacobian :math:`J_i` is stored as the local
6x(6+K) block plus the indices of its columns in :math:`\theta`. Then

.. math::

    \operatorname{Cov}(\mathbf s_i, \mathbf s_j) = J_i\,\Sigma_\theta\,J_j^T,

which is non-zero for samples of two flights that share a bounce (the end of one flight and
the start of the next are measured by the same event), and for every pair when a global
parameter is uncertain.

Drag-free Jacobian (eq. 10 and :math:`\vec x(t)`), with :math:`s = t - t_0`,
:math:`\tau = t_1 - t_0`, :math:`\vec d = \vec x_1 - \vec x_0`:

.. math::

    \vec x = \vec x_0 + \frac{s}{\tau}\vec d + \frac{g}{2}s(\tau - s)\vec e_z, \qquad
    \vec v = \frac{\vec d}{\tau} + g\left(\frac{\tau}{2} - s\right)\vec e_z,

    \frac{\partial \vec x}{\partial s} = \vec v, \quad
    \frac{\partial \vec x}{\partial \tau} = -\frac{s}{\tau^2}\vec d + \frac{g s}{2}\vec e_z,
    \quad \frac{\partial \vec v}{\partial s} = -g\vec e_z, \quad
    \frac{\partial \vec v}{\partial \tau} = -\frac{\vec d}{\tau^2} + \frac{g}{2}\vec e_z,

and :math:`\partial/\partial t_0 = -\partial/\partial s - \partial/\partial\tau`,
:math:`\partial/\partial t_1 = \partial/\partial\tau`, :math:`\partial/\partial t =
\partial/\partial s`; the horizontal end points enter as
:math:`\partial\vec x/\partial x_0 = (1 - s/\tau)`, :math:`\partial\vec x/\partial x_1 = s/\tau`,
:math:`\partial\vec v/\partial x_0 = -1/\tau`, :math:`\partial\vec v/\partial x_1 = 1/\tau`.

The Monte Carlo check draws every measured parameter from its distribution, evaluates the
truth exactly (not linearised) per draw, and compares the spread with the propagated one: the
propagation of distributions of JCGM 101, which validates the law of propagation of
uncertainty of the GUM (JCGM 100) used for the sigmas.

References
----------
.. [1] JCGM 100:2008, *Evaluation of measurement data — Guide to the expression of
   uncertainty in measurement* (GUM), §5.1-5.2 (linear propagation, correlated inputs).
.. [2] JCGM 101:2008, *Supplement 1 to the GUM — Propagation of distributions using a Monte
   Carlo method*, §7-8 (the Monte Carlo and its comparison with the GUM framework).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hitme.ballistics import E_Z, G_STANDARD, flight_position, flight_velocity

LOCAL_PARAMS: tuple[str, ...] = ("t0", "x0", "y0", "t1", "x1", "y1")
"""The order of a flight's own parameters in a Jacobian's columns."""


def ballistic_states(
    params: ArrayLike, z: ArrayLike, t: ArrayLike, g: float = G_STANDARD
) -> NDArray[np.float64]:
    """Drag-free states ``(x, y, z, vx, vy, vz)`` at truth times ``t`` (eq. 10).

    Parameters
    ----------
    params : array_like, shape (..., 6)
        ``(t0, x0, y0, t1, x1, y1)`` of each sample's flight.
    z : array_like, shape (..., 2)
        The model's heights at the two ends.
    t : array_like, shape (...)
        Truth-clock times, s.
    g : float
        Gravity, m/s^2.

    Returns
    -------
    ndarray, shape (..., 6)

    Examples
    --------
    >>> ballistic_states([0, 0, 0, 1, 2, 0], [0, 0], 0.5, g=9.81).round(5).tolist()
    [1.0, 0.0, 1.22625, 2.0, 0.0, 0.0]
    """
    p = np.asarray(params, dtype=np.float64)
    z = np.broadcast_to(np.asarray(z, dtype=np.float64), p.shape[:-1] + (2,))
    x0 = np.stack([p[..., 1], p[..., 2], z[..., 0]], axis=-1)
    x1 = np.stack([p[..., 4], p[..., 5], z[..., 1]], axis=-1)
    tau = p[..., 3] - p[..., 0]
    s = np.asarray(t, dtype=np.float64) - p[..., 0]
    return np.concatenate(
        [flight_position(x0, x1, tau, s, g), flight_velocity(x0, x1, tau, s, g)], axis=-1)


def ballistic_jacobian(
    params: ArrayLike, z: ArrayLike, t: ArrayLike, g: float = G_STANDARD
) -> NDArray[np.float64]:
    """Jacobian of :func:`ballistic_states` with respect to the flight's parameters and ``t``.

    Parameters
    ----------
    params, z, t, g
        As in :func:`ballistic_states`, with leading shape ``(N,)``.

    Returns
    -------
    ndarray, shape (N, 6, 7)
        Rows ``(x, y, z, vx, vy, vz)``; columns ``(t0, x0, y0, t1, x1, y1, t)``, where the last
        column is the derivative with respect to the sample's truth time (a clock offset).

    Examples
    --------
    >>> J = ballistic_jacobian([[0, 0, 0, 1, 2, 0]], [[0, 0]], [0.5])
    >>> J[0, 3].tolist()  # d vx / d(t0, x0, y0, t1, x1, y1, t): vx = (x1 - x0) / tau
    [2.0, -1.0, 0.0, -2.0, 1.0, 0.0, 0.0]
    """
    p = np.asarray(params, dtype=np.float64)
    z = np.asarray(z, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 6:
        raise ValueError(f"params must have shape (N, 6), got {p.shape}")
    n = p.shape[0]
    t = np.broadcast_to(np.asarray(t, dtype=np.float64), (n,))
    tau = p[:, 3] - p[:, 0]
    s = t - p[:, 0]
    d = np.stack([p[:, 4] - p[:, 1], p[:, 5] - p[:, 2], z[:, 1] - z[:, 0]], axis=-1)
    vel = d / tau[:, None] + (g * (0.5 * tau - s))[:, None] * E_Z
    dpos_ds = vel
    dpos_dtau = -(s / tau**2)[:, None] * d + (0.5 * g * s)[:, None] * E_Z
    dvel_ds = np.broadcast_to(np.array([0.0, 0.0, -g]), (n, 3))
    dvel_dtau = -d / (tau**2)[:, None] + 0.5 * g * E_Z
    J = np.zeros((n, 6, 7))
    J[:, :3, 0] = -dpos_ds - dpos_dtau
    J[:, 3:, 0] = -dvel_ds - dvel_dtau
    J[:, :3, 3] = dpos_dtau
    J[:, 3:, 3] = dvel_dtau
    J[:, :3, 6] = dpos_ds
    J[:, 3:, 6] = dvel_ds
    w0, w1 = 1.0 - s / tau, s / tau
    for axis, (c0, c1) in enumerate(((1, 4), (2, 5))):
        J[:, axis, c0] = w0
        J[:, axis, c1] = w1
        J[:, 3 + axis, c0] = -1.0 / tau
        J[:, 3 + axis, c1] = 1.0 / tau
    return J


@dataclass(frozen=True, eq=False)
class SampleJacobian:
    """The sparse Jacobian of all truth samples with respect to all measured parameters.

    Attributes
    ----------
    local : ndarray, shape (N, 6, 6 + K)
        Derivatives of each sample's state with respect to its flight's
        ``(t0, x0, y0, t1, x1, y1)`` and then the K global parameters.
    index : ndarray of int, shape (N, 6)
        Column of each local parameter in the bounce parameter vector (3 per bounce row).
    bounce_cov : ndarray, shape (R, 3, 3)
        Covariance of each bounce row's ``(t, x, y)``.
    global_var : ndarray, shape (K,)
        Variances of the global parameters (all independent).
    global_names : tuple of str
        Their names, e.g. ``("time_offset_s", "drag_per_m")``.
    shared_t : ndarray, shape (R,), optional
        Each bounce row's loading on a time error all bounces share (an estimated
        audio-video offset): a flight's two bounce times covary by the product of theirs.
    """

    local: NDArray[np.float64]
    index: NDArray[np.int64]
    bounce_cov: NDArray[np.float64]
    global_var: NDArray[np.float64]
    global_names: tuple[str, ...] = ()
    shared_t: NDArray[np.float64] | None = None

    def _shared_tt(self) -> NDArray[np.float64]:
        """Covariance (N,) of each sample's flight's two bounce times."""
        if self.shared_t is None:
            return np.zeros(len(self.index))
        return self.shared_t[self.index[:, 0] // 3] * self.shared_t[self.index[:, 3] // 3]

    def __post_init__(self) -> None:
        n, k = self.local.shape[0], len(self.global_var)
        if self.local.shape != (n, 6, 6 + k) or self.index.shape != (n, 6):
            raise ValueError(f"local must be (N, 6, 6 + K) and index (N, 6), got "
                             f"{self.local.shape} and {self.index.shape} with K = {k}")

    def sample_covariances(self) -> NDArray[np.float64]:
        """Covariance of each sample's state, shape (N, 6, 6)."""
        r0, r1 = self.index[:, 0] // 3, self.index[:, 3] // 3
        C = np.zeros((len(self.index), 6, 6))
        C[:, :3, :3] = self.bounce_cov[r0]
        C[:, 3:, 3:] = self.bounce_cov[r1]
        same = r0 == r1  # never for a flight, kept for safety
        C[same, :3, 3:] = self.bounce_cov[r0[same]]
        C[same, 3:, :3] = self.bounce_cov[r0[same]]
        C[~same, 0, 3] = C[~same, 3, 0] = self._shared_tt()[~same]
        J6 = self.local[:, :, :6]
        cov = J6 @ C @ np.swapaxes(J6, 1, 2)
        Jg = self.local[:, :, 6:]
        return cov + (Jg * self.global_var) @ np.swapaxes(Jg, 1, 2)

    def sigmas(self) -> NDArray[np.float64]:
        """1-sigma of each state component, shape (N, 6).

        The diagonal of :meth:`sample_covariances`, summed term by term over the two 3x3
        bounce blocks (much faster than the full (N, 6, 6) products for millions of samples).
        """
        var = np.zeros(self.local.shape[:2])
        for block in (0, 3):
            C = self.bounce_cov[self.index[:, block] // 3]
            J = self.local[:, :, block:block + 3]
            for a in range(3):
                for b in range(3):
                    var += J[:, :, a] * J[:, :, b] * C[:, a, b][:, None]
        var += 2 * self.local[:, :, 0] * self.local[:, :, 3] * self._shared_tt()[:, None]
        Jg = self.local[:, :, 6:]
        var += (Jg**2 * self.global_var).sum(axis=-1)
        return np.sqrt(np.clip(var, 0.0, None))

    def dense(self) -> NDArray[np.float64]:
        """The full Jacobian, shape (6N, 3R + K), rows ordered sample by sample."""
        n, k = len(self.index), len(self.global_var)
        n_params = 3 * len(self.bounce_cov) + k
        J = np.zeros((n, 6, n_params))
        rows = np.arange(n)[:, None, None]
        comps = np.arange(6)[None, :, None]
        np.add.at(J, (rows, comps, self.index[:, None, :]), self.local[:, :, :6])
        J[:, :, n_params - k:] = self.local[:, :, 6:]
        return J.reshape(6 * n, n_params)

    def parameter_covariance(self) -> NDArray[np.float64]:
        """The covariance of all parameters, shape (3R + K, 3R + K): block-diagonal but for
        the bounce times' shared error (:attr:`shared_t`)."""
        r, k = len(self.bounce_cov), len(self.global_var)
        S = np.zeros((3 * r + k, 3 * r + k))
        for i in range(r):
            S[3 * i:3 * i + 3, 3 * i:3 * i + 3] = self.bounce_cov[i]
        if self.shared_t is not None:  # the shared time error between different bounces
            t = np.arange(r) * 3
            cross = np.outer(self.shared_t, self.shared_t)
            np.fill_diagonal(cross, 0.0)
            S[np.ix_(t, t)] += cross
        S[3 * r:, 3 * r:] = np.diag(self.global_var)
        return S

    def joint_covariance(self, max_samples: int = 4000) -> NDArray[np.float64]:
        """Covariance of all samples' states jointly, shape (6N, 6N).

        Row ``6 i + c`` is component ``c`` of sample ``i``. Samples of flights that share a
        bounce, and all samples when a global parameter is uncertain, are correlated.

        Raises
        ------
        ValueError
            When N exceeds ``max_samples`` (the matrix is dense); take a subset first.
        """
        if len(self.index) > max_samples:
            raise ValueError(f"{len(self.index)} samples exceed max_samples={max_samples}; "
                             "select a subset with subset()")
        J = self.dense()
        return J @ self.parameter_covariance() @ J.T

    def subset(self, rows: ArrayLike) -> SampleJacobian:
        """The Jacobian of the samples ``rows`` only."""
        rows = np.asarray(rows)
        return SampleJacobian(self.local[rows], self.index[rows], self.bounce_cov,
                              self.global_var, self.global_names, self.shared_t)


def draw_parameters(
    theta: NDArray[np.float64], jac: SampleJacobian, n_draws: int, rng: np.random.Generator
) -> NDArray[np.float64]:
    """Monte Carlo draws of the parameter vector, shape (n_draws, 3R + K).

    Each bounce's ``(t, x, y)`` is drawn once per draw, so flights sharing a bounce see the same
    perturbation of it; the global parameters likewise, and the bounce times' shared error.
    """
    r, k = len(jac.bounce_cov), len(jac.global_var)
    shared = np.zeros(r) if jac.shared_t is None else jac.shared_t
    own = jac.bounce_cov.copy()
    own[:, 0, 0] -= shared**2  # the shared part is drawn once for all bounces, below
    L = np.stack([_sqrt_psd(c) for c in own]) if r else np.zeros((0, 3, 3))
    z = rng.standard_normal((n_draws, r, 3))
    bounce = np.einsum("rij,mrj->mri", L, z)
    bounce[:, :, 0] += rng.standard_normal((n_draws, 1)) * shared
    bounce = bounce.reshape(n_draws, 3 * r)
    glob = rng.standard_normal((n_draws, k)) * np.sqrt(jac.global_var)
    return theta[None, :] + np.concatenate([bounce, glob], axis=1)


def _sqrt_psd(c: NDArray[np.float64]) -> NDArray[np.float64]:
    w, V = np.linalg.eigh(c)
    return V * np.sqrt(np.clip(w, 0.0, None))


@dataclass(frozen=True)
class MonteCarloCheck:
    """How well the propagated σ agree with a Monte Carlo over the measured parameters.

    Attributes
    ----------
    draws : int
        Number of draws.
    samples : int
        Number of truth samples compared (a subset of at most a few thousand).
    max_rel_sigma_diff : float
        Largest ``|σ_mc / σ_lin − 1|`` over samples and components (components whose σ is
        below 1e-12 of the largest are left out).
    median_rel_sigma_diff : float
        Its median.
    max_corr_diff : float
        Largest absolute difference between the propagated and the Monte Carlo correlation
        matrices of all state components of up to 100 evenly spaced samples (NaN without
        ``cov_lin``). This is where a bounce shared by two flights, or a global parameter,
        shows: treating flights as independent gets those correlations wrong.
    expected_rel_noise : float
        The Monte Carlo's own relative noise on a σ, about ``1/sqrt(2 draws)``.
    """

    draws: int
    samples: int
    max_rel_sigma_diff: float
    median_rel_sigma_diff: float
    max_corr_diff: float
    expected_rel_noise: float

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def compare_monte_carlo(
    sigma_lin: NDArray[np.float64],
    states_mc: NDArray[np.float64],
    cov_lin: NDArray[np.float64] | None = None,
) -> MonteCarloCheck:
    """Compare propagated σ (N, 6) with Monte Carlo states (draws, N, 6).

    ``cov_lin`` (6N, 6N), when given, is compared with the Monte Carlo covariance as
    correlation matrices over up to 100 evenly spaced samples.
    """
    draws = states_mc.shape[0]
    sigma_mc = states_mc.std(axis=0, ddof=1)
    scale = sigma_lin.max() if sigma_lin.size else 0.0
    keep = sigma_lin > 1e-12 * max(scale, 1e-300)
    rel = np.abs(sigma_mc[keep] / sigma_lin[keep] - 1.0)
    max_corr = float("nan")
    if cov_lin is not None and keep.any():
        picked = np.unique(np.linspace(0, states_mc.shape[1] - 1, 100).round().astype(int))
        comps = (picked[:, None] * 6 + np.arange(6)).ravel()
        comps = comps[keep.ravel()[comps]]
        corr_mc = np.corrcoef(states_mc.reshape(draws, -1)[:, comps], rowvar=False)
        c = cov_lin[np.ix_(comps, comps)]
        d = np.sqrt(np.diag(c))
        corr_lin = c / np.outer(d, d)
        max_corr = float(np.max(np.abs(corr_lin - corr_mc)))
    return MonteCarloCheck(
        draws=int(draws), samples=int(states_mc.shape[1]),
        max_rel_sigma_diff=float(rel.max()) if rel.size else 0.0,
        median_rel_sigma_diff=float(np.median(rel)) if rel.size else 0.0,
        max_corr_diff=max_corr, expected_rel_noise=float(1.0 / np.sqrt(2.0 * draws)),
    )
