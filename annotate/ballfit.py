r"""The ball's centre and radius by fitting an image model of the blurred, shaded ball to its
chroma score (a few Gauss-Newton steps in the detection's window).

The soft mask's moments (:mod:`annotate.ball`) weigh each chroma sample by a clipped
chromaticity: where the ball's chroma edge is softened by the 4:2:0 subsampling, H.264's
quantisation and the motion blur, the clipping levels cut that edge at heights that depend
on the ball's shading there, on the floor's brightness under it (through the luma of the
ratio) and on the blur, so the centre scatters by ~0.35 px per frame and each contact,
where the shadow is close, has its own bias. Here the chroma *score* itself is modelled:

.. math::

    s(\mathbf p) = b_0 + \frac1N \sum_{k=1}^{N} \Phi\!\Big(\frac{r - \lVert \mathbf p -
    \mathbf c - \tau_k \mathbf d \rVert}{\sigma}\Big)\,
    A\big((\mathbf p - \mathbf c - \tau_k \mathbf d) / r\big),
    \qquad \tau_k = \frac{k - 1/2}{N} - \frac12

a disc of radius r swept along the blur segment **d** over the exposure (N instants), its
outline blurred by a Gaussian of ``EDGE_SIGMA_PX`` (the chroma's own edge spread), its
chroma amplitude shaded as a Lambertian sphere under a distant light and ambient light,
:math:`A(X, Y) = a_0 + a_1 X + a_2 Y + a_3 (1 - X^2 - Y^2)` (the normal's components, the
last to second order), and a constant :math:`b_0` for the background's residual. A shadow
darkens the floor without moving its chroma toward the ball's, so it is not in the model and
does not pull it. Chroma is linear in the composited colours (the ball's coverage), which
the chromaticity ratio is not, so the model needs no luma. Parameters: the centre
**c**, r and **d** (nonlinear, Gauss-Newton with the analytic Jacobian) and
:math:`b_0, a_0 \ldots a_3` (linear, in the same steps).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

EDGE_SIGMA_PX = 1.75
"""Gaussian edge spread of the ball's chroma, luma px."""

EDGE_LOGISTIC = 1.702
"""Slope of the logistic edge profile, per edge sigma (1.702: the logistic closest to the
normal cdf)."""

BAND_SIGMAS = 3.0
"""How far outside the starting outline samples are fitted, edge sigmas (+2 px for the
start's own error)."""

N_LIN = 7
"""Linear parameters: the background b0 and the shading's quadratic a0 .. a5."""

MAX_ITER = 2
"""Gauss-Newton steps (from the moments' start the centre moves < 1e-3 px after three)."""


@dataclass(frozen=True)
class DiscFit:
    """A fitted ball image: centre and blur vector in luma px, radius, residual rms, ok."""

    u_px: float
    v_px: float
    radius_px: float
    blur_u_px: float
    blur_v_px: float
    rms: float
    ok: bool


def _edge(z: NDArray) -> tuple[NDArray, NDArray]:
    """The edge profile (a logistic of slope matched to the normal cdf at 0, within 0.01
    of it) and its derivative, at ``z`` edge sigmas inside the outline."""
    m = 1.0 / (1.0 + np.exp(-EDGE_LOGISTIC * z))
    return m, EDGE_LOGISTIC * m * (1.0 - m)


def n_instants(blur_px: float, sigma_px: float = EDGE_SIGMA_PX) -> int:
    """Instants over the blur segment, at most two edge sigmas apart (the sum of the
    instants' blurred outlines then ripples by ~1 % along the motion), 3 to 12."""
    return int(np.clip(np.ceil(blur_px / (2.0 * sigma_px)) + 1, 3, 12))


