r"""The ball's centre and radius by fitting an image model of the blurred, shaded ball to its
chroma score (one Gauss-Newton step in the detection's window).

The soft mask's moments (:mod:`annotate.ball`) weigh each chroma sample by a clipped
chromaticity: where the ball's chroma edge is softened by the 4:2:0 subsampling, H.264's
quantisation and the motion blur, the clipping levels cut that edge at heights that depend
on the ball's shading there, on the floor's brightness under it (through the luma of the
ratio) and on the blur, so the centre scatters by ~0.35 px per frame on the simulated 1080p
footage and each contact has its own bias of ~0.25 px. Here the chroma *score* itself (the
chroma's shift toward the ball's colour, :meth:`annotate.ball.BallDetector._score`) is
modelled:

.. math::

    s(\mathbf p) = b_0 + \frac1N \sum_{k=1}^{N} E\!\Big(\frac{r - \lVert \mathbf w_k
    \rVert}{\sigma}\Big)\, A\big(\mathbf w_k / r\big), \qquad
    \mathbf w_k = \mathbf p - \mathbf c - \tau_k \mathbf d, \qquad
    \tau_k = \frac{k - 1/2}{N} - \frac12

a disc of radius r swept along the blur segment **d** over the exposure (N instants), its
outline softened by the edge profile E of width ``EDGE_SIGMA_PX`` (the chroma's own edge
spread: subsampling, compression, the pixels' footprint), its chroma amplitude shaded,
:math:`A(X, Y) = a_0 + a_1 X + a_2 Y + a_3 X^2 + a_4 Y^2 + a_5 XY` (the ball's shading in
its own coordinates: a Lambertian sphere under a distant light and ambient light, to second
order in the normal's image components; a specular highlight adds luma, not chroma), and a
constant :math:`b_0` for the background's residual. A shadow darkens the floor without
moving its chroma toward the ball's, so it is not in the model and does not pull it. The
chroma of a pixel is linear in the ball's coverage of it, which the chromaticity ratio is not,
so the model needs no luma. Parameters: **c**, r and **d** (nonlinear) and
:math:`b_0, a_0 \ldots a_5` (linear, started at their least-squares values), all in the same
Gauss-Newton step with the analytic Jacobian, started from the moments (centre, radius, the
raw matte's major axis for **d**).
"""

# Symbols of the model: the disc's coordinates X, Y, the shading G (STYLE.md 6).
# ruff: noqa: N806

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

EDGE_SIGMA_PX = 1.75
"""Width of the ball's chroma edge, luma px: the median of the width fitted as a free
parameter on the simulated 1080p footage (CRF 23; 10-90 % of frames 1.35-2.08 px). The centre
does not depend on it to first order (the edge is symmetric); the radius scales a little
with it, which the bounce fit's radius scale absorbs."""

EDGE_LOGISTIC = 1.702
"""Slope of the logistic edge profile per edge width (the logistic within 0.01 of the
normal cdf: one exponential per sample instead of an erf)."""

BAND_SIGMAS = 3.0
"""How far outside the starting outline samples are fitted, edge widths (+2 px for the
start's own error); farther out the model is the constant b0."""

N_Q = 5
"""Nonlinear parameters: the centre, the radius, the blur vector."""

N_LIN = 7
"""Linear parameters: the background b0 and the shading's a0 .. a5."""

MAX_ITER = 1
"""Gauss-Newton steps after the linear parameters' least-squares start: one, a one-step
estimator from the moments. Measured: refitting the 10 benchmark seeds' throws on the
centres, one step 1.08 ms / 1.21 mm (time / floor RMS) against 1.16 / 1.21 with two; the
shaded blurred test ball 0.26 against 0.39 px rms (the quadratic shading's mismatch with the
Lambertian's clipped crescent is what further steps converge to); a third of the cost."""


@dataclass(frozen=True)
class DiscFit:
    """A fitted ball image: centre, radius and blur vector (luma px), residual rms (score
    units) and whether the fit stayed near its start (else the moments are kept).

    ``shade_u``, ``shade_v``: the shading's gradient at the disc's centre over its value
    there, ``(a1, a2) / a0`` (per radius: the score's relative rise from the centre to the
    outline along u and v), which points to the ball's lit side in the image; NaN where the
    fit failed."""

    u_px: float
    v_px: float
    radius_px: float
    blur_u_px: float
    blur_v_px: float
    rms: float
    ok: bool
    shade_u: float = float("nan")
    shade_v: float = float("nan")


def _edge(z: NDArray) -> NDArray:
    """The edge profile at ``z`` edge widths inside the outline (its derivative,
    ``EDGE_LOGISTIC m (1 - m)``, is :func:`_jacobian`'s)."""
    return 1.0 / (1.0 + np.exp(-EDGE_LOGISTIC * z))


