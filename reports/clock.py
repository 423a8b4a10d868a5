r"""The tracker's clock offset to the truth: given, or estimated by least squares.

Truth clock = tracker clock + offset :math:`\delta`. The estimate is

.. math::

    \hat\delta = \arg\min_\delta \frac{1}{N_\delta}\sum_i \|\vec p_i - \vec x(t_i+\delta)\|^2

over a search window: a grid at half the tracker's frame interval, then Brent's method
between the grid neighbours of the best grid point, on the samples that stay inside a flight
over that whole bracket (a mean over a set that changes with the offset is biased), then
Gauss–Newton steps on every sample. Its standard error is that of the Gauss–Newton
linearisation :math:`\hat\delta - \delta \approx \sum_i \vec v_i\cdot\vec r_i / \sum_i\|\vec v_i\|^2`:
the throw-clustered sandwich (samples within a throw are correlated; with the small-sample
factor :math:`G/(G-1)` for G throws) or the i.i.d. one, whichever is larger.

When no offset in the window puts samples in a flight — a tracker on another clock, such as
Unix or ROS epoch seconds (t ≈ 1.7e9) — the window is first re-centred by a **coarse
alignment of the time spans** (:func:`coarse_offset`): the run and the truth are binned on a
common 10 ms grid over their whole spans and the mean squared position difference over the
bins where both have a position (the truth only inside its flights) is computed for every lag
at once by FFT correlations; the lag with the smallest mean, among those overlapping at least
half as many bins as the best overlap, centres the search. The fine estimate then runs on the
tracker's times moved by that lag (small numbers: no precision is lost to the epoch), and the
lag is added back.

The truth is any :class:`estimate.truth_model.Truth`, always evaluated as a flight
(``exact=False``), never matched to samples.

References
----------
.. [1] R. P. Brent, *Algorithms for Minimization without Derivatives*, Prentice-Hall, 1973,
   ch. 5 (the bounded scalar minimiser).
.. [2] H. White, "A heteroskedasticity-consistent covariance matrix estimator and a direct
   test for heteroskedasticity", *Econometrica* 48(4), 817-838, 1980 (the sandwich).
.. [3] K.-Y. Liang and S. L. Zeger, "Longitudinal data analysis using generalized linear
   models", *Biometrika* 73(1), 13-22, 1986 (clustered sandwich).
.. [4] A. C. Cameron and D. L. Miller, "A practitioner's guide to cluster-robust inference",
   *Journal of Human Resources* 50(2), 317-372, 2015 (the G/(G-1) correction).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize_scalar
from scipy.signal import fftconvolve

from estimate.truth_model import Truth
from reports.errors import AssociationError

MAX_BRACKET_MOVES = 10
GRID_SEARCH_SAMPLES = 20000
"""At most about this many tracker samples are used by the offset's coarse grid search."""


@dataclass(frozen=True)
class OffsetEstimate:
    """A tracker clock offset (truth clock = tracker clock + ``offset_s``).

    Attributes
    ----------
    offset_s : float
    se_s : float
        Standard error; 0 for a given offset.
    method : str
        ``"given"``, or how ``se_s`` was computed.
    window_s : tuple of float
        The search window (given offsets: the offset twice).
    n_used : int
        Tracker samples in flight at ``offset_s``.
    rms_m : float
        RMS position error at ``offset_s``.
    """

    offset_s: float
    se_s: float
    method: str
    window_s: tuple[float, float]
    n_used: int
    rms_m: float
    coarse_s: float = 0.0
    """The coarse alignment of the spans the window was centred on (0 when not needed)."""


COARSE_BIN_S = 0.01
"""Bin width of the coarse alignment of the spans, seconds."""

COARSE_MAX_CONTRAST = 0.5
"""The coarse alignment's best lag must have a mean squared distance at most this fraction of
the median over all lags; a flatter curve (a run unlike the truth, or one with errors of a
metre per axis) is no match, and the user is asked for ``--time-offset``."""

COARSE_MAX_BINS = 2_000_000
"""The coarse alignment refuses spans longer than this many bins (5.5 h at 10 ms)."""

REFINE_SAMPLES = 50_000
"""Brent's refinement of the clock offset runs on at most about this many samples."""