def model_and_jacobian(pu: NDArray, pv: NDArray, q: NDArray, lin: NDArray, sigma: float,
                       n: int) -> tuple[NDArray, NDArray]:
    """The model at sample positions ``(pu, pv)`` and its Jacobian ``(npix, 5 + N_LIN)``.

    ``q`` = (cu, cv, r, du, dv), ``lin`` = (b0, a0 .. a5); Jacobian columns in that order
    (the module docstring's model). All N instants at once, ``(N, npix)`` arrays.
    """
    cu, cv, r, du, dv = q
    b0, a0, a1, a2, a3, a4, a5 = lin
    tau = ((np.arange(n) + 0.5) / n - 0.5)[:, None]
    dx = pu[None, :] - (cu + tau * du)
    dy = pv[None, :] - (cv + tau * dv)
    rho = np.sqrt(dx * dx + dy * dy) + 1e-9
    m, dens = _edge((r - rho) / sigma)
    X, Y = dx / r, dy / r
    XX, YY, XY = X * X, Y * Y, X * Y
    G = a0 + a1 * X + a2 * Y + a3 * XX + a4 * YY + a5 * XY
    gx = a1 + 2.0 * a3 * X + a5 * Y
    gy = a2 + 2.0 * a4 * Y + a5 * X
    e = dens * G / sigma
    d_cu = e * dx / rho - m * gx / r
    d_cv = e * dy / rho - m * gy / r
    jac = np.empty((pu.size, 5 + N_LIN))
    jac[:, 5] = 1.0
    for j, col in enumerate((d_cu, d_cv, e - m * (gx * X + gy * Y) / r, tau * d_cu,
                             tau * d_cv, None, m, m * X, m * Y, m * XX, m * YY, m * XY)):
        if col is not None:
            np.mean(col, axis=0, out=jac[:, j])
    model = b0 + jac[:, 6:] @ lin[1:]
    return model, jac


def _segment_distance(pu: NDArray, pv: NDArray, q: NDArray) -> NDArray:
    """Distance of the points from the centre's path over the exposure (segment c -+ d/2)."""
    cu, cv, _, du, dv = q
    ax, ay = pu - cu, pv - cv
    dd = du * du + dv * dv
    t = np.clip((ax * du + ay * dv) / dd, -0.5, 0.5) if dd > 1e-12 else 0.0
    return np.hypot(ax - t * du, ay - t * dv)


def fit_disc(score: NDArray, origin_px: tuple[float, float], start: tuple[float, ...],
             sigma_px: float = EDGE_SIGMA_PX, iters: int = MAX_ITER) -> DiscFit:
    """Fit the blurred, shaded disc to a chroma score window.

    Parameters
    ----------
    score : ndarray (h, w)
        The ball score of the window's chroma samples.
    origin_px : (float, float)
        Luma position of the window's sample (0, 0) (chroma index times 2 plus the siting).
    start : (u, v, r, du, dv)
        Starting centre, radius and blur vector, luma px (the soft mask's moments).
    """
    h, w = score.shape
    pu = (origin_px[0] + 2.0 * np.arange(w, dtype=np.float64))[None, :].repeat(h, 0).ravel()
    pv = (origin_px[1] + 2.0 * np.arange(h, dtype=np.float64))[:, None].repeat(w, 1).ravel()
    q = np.asarray(start, dtype=np.float64).copy()
    # Only the samples on and inside the blurred outline: farther out the model is the
    # constant b0.
    near = _segment_distance(pu, pv, q) - q[2] < BAND_SIGMAS * sigma_px + 2.0
    # Every other sample, in a checkerboard: the compressed chroma's errors are correlated
    # over neighbouring samples, so the rest adds cost and little information (measured:
    # the centres move by < 0.01 px rms).
    near &= ((np.arange(h)[:, None] + np.arange(w)[None, :]) % 2 == 0).ravel()
    pu, pv = pu[near], pv[near]
    s = score.astype(np.float64).ravel()[near]
    n = n_instants(float(np.hypot(q[3], q[4])), sigma_px)
    # The model is linear in (b0, a0..a3): start them at their least-squares values.
    _, jac = model_and_jacobian(pu, pv, q, np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]), sigma_px, n)
    lin = np.linalg.lstsq(jac[:, 5:], s, rcond=None)[0]
    rms = np.inf
    for _ in range(iters):
        model, jac = model_and_jacobian(pu, pv, q, lin, sigma_px, n)
        res = s - model
        rms = float(np.sqrt(np.mean(res * res)))
        jtj = jac.T @ jac
        jtj[np.diag_indices(5 + N_LIN)] *= 1.0 + 1e-6
        try:
            step = np.linalg.solve(jtj, jac.T @ res)
        except np.linalg.LinAlgError:
            return DiscFit(*start[:3], *start[3:5], rms, False)
        step[:5] = np.clip(step[:5], -3.0, 3.0)
        q += step[:5]
        lin += step[5:]
        q[2] = max(q[2], 1.0)
        if np.abs(step[:3]).max() < 1e-3:
            break
    ok = bool(np.all(np.isfinite(q)) and abs(q[0] - start[0]) < 0.5 * start[2]
              and abs(q[1] - start[1]) < 0.5 * start[2] and 0.5 * start[2] < q[2] < 2 * start[2])
    return DiscFit(float(q[0]), float(q[1]), float(q[2]), float(q[3]), float(q[4]), rms, ok)