def n_instants(blur_px: float, sigma_px: float = EDGE_SIGMA_PX) -> int:
    """Instants over the blur segment, at most two edge widths apart (the sum of the instants'
    soft outlines then ripples by ~1 % along the motion), 3 to 12."""
    return min(max(math.ceil(blur_px / (2.0 * sigma_px)) + 1, 3), 12)


def _offsets(pu: NDArray, pv: NDArray, q: NDArray, n: int):
    """The instants' tau ``(n, 1)`` and each sample's offset from the centre at each instant
    (``(n, npix)`` each)."""
    tau = ((np.arange(n) + 0.5) / n - 0.5)[:, None]
    return tau, pu[None, :] - (q[0] + tau * q[3]), pv[None, :] - (q[1] + tau * q[4])


@dataclass(frozen=True)
class _Terms:
    """What the model's value and Jacobian share at one ``q``: the instants' tau ``(n, 1)``,
    the offsets ``dx``, ``dy`` and their norm ``rho`` ``(n, npix)``, the edge profile times
    the shading's monomials, ``mono`` ``(6, n, npix)`` = m (1, X, Y, X^2, Y^2, XY), and their
    means over the instants, the linear parameters' columns ``basis`` ``(npix, N_LIN)``."""

    tau: NDArray
    dx: NDArray
    dy: NDArray
    rho: NDArray
    mono: NDArray
    basis: NDArray


def _terms(pu: NDArray, pv: NDArray, q: NDArray, sigma: float, n: int) -> _Terms:
    """The shared terms at ``q`` (one offset, square root and exponential per sample and
    instant for both the value and the Jacobian)."""
    r = q[2]
    tau, dx, dy = _offsets(pu, pv, q, n)
    rho = np.sqrt(dx * dx + dy * dy)
    rho += 1e-9
    mono = np.empty((6, n, pu.size))
    mono[0] = _edge((r - rho) / sigma)
    X, Y = dx / r, dy / r
    np.multiply(mono[0], X, out=mono[1])
    np.multiply(mono[0], Y, out=mono[2])
    np.multiply(mono[1], X, out=mono[3])
    np.multiply(mono[2], Y, out=mono[4])
    np.multiply(mono[1], Y, out=mono[5])
    basis = np.empty((pu.size, N_LIN))
    basis[:, 0] = 1.0
    basis[:, 1:] = mono.sum(axis=1).T
    basis[:, 1:] /= n
    return _Terms(tau, dx, dy, rho, mono, basis)


def _jacobian(t: _Terms, q: NDArray, lin: NDArray, sigma: float) -> tuple[NDArray, NDArray]:
    """The model and its Jacobian ``(npix, N_Q + N_LIN)`` from the shared terms.

    The shading G and its gradient (gx, gy) enter only multiplied by the edge m, and m G,
    m gx, m gy are linear combinations of ``t.mono``: one matrix product for the three;
    the edge's derivative is ``EDGE_LOGISTIC m (1 - m)``, so the edge term
    ``dens G / sigma`` is ``EDGE_LOGISTIC (1 - m) (m G) / sigma``.
    """
    r = q[2]
    a0, a1, a2, a3, a4, a5 = lin[1:]
    coef = np.array([[a0, a1, a2, a3, a4, a5],
                     [a1 / r, 2.0 * a3 / r, a5 / r, 0.0, 0.0, 0.0],
                     [a2 / r, a5 / r, 2.0 * a4 / r, 0.0, 0.0, 0.0]])
    n, npix = t.dx.shape
    mg = (coef @ t.mono.reshape(6, -1)).reshape(3, n, npix)  # m G, m gx, m gy
    e = 1.0 - t.mono[0]
    e *= mg[0]
    e *= EDGE_LOGISTIC / sigma
    d = np.empty((3, n, npix))
    # d(model)/d(centre): the edge moves with it (e w / rho) and the shading too (m g).
    u = e / t.rho
    np.multiply(u, t.dx, out=d[0])
    d[0] -= mg[1]
    np.multiply(u, t.dy, out=d[1])
    d[1] -= mg[2]
    # d(model)/dr: the edge (e) and the shading's coordinates X = dx / r, Y = dy / r.
    np.multiply(t.dx, mg[1], out=d[2])
    mg[2] *= t.dy
    d[2] += mg[2]
    d[2] *= -1.0 / r
    d[2] += e
    jac = np.empty((npix, N_Q + N_LIN))
    jac[:, :3] = d.sum(axis=1).T
    jac[:, 3:N_Q] = (t.tau[:, 0] @ d[:2]).T
    jac[:, :N_Q] /= n
    jac[:, N_Q:] = t.basis
    return t.basis @ lin, jac


def shading_basis(pu: NDArray, pv: NDArray, q: NDArray, sigma: float, n: int) -> NDArray:
    """The model's columns ``(npix, N_LIN)`` for (b0, a0 .. a5) at ``q`` (it is linear in
    them)."""
    return _terms(pu, pv, q, sigma, n).basis