GAUSS_NEWTON_STEPS = 3
"""Full-sample Gauss-Newton passes after the refinement."""


def _cost(truth: Truth, t_s, pos_g, delta: float, min_n: int) -> float:
    at = truth.evaluate(t_s + delta, exact=False)
    n = int(at.in_flight.sum())
    if n < min_n:
        return np.inf
    e = pos_g[at.in_flight] - at.position_m[at.in_flight]
    return float(np.einsum("ij,ij->", e, e) / n)


def _in_flight(truth: Truth, t_truth_s) -> NDArray[np.bool_]:
    return truth.evaluate(t_truth_s, exact=False).in_flight


def refine_offset(
    truth: Truth,
    t_s: NDArray[np.float64],
    position_g_m: NDArray[np.float64],
    start_s: float,
    step_s: float,
    window_s: tuple[float, float],
    min_samples: int = 10,
) -> float:
    """Brent's method in ``start ± 2 steps``, the bracket moved until the optimum is inside.

    The cost is the mean squared position error over a *fixed* set of samples: those inside a
    flight over the whole bracket. A mean over a set that changes with the offset favours
    offsets that push the noisiest samples (a throw's far start) out of every flight — a bias
    of several ms, enough to put a coarse grid's best point steps away from the optimum.
    """
    delta = start_s
    w_lo, w_hi = window_s
    for _ in range(MAX_BRACKET_MOVES):
        lo, hi = max(delta - 2 * step_s, w_lo), min(delta + 2 * step_s, w_hi)
        keep = _in_flight(truth, t_s + lo) & _in_flight(truth, t_s + hi)
        if keep.sum() < min_samples:
            break
        t_fix, pos_fix = t_s[keep], position_g_m[keep]
        res = minimize_scalar(
            lambda d, t_fix=t_fix, pos_fix=pos_fix: _cost(truth, t_fix, pos_fix, d, min_samples),
            bounds=(lo, hi), method="bounded", options={"xatol": 1e-6},
        )
        if not np.isfinite(res.fun):
            break
        delta = float(res.x)
        low_edge = delta - lo < 0.05 * step_s and lo > w_lo
        high_edge = hi - delta < 0.05 * step_s and hi < w_hi
        if not (low_edge or high_edge):
            break
    return delta


def estimate_offset(
    truth: Truth,
    t_s: NDArray[np.float64],
    position_g_m: NDArray[np.float64],
    *,
    centre_s: float = 0.0,
    half_window_s: float = 0.5,
    min_samples: int = 10,
) -> OffsetEstimate:
    """Estimate the tracker's clock offset by least squares over a search window, re-centred
    by :func:`coarse_offset` when no offset in it puts samples in a flight.

    Parameters and errors as :func:`estimate_in_window`.
    """
    try:
        return estimate_in_window(truth, t_s, position_g_m, centre_s=centre_s,
                                  half_window_s=half_window_s, min_samples=min_samples)
    except AssociationError as exc:
        coarse = coarse_offset(truth, t_s, position_g_m, min_samples=min_samples)
        if coarse is None:
            raise exc from None
    # t + coarse is exact in floating point (two numbers of one magnitude, opposite signs)
    fine = estimate_in_window(truth, np.asarray(t_s, np.float64) + coarse, position_g_m,
                              centre_s=0.0, half_window_s=half_window_s, min_samples=min_samples)
    return replace(fine, offset_s=coarse + fine.offset_s, coarse_s=coarse,
                   window_s=(coarse + fine.window_s[0], coarse + fine.window_s[1]))


def _binned(t_s: NDArray[np.float64], pos: NDArray[np.float64], t0: float, n: int):
    """Mean position per bin of :data:`COARSE_BIN_S` from ``t0`` and which bins have one."""
    k = np.floor((t_s - t0) / COARSE_BIN_S).astype(np.int64)
    ok = (k >= 0) & (k < n) & np.isfinite(pos).all(axis=1)
    count = np.bincount(k[ok], minlength=n).astype(np.float64)
    sums = np.stack([np.bincount(k[ok], weights=pos[ok, i], minlength=n) for i in range(3)], 1)
    have = count > 0
    mean = np.where(have[:, None], sums / np.where(have, count, 1.0)[:, None], 0.0)
    return mean, have.astype(np.float64)