def model_and_jacobian(pu: NDArray, pv: NDArray, q: NDArray, lin: NDArray, sigma: float,
                       n: int) -> tuple[NDArray, NDArray]:
    """The model at sample positions ``(pu, pv)`` and its Jacobian ``(npix, N_Q + N_LIN)``.

    ``q`` = (cu, cv, r, du, dv), ``lin`` = (b0, a0 .. a5); Jacobian columns in that order
    (the module docstring's model, all N instants at once).
    """
    return _jacobian(_terms(pu, pv, q, sigma, n), q, lin, sigma)


def _segment_distance(pu: NDArray, pv: NDArray, q: NDArray) -> NDArray:
    """Distance of the points from the centre's path over the exposure (segment c -+ d/2)."""
    cu, cv, _, du, dv = q[:5]
    ax, ay = pu - cu, pv - cv
    dd = du * du + dv * dv
    if dd > 1e-12:
        t = ax * (du / dd)
        t += ay * (dv / dd)
        # np.clip's Python wrapper costs more than the two ufuncs on a window's samples.
        np.minimum(np.maximum(t, -0.5, out=t), 0.5, out=t)
        ax -= t * du
        ay -= t * dv
    return np.sqrt(ax * ax + ay * ay)


@lru_cache(maxsize=256)
def _checkerboard(h: int, w: int) -> tuple[NDArray, NDArray]:
    """Rows and columns ``(j, i)`` of the samples of an ``h x w`` window with i + j even,
    row by row (read-only: cached per window shape)."""
    jj, ii = np.nonzero((np.arange(h)[:, None] + np.arange(w)[None, :]) % 2 == 0)
    jj.flags.writeable = ii.flags.writeable = False
    return jj, ii


def _samples(score: NDArray, origin_px, q: NDArray, sigma_px: float):
    """Luma positions and scores of the samples fitted: inside the start's blurred outline
    and up to ``BAND_SIGMAS`` edge widths outside it, every other one in a checkerboard (the
    compressed chroma's errors are correlated over neighbouring samples: all of them cost
    twice as much for the same scatter and bias, to 0.003 px, on the simulated footage)."""
    jj, ii = _checkerboard(*score.shape)
    pu = origin_px[0] + 2.0 * ii
    pv = origin_px[1] + 2.0 * jj
    near = _segment_distance(pu, pv, q) - q[2] < BAND_SIGMAS * sigma_px + 2.0
    return pu[near], pv[near], score[jj[near], ii[near]].astype(np.float64)


def _linear_start(basis: NDArray, s: NDArray) -> NDArray:
    """The linear parameters' least-squares values by the normal equations (the basis is well
    conditioned: condition number 9-42 on the simulated footage, so its square loses nothing
    a float64 holds that matters; several times faster than an SVD on a few hundred rows);
    the SVD's minimum-norm solution when they are singular."""
    try:
        return np.linalg.solve(basis.T @ basis, basis.T @ s)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(basis, s, rcond=None)[0]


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

    Returns
    -------
    DiscFit
        ``ok`` is False when the fit failed or left its start by more than half the radius
        (or changed the radius by more than 2x): the caller keeps the moments.
    """
    q = np.asarray(start, dtype=np.float64)[:N_Q].copy()
    pu, pv, s = _samples(score, origin_px, q, sigma_px)
    if s.size < 4 * (N_Q + N_LIN):
        return DiscFit(*start[:5], np.inf, False)
    n = n_instants(math.hypot(q[3], q[4]), sigma_px)
    terms = _terms(pu, pv, q, sigma_px, n)
    lin = _linear_start(terms.basis, s)
    rms = np.inf
    for it in range(iters):
        if it:
            terms = _terms(pu, pv, q, sigma_px, n)
        model, jac = _jacobian(terms, q, lin, sigma_px)
        res = s - model
        rms = math.sqrt(float(res @ res) / res.size)
        jtj = jac.T @ jac
        jtj.flat[::N_Q + N_LIN + 1] *= 1.0 + 1e-6
        try:
            step = np.linalg.solve(jtj, jac.T @ res)
        except np.linalg.LinAlgError:
            return DiscFit(*start[:5], rms, False)
        q += np.minimum(np.maximum(step[:N_Q], -3.0), 3.0)
        lin += step[N_Q:]
        q[2] = max(q[2], 1.0)
    ok = bool(all(map(math.isfinite, q)) and abs(q[0] - start[0]) < 0.5 * start[2]
              and abs(q[1] - start[1]) < 0.5 * start[2] and 0.5 < q[2] / start[2] < 2.0)
    # The lit side: the shading's slope at the centre, relative to its level there (a ball
    # scoring zero or less at its centre has no meaningful level: no direction).
    a0 = float(lin[1])
    shade = ((float(lin[2]) / a0, float(lin[3]) / a0) if ok and a0 > 0
             else (math.nan, math.nan))
    return DiscFit(float(q[0]), float(q[1]), float(q[2]), float(q[3]), float(q[4]), rms, ok,
                   *shade)