def coarse_offset(truth: Truth, t_s: NDArray[np.float64], position_g_m: NDArray[np.float64],
                  *, min_samples: int = 10) -> float | None:
    """The lag between the run's and the truth's spans that best overlays their positions.

    Both are binned at :data:`COARSE_BIN_S` over their spans; for a lag of k bins the mean
    squared position difference over the bins both have is
    ``(Σ m_r|p_r|² m_t + Σ m_r m_t|p_t|² − 2 Σ m_r p_r·m_t p_t) / Σ m_r m_t``, each sum a
    correlation computed for every k at once by FFT. Lags overlapping fewer than half the best
    overlap's bins (or ``min_samples``) are not considered.

    Returns
    -------
    float or None
        Truth clock − tracker clock (seconds, to within a bin), or None when nothing overlaps,
        no lag stands out (:data:`COARSE_MAX_CONTRAST`) or a span is longer than
        :data:`COARSE_MAX_BINS` bins.
    """
    t_s = np.asarray(t_s, dtype=np.float64)
    pos = np.asarray(position_g_m, dtype=np.float64)
    s0, s1 = truth.span_s
    r0 = float(t_s[0])
    n_r = int(np.ceil((float(t_s[-1]) - r0) / COARSE_BIN_S)) + 1
    n_t = int(np.ceil((s1 - s0) / COARSE_BIN_S)) + 1
    if max(n_r, n_t) > COARSE_MAX_BINS:
        return None
    a, ma = _binned(t_s, pos, r0, n_r)
    at = truth.evaluate(s0 + (np.arange(n_t) + 0.5) * COARSE_BIN_S, exact=False)
    mb = at.in_flight.astype(np.float64)
    b = np.where(at.in_flight[:, None], at.position_m, 0.0)

    def corr(x, y):  # c[k + n_r - 1] = sum_i x[i] y[i + k]
        return fftconvolve(y, x[::-1], mode="full")

    count = np.rint(corr(ma, mb))
    ssd = corr(ma * np.sum(a**2, axis=1), mb) + corr(ma, mb * np.sum(b**2, axis=1))
    ssd -= 2 * sum(corr(a[:, i], b[:, i]) for i in range(3))
    need = max(float(min_samples), 0.5 * float(count.max()))
    if not count.max() >= min_samples:
        return None
    cost = np.where(count >= need, ssd / np.maximum(count, 1.0), np.inf)
    best = int(np.argmin(cost))
    if not cost[best] <= COARSE_MAX_CONTRAST * float(np.median(cost[np.isfinite(cost)])):
        return None
    return s0 - r0 + (best - (n_r - 1)) * COARSE_BIN_S


def estimate_in_window(
    truth: Truth,
    t_s: NDArray[np.float64],
    position_g_m: NDArray[np.float64],
    *,
    centre_s: float = 0.0,
    half_window_s: float = 0.5,
    min_samples: int = 10,
) -> OffsetEstimate:
    """Estimate the tracker's clock offset by least squares over a search window.

    Parameters
    ----------
    truth : estimate.truth_model.Truth
        Evaluated with ``exact=False`` (the flight, never a sample match); pass
        :meth:`~estimate.truth_model.Truth.for_search` of it for speed.
    t_s : ndarray, shape (N,)
        The tracker's timestamps (its clock).
    position_g_m : ndarray, shape (N, 3)
        The tracker's positions in frame G.
    centre_s, half_window_s : float
        Search ``[centre - half, centre + half]``.
    min_samples : int
        Offsets leaving fewer tracker samples in flight are not considered.

    Raises
    ------
    AssociationError
        No offset in the window puts ``min_samples`` samples in flight.
    """
    t_s = np.asarray(t_s, dtype=np.float64)
    pos = np.asarray(position_g_m, dtype=np.float64)
    step = min(0.5 * float(np.median(np.diff(t_s))), half_window_s / 10.0)
    step = max(step, half_window_s / 100.0)  # at most ~200 grid points
    grid = np.arange(centre_s - half_window_s, centre_s + half_window_s + 0.5 * step, step)
    # the coarse grid only has to find the basin: an even subset of a long run is enough
    sub = slice(None, None, max(1, len(t_s) // GRID_SEARCH_SAMPLES))
    costs = np.array([_cost(truth, t_s[sub], pos[sub], d, min(min_samples, len(t_s[sub])))
                      for d in grid])
    if not np.isfinite(costs).any():
        raise AssociationError(
            f"no clock offset within {centre_s:+.3g} ± {half_window_s:.3g} s puts "
            f"{min_samples} tracker samples inside a flight (no overlap in time), and no "
            "alignment of the run's and the truth's time spans matches their positions; give "
            "the approximate offset with --time-offset"
        )
    i = int(np.nanargmin(costs))
    # Brent's method on an even subset (each cost evaluation is a full pass), then Gauss-Newton
    # steps on every sample: r(d) = p_est - p_true(t + d) has dr/dd = -v_true, so
    # d <- d + sum(v . r) / sum(v . v) reaches the all-sample optimum in one or two passes.
    sub = slice(None, None, max(1, len(t_s) // REFINE_SAMPLES))
    delta = refine_offset(truth, t_s[sub], pos[sub], float(grid[i]), step,
                          (float(grid[0]), float(grid[-1])), min(min_samples, len(t_s[sub])))
    delta = _gauss_newton(truth, t_s, pos, delta, (float(grid[0]), float(grid[-1])))
    return _offset_estimate(truth, t_s, pos, delta, (float(grid[0]), float(grid[-1])))


def _gauss_newton(truth: Truth, t_s: NDArray[np.float64], pos: NDArray[np.float64],
                  delta: float, window_s: tuple[float, float]) -> float:
    """Up to :data:`GAUSS_NEWTON_STEPS` full-sample steps ``d += sum(v.r) / sum(v.v)``."""
    for _ in range(GAUSS_NEWTON_STEPS):
        at = truth.evaluate(t_s + delta, exact=False)
        m = at.in_flight
        v = at.velocity_mps[m]
        vv = float(np.einsum("ij,ij->", v, v))
        if not vv > 0:
            break
        step_gn = float(np.einsum("ij,ij->", v, pos[m] - at.position_m[m])) / vv
        delta = float(np.clip(delta + step_gn, window_s[0], window_s[1]))
        if abs(step_gn) < 1e-9:
            break
    return delta


def _offset_estimate(truth: Truth, t_s: NDArray[np.float64], pos: NDArray[np.float64],
                     delta: float, window_s: tuple[float, float]) -> OffsetEstimate:
    """The estimate at ``delta`` with its standard error: the i.i.d. Gauss-Newton one, or the
    throw-clustered sandwich (White 1980, Liang & Zeger 1986) with Cameron & Miller's (2015)
    G/(G-1) factor when larger (the module's References)."""
    at = truth.evaluate(t_s + delta, exact=False)
    m = at.in_flight
    r = pos[m] - at.position_m[m]
    v = at.velocity_mps[m]
    vv = float(np.einsum("ij,ij->", v, v))
    n = int(m.sum())
    rss = float(np.einsum("ij,ij->", r, r))
    var_iid = rss / max(3 * n - 1, 1) / vv if vv > 0 else np.inf
    throws, inv = np.unique(at.throw[m], return_inverse=True)
    method = "i.i.d. Gauss-Newton"
    var = var_iid
    if len(throws) >= 2:
        s_c = np.bincount(inv, weights=np.einsum("ij,ij->i", v, r))
        var_cl = len(throws) / (len(throws) - 1) * float(np.sum(s_c**2)) / vv**2
        if var_cl > var_iid:
            var, method = var_cl, f"throw-clustered sandwich ({len(throws)} throws)"
    return OffsetEstimate(
        offset_s=delta, se_s=float(np.sqrt(var)), method=method,
        window_s=window_s, n_used=n, rms_m=float(np.sqrt(rss / n)),
    )


def given_offset(offset_s: float) -> OffsetEstimate:
    """An offset the user gave (no uncertainty is claimed for it)."""
    return OffsetEstimate(offset_s, 0.0, "given", (offset_s, offset_s), 0, float("nan"))
