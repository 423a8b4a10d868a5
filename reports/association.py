r"""Associate a tracker's samples with the truth, and find its clock offset.

Association is never a nearest-sample match: the truth is *evaluated* at every tracker
timestamp :math:`t + \delta` (truth clock = tracker clock + offset :math:`\delta`).

From ``bounces.csv``
    The truth is the ballistic flight between consecutive bounces (eq. 10), evaluated
    exactly by :func:`estimate.truth.sample_truth` at the tracker's timestamps.

From ``truth.csv`` (samples, not flights)
    When every truth sample has a tracker sample at the same time (within
    :data:`EXACT_TOL_S`; what ``estimate truth --at run.csv`` writes), the truth samples
    are used as they are and a tracker sample without one is outside every flight
    (*exact* mode). Otherwise (a truth sampled at its own rate, *ballistic* mode) each flight
    is rebuilt from its samples: the tracker time is mapped to the truth sample of the same
    flight nearest in time, :math:`(t_j, \vec x_j, \vec v_j)`, and the drag-free flight
    through it is evaluated,

    .. math::

        \vec x(t) = \vec x_j + (t - t_j)\,\vec v_j - \tfrac{g}{2}(t - t_j)^2\,\vec e_z,\qquad
        \vec v(t) = \vec v_j - g\,(t - t_j)\,\vec e_z .

    For the drag-free truth of ``estimate`` this *is* the flight, exactly (every sample of
    a flight lies on one parabola, so propagating from any of them gives the same curve);
    with air drag the error is :math:`O(k\,|v|^2 h^2)` for a sample spacing :math:`h`, far
    below any tracker's error at 100 Hz and more. A flight covers its first to last sample
    widened by half its median sample spacing, and two flights of a throw meet at the bounce
    instant where their parabolas cross;
    tracker samples outside every flight are excluded and counted. The truth's σ is
    interpolated linearly in time between the two samples that bracket the tracker time
    in the same flight; the flight's Δv bound (eq. 12) is constant over the flight.

A ``truth.csv`` with a ``t_truth_s`` column (``estimate truth --at run.csv --time-offset S``
echoes the tracker's times in ``t_s``) is read on its truth clock, ``t_truth_s``.
Flights are told apart by the ``flight`` column when the file has it, else by the
vertical velocity jumping up (a bounce: in flight :math:`v_z` only decreases, with or
without drag) or a gap of more than three sample spacings.

The clock offset is either given or estimated by least squares,
:math:`\hat\delta = \arg\min_\delta \frac{1}{N_\delta}\sum_i \|\vec p_i - \vec x(t_i+\delta)\|^2`
over a search window (a grid at half the tracker's frame interval, then Brent's method
between the grid neighbours of the best grid point, on the samples that stay inside a flight
over that whole bracket — a mean over a set that changes with the offset is biased),
with the standard error of the Gauss–Newton linearisation
:math:`\hat\delta - \delta \approx \sum_i \vec v_i\cdot\vec r_i / \sum_i\|\vec v_i\|^2`:
the throw-clustered sandwich (samples within a throw are correlated) or the i.i.d. one,
whichever is larger.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy.optimize import minimize_scalar

from hitme.ballistics import G_STANDARD
from hitme.errors import HitmeError, InputError
from hitme.fileio import read_table
from hitme.schemas import TRUTH_COLUMNS
from reports.errors import AssociationError, TruthError

MAX_BRACKET_MOVES = 10
GRID_SEARCH_SAMPLES = 20000
"""At most about this many tracker samples are used by the offset's coarse grid search."""

EXACT_TOL_S = 1e-6
"""Two timestamps closer than this are the same instant (exact mode)."""

POSITION_COLUMNS = ["x_m", "y_m", "z_m"]
VELOCITY_COLUMNS = ["vx_mps", "vy_mps", "vz_mps"]
SIGMA_POSITION_COLUMNS = ["sigma_x_m", "sigma_y_m", "sigma_z_m"]
SIGMA_VELOCITY_COLUMNS = ["sigma_vx_mps", "sigma_vy_mps", "sigma_vz_mps"]
DELTA_V_COLUMN = "delta_v_bound_mps"
TRUTH_CLOCK_COLUMN = "t_truth_s"


@dataclass(frozen=True)
class TruthAtTimes:
    """The truth evaluated at query times; rows outside every flight are NaN.

    Attributes
    ----------
    in_flight : ndarray of bool, shape (N,)
    throw : ndarray of int, shape (N,)
        Throw id; -1 outside every flight.
    flight : ndarray of int, shape (N,)
        A flight index unique over the truth; -1 outside.
    position_m, velocity_mps, sigma_position_m, sigma_velocity_mps : ndarray, shape (N, 3)
        Frame G.
    delta_v_mps : ndarray, shape (N,)
        The eq.-12 bound of the flight (NaN when the truth does not give it).
    mode : str
        ``"bounces"``, ``"exact"`` or ``"ballistic"``.
    """

    in_flight: NDArray[np.bool_]
    throw: NDArray[np.int64]
    flight: NDArray[np.int64]
    position_m: NDArray[np.float64]
    velocity_mps: NDArray[np.float64]
    sigma_position_m: NDArray[np.float64]
    sigma_velocity_mps: NDArray[np.float64]
    delta_v_mps: NDArray[np.float64]
    mode: str


def _empty_at(n: int, mode: str) -> dict:
    nan3 = np.full((n, 3), np.nan)
    return dict(
        in_flight=np.zeros(n, bool), throw=np.full(n, -1, np.int64), flight=np.full(n, -1, np.int64),
        position_m=nan3, velocity_mps=nan3.copy(), sigma_position_m=nan3.copy(),
        sigma_velocity_mps=nan3.copy(), delta_v_mps=np.full(n, np.nan), mode=mode,
    )


@dataclass(frozen=True)
class SampledTruth:
    """A ``truth.csv``: samples of ballistic flights in frame G, sorted by time.

    Attributes
    ----------
    t_s : ndarray, shape (M,)
    throw, flight : ndarray of int, shape (M,)
        ``flight`` is a 0-based index unique over the file, contiguous in time.
    position_m, velocity_mps, sigma_position_m, sigma_velocity_mps : ndarray, shape (M, 3)
    delta_v_mps : ndarray, shape (M,)
    flight_start, flight_stop : ndarray of int, shape (K,)
        Index range ``[start, stop)`` of each flight.
    g : float
        Gravity used to propagate between samples, m/s^2.
    recorded_offset_s : float
        ``t_truth_s - t_s`` of a file written with a clock offset (NaN without ``t_truth_s``).
    extent_lo_s, extent_hi_s : ndarray, shape (K,)
        The time span each flight covers (computed on construction).
    """

    t_s: NDArray[np.float64]
    throw: NDArray[np.int64]
    flight: NDArray[np.int64]
    position_m: NDArray[np.float64]
    velocity_mps: NDArray[np.float64]
    sigma_position_m: NDArray[np.float64]
    sigma_velocity_mps: NDArray[np.float64]
    delta_v_mps: NDArray[np.float64]
    flight_start: NDArray[np.int64]
    flight_stop: NDArray[np.int64]
    g: float = G_STANDARD
    recorded_offset_s: float = float("nan")
    extent_lo_s: NDArray[np.float64] = field(init=False, repr=False)
    extent_hi_s: NDArray[np.float64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        lo, hi = self._extents()
        object.__setattr__(self, "extent_lo_s", lo)
        object.__setattr__(self, "extent_hi_s", hi)

    @classmethod
    def from_table(
        cls, table: pd.DataFrame, source: str = "truth", g: float = G_STANDARD
    ) -> SampledTruth:
        """Build from a table with :data:`hitme.schemas.TRUTH_COLUMNS` (``flight``,
        ``delta_v_bound_mps`` optional); validates it.

        Raises
        ------
        TruthError
            NaN, flights that overlap in time, duplicate times within a flight.
        """
        missing = [c for c in TRUTH_COLUMNS if c not in table.columns]
        if missing:
            raise TruthError(f"missing column(s) {', '.join(missing)}", source)
        if len(table) < 2:
            raise TruthError("needs at least 2 samples", source)
        numeric = [c for c in TRUTH_COLUMNS if c != "throw"]
        values = table[numeric].to_numpy(dtype=np.float64)
        if not np.isfinite(values).all():
            row = int(np.flatnonzero(~np.isfinite(values).all(axis=1))[0])
            raise TruthError(f"NaN or infinite value at data row {row + 1}", source)
        has_flight = "flight" in table.columns
        # `estimate truth --at run.csv --time-offset S` echoes the tracker's times in t_s and
        # puts the truth clock in t_truth_s: flights are functions of the truth clock.
        time_col = TRUTH_CLOCK_COLUMN if TRUTH_CLOCK_COLUMN in table.columns else "t_s"
        t_raw = pd.to_numeric(table[time_col], errors="coerce").to_numpy(dtype=np.float64)
        if not np.isfinite(t_raw).all():
            row = int(np.flatnonzero(~np.isfinite(t_raw))[0])
            raise TruthError(f"column {time_col} has a bad value at data row {row + 1}", source)
        recorded = (float(np.median(t_raw - table["t_s"].to_numpy(dtype=np.float64)))
                    if time_col == TRUTH_CLOCK_COLUMN else float("nan"))
        order = np.lexsort(
            (table["flight"].to_numpy() if has_flight else np.zeros(len(table)),
             table["throw"].to_numpy(), t_raw)
        )
        tab = table.iloc[order].reset_index(drop=True)
        t = t_raw[order]
        throw_codes, throw = np.unique(tab["throw"].to_numpy(), return_inverse=True)
        vel = tab[VELOCITY_COLUMNS].to_numpy(dtype=np.float64)
        if has_flight:
            _, key = np.unique(
                np.column_stack([throw, tab["flight"].to_numpy()]), axis=0, return_inverse=True
            )
            brk = np.flatnonzero(np.diff(key.ravel()) != 0) + 1
        else:
            dt = np.diff(t)
            med = np.median(dt[dt > 0]) if (dt > 0).any() else 1.0
            brk = np.flatnonzero(
                (np.diff(throw) != 0) | (np.diff(vel[:, 2]) > 1e-9) | (dt > 3.0 * med)
            ) + 1
        start = np.concatenate([[0], brk]).astype(np.int64)
        stop = np.concatenate([brk, [len(t)]]).astype(np.int64)
        flight = np.repeat(np.arange(len(start)), stop - start)
        if has_flight:
            seg_key = key.ravel()[start]
            if len(np.unique(seg_key)) != len(seg_key):
                raise TruthError(
                    "flights overlap in time (two throws at once?); one ball at a time expected",
                    source,
                )
        same = (np.diff(t) <= EXACT_TOL_S) & (np.diff(flight) == 0)
        if same.any():
            i = int(np.flatnonzero(same)[0])
            raise TruthError(f"duplicate time t_s = {t[i]:.6g} within one flight", source)
        delta_v = (
            tab[DELTA_V_COLUMN].to_numpy(dtype=np.float64)
            if DELTA_V_COLUMN in tab.columns else np.full(len(t), np.nan)
        )
        return cls(
            t_s=t, throw=throw_codes[throw].astype(np.int64), flight=flight.astype(np.int64),
            position_m=tab[POSITION_COLUMNS].to_numpy(dtype=np.float64), velocity_mps=vel,
            sigma_position_m=tab[SIGMA_POSITION_COLUMNS].to_numpy(dtype=np.float64),
            sigma_velocity_mps=tab[SIGMA_VELOCITY_COLUMNS].to_numpy(dtype=np.float64),
            delta_v_mps=delta_v, flight_start=start, flight_stop=stop, g=g,
            recorded_offset_s=recorded,
        )

    @property
    def span_s(self) -> tuple[float, float]:
        return float(self.t_s[0]), float(self.t_s[-1])

    def _extents(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        t, s, e = self.t_s, self.flight_start, self.flight_stop
        dt_all = np.diff(t)
        h_default = float(np.median(dt_all[dt_all > 0])) if (dt_all > 0).any() else 0.0
        h = np.full(len(s), h_default)
        multi = (e - s) >= 2
        if multi.any():
            # median spacing per flight, vectorised via a sort of (flight, dt)
            f_dt = self.flight[1:][np.diff(self.flight) == 0]
            dts = dt_all[np.diff(self.flight) == 0]
            order = np.lexsort((dts, f_dt))
            f_sorted, d_sorted = f_dt[order], dts[order]
            first = np.searchsorted(f_sorted, np.arange(len(s)))
            count = np.bincount(f_sorted, minlength=len(s))
            mid = first + (count - 1) // 2
            h[multi] = d_sorted[mid[multi]]
        lo = t[s] - 0.5 * h
        hi = t[e - 1] + 0.5 * h
        gap = t[s[1:]] - t[e[:-1] - 1]
        same_throw = self.throw[s[1:]] == self.throw[e[:-1] - 1]
        overlap = (hi[:-1] > lo[1:]) | (same_throw & (gap <= 1.5 * np.maximum(h[:-1], h[1:])))
        split = self._bounce_times(e[:-1] - 1, s[1:])
        hi[:-1][overlap] = split[overlap]
        lo[1:][overlap] = split[overlap]
        return lo, hi

    def _bounce_times(self, j: NDArray[np.int64], i: NDArray[np.int64]) -> NDArray[np.float64]:
        """Where flight k (its last sample ``j``) meets flight k + 1 (first sample ``i``).

        The two parabolas' heights differ by a *linear* function of time (the ``g t^2 / 2``
        terms cancel), so the bounce instant solves a linear equation, exactly for drag-free
        flights; the midpoint between the samples when that fails.
        """
        t, z, vz, g = self.t_s, self.position_m[:, 2], self.velocity_mps[:, 2], self.g
        tj, ti = t[j], t[i]
        coef = vz[j] - vz[i] + g * (tj - ti)
        const = z[j] - vz[j] * tj - 0.5 * g * tj**2 - z[i] + vz[i] * ti + 0.5 * g * ti**2
        with np.errstate(divide="ignore", invalid="ignore"):
            tb = -const / coef
        ok = np.isfinite(tb) & (tb >= tj) & (tb <= ti)
        return np.where(ok, tb, 0.5 * (tj + ti))

    def is_exact_for(self, t_query_s: NDArray[np.float64]) -> bool:
        """Whether every truth sample has a query time at the same instant."""
        q = np.asarray(t_query_s, dtype=np.float64)
        if len(q) == 0:
            return False
        j = np.clip(np.searchsorted(q, self.t_s), 0, len(q) - 1)
        d = np.minimum(np.abs(q[j] - self.t_s), np.abs(q[np.maximum(j - 1, 0)] - self.t_s))
        return bool((d <= EXACT_TOL_S).all())

    def evaluate(self, t_query_s: NDArray[np.float64], exact: bool | None = None) -> TruthAtTimes:
        """The truth at sorted query times (truth clock).

        Parameters
        ----------
        t_query_s : ndarray, shape (N,)
            Increasing.
        exact : bool, optional
            Force exact mode (``True``) or ballistic mode (``False``); detected by
            :meth:`is_exact_for` when omitted.
        """
        q = np.asarray(t_query_s, dtype=np.float64)
        if exact is None:
            exact = self.is_exact_for(q)
        out = _empty_at(len(q), "exact" if exact else "ballistic")
        t = self.t_s
        j = np.clip(np.searchsorted(t, q), 1, len(t) - 1)
        left, right = j - 1, j
        if exact:
            near = np.where(np.abs(q - t[left]) <= np.abs(t[right] - q), left, right)
            valid = np.abs(t[near] - q) <= EXACT_TOL_S
            k = near
            lo_idx = hi_idx = near
            w = np.zeros(len(q))
        else:
            lo_ext, hi_ext = self.extent_lo_s, self.extent_hi_s
            f = np.searchsorted(lo_ext, q, side="right") - 1
            valid = (f >= 0) & (q <= hi_ext[np.maximum(f, 0)])
            f = np.maximum(f, 0)
            first, last = self.flight_start[f], self.flight_stop[f] - 1
            lo_idx = np.clip(left, first, last)
            hi_idx = np.clip(right, first, last)
            k = np.where(np.abs(q - t[lo_idx]) <= np.abs(t[hi_idx] - q), lo_idx, hi_idx)
            span = t[hi_idx] - t[lo_idx]
            w = np.where(span > 0, np.clip((q - t[lo_idx]) / np.where(span > 0, span, 1), 0, 1), 0)
        idx = np.flatnonzero(valid)
        kk = k[idx]
        dt = (q[idx] - t[kk])[:, None]
        ez = np.array([0.0, 0.0, 1.0])
        out["in_flight"] = valid
        out["throw"][idx] = self.throw[kk]
        out["flight"][idx] = self.flight[kk]
        out["position_m"][idx] = (
            self.position_m[kk] + dt * self.velocity_mps[kk] - 0.5 * self.g * dt**2 * ez
        )
        out["velocity_mps"][idx] = self.velocity_mps[kk] - self.g * dt * ez
        wi = w[idx][:, None]
        a, b = lo_idx[idx], hi_idx[idx]
        out["sigma_position_m"][idx] = (1 - wi) * self.sigma_position_m[a] + wi * self.sigma_position_m[b]
        out["sigma_velocity_mps"][idx] = (
            (1 - wi) * self.sigma_velocity_mps[a] + wi * self.sigma_velocity_mps[b]
        )
        out["delta_v_mps"][idx] = self.delta_v_mps[kk]
        return TruthAtTimes(**out)


def load_truth_csv(path: str | os.PathLike, g: float = G_STANDARD) -> SampledTruth:
    """Read and validate a ``truth.csv`` (DESIGN.md contract) as a :class:`SampledTruth`.

    Raises
    ------
    TruthError
        Unreadable file, missing columns, NaN, overlapping flights.
    """
    p = Path(path)
    try:
        table = read_table(p, TRUTH_COLUMNS)
    except InputError as exc:
        raise TruthError(exc.message, exc.source) from None
    return SampledTruth.from_table(table, str(p), g)


@dataclass(frozen=True)
class BouncesTruth:
    """The truth from ``bounces.csv``: flights evaluated by :func:`estimate.truth.sample_truth`.

    Attributes
    ----------
    bounces : pandas.DataFrame
        The validated bounces table.
    source : str
        The file, for error messages.
    centre_height_m : float
        The ball centre's height at contact (D/2 for the centre a tracker measures; 0, the
        paper's model, by default).
    g : float
        Gravity, m/s^2.
    """

    bounces: pd.DataFrame
    source: str = "bounces"
    centre_height_m: float = 0.0
    g: float = G_STANDARD

    def _config(self):
        from estimate.truth import TruthConfig

        return TruthConfig(g=self.g, centre_height_m=self.centre_height_m)

    @property
    def span_s(self) -> tuple[float, float]:
        t = self.bounces["t_s"].to_numpy(dtype=np.float64)
        return float(t.min()), float(t.max())

    def as_sampled(self, rate_hz: float = 1000.0) -> SampledTruth:
        """The flights sampled densely, for the many evaluations of an offset search
        (ballistic propagation between the samples is exact for drag-free flights)."""
        from estimate.truth import sample_truth

        t0, t1 = self.span_s
        t = np.arange(t0, t1 + 0.5 / rate_hz, 1.0 / rate_hz)
        table = sample_truth(self.bounces, t, config=self._config(), source=self.source)
        return SampledTruth.from_table(table, self.source, self.g)

    def evaluate(self, t_query_s: NDArray[np.float64], exact: bool | None = None) -> TruthAtTimes:
        """The truth at sorted query times (truth clock); ``exact`` is ignored."""
        from estimate.truth import sample_truth

        q = np.asarray(t_query_s, dtype=np.float64)
        out = _empty_at(len(q), "bounces")
        table = sample_truth(self.bounces, q, time_offset_s=0.0, config=self._config(),
                             source=self.source)
        if len(table) == 0:
            return TruthAtTimes(**out)
        if "sample" in table.columns:  # the index into the query times
            j = table["sample"].to_numpy(dtype=np.int64)
        else:
            tt = table["t_s"].to_numpy(dtype=np.float64)
            j = np.clip(np.searchsorted(q, tt), 0, len(q) - 1)
            j2 = np.clip(j - 1, 0, len(q) - 1)
            j = np.where(np.abs(q[j2] - tt) < np.abs(q[j] - tt), j2, j)
            keep = np.abs(q[j] - tt) <= EXACT_TOL_S
            j, table = j[keep], table[keep]
        out["in_flight"][j] = True
        out["throw"][j] = pd.to_numeric(table["throw"]).to_numpy(dtype=np.int64)
        if "flight" in table.columns:
            fl = table[["throw", "flight"]].to_numpy()
            _, key = np.unique(fl, axis=0, return_inverse=True)
            out["flight"][j] = key.ravel()
        else:
            out["flight"][j] = out["throw"][j]
        out["position_m"][j] = table[POSITION_COLUMNS].to_numpy(dtype=np.float64)
        out["velocity_mps"][j] = table[VELOCITY_COLUMNS].to_numpy(dtype=np.float64)
        out["sigma_position_m"][j] = table[SIGMA_POSITION_COLUMNS].to_numpy(dtype=np.float64)
        out["sigma_velocity_mps"][j] = table[SIGMA_VELOCITY_COLUMNS].to_numpy(dtype=np.float64)
        if DELTA_V_COLUMN in table.columns:
            out["delta_v_mps"][j] = table[DELTA_V_COLUMN].to_numpy(dtype=np.float64)
        return TruthAtTimes(**out)


def load_bounces_truth(path: str | os.PathLike, centre_height_m: float = 0.0,
                       g: float = G_STANDARD) -> BouncesTruth:
    """Read and validate ``bounces.csv`` with the estimate stage's loader.

    Raises
    ------
    TruthError
        The file is invalid (the estimate stage's own message, naming the file).
    """
    from estimate.flights import load_bounces

    p = Path(path)
    try:
        table = load_bounces(p)
    except HitmeError as exc:
        raise TruthError(exc.message, exc.source or str(p)) from None
    return BouncesTruth(table, str(p), centre_height_m, g)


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


TruthSource = SampledTruth | BouncesTruth


REFINE_SAMPLES = 50_000
"""Brent's refinement of the clock offset runs on at most about this many samples."""

GAUSS_NEWTON_STEPS = 3
"""Full-sample Gauss-Newton passes after the refinement."""


def _cost(truth: TruthSource, t_s, pos_g, delta: float, min_n: int) -> float:
    at = truth.evaluate(t_s + delta, exact=False) if isinstance(truth, SampledTruth) else \
        truth.evaluate(t_s + delta)
    n = int(at.in_flight.sum())
    if n < min_n:
        return np.inf
    e = pos_g[at.in_flight] - at.position_m[at.in_flight]
    return float(np.einsum("ij,ij->", e, e) / n)


def _in_flight(truth: TruthSource, t_truth_s) -> NDArray[np.bool_]:
    if isinstance(truth, SampledTruth):
        return truth.evaluate(t_truth_s, exact=False).in_flight
    return truth.evaluate(t_truth_s).in_flight


def refine_offset(
    truth: TruthSource,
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
    truth: TruthSource,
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
    truth : SampledTruth or BouncesTruth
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
            f"{min_samples} tracker samples inside a flight (no overlap in time)"
        )
    i = int(np.nanargmin(costs))
    # Brent's method on an even subset (each cost evaluation is a full pass), then Gauss-Newton
    # steps on every sample: r(d) = p_est - p_true(t + d) has dr/dd = -v_true, so
    # d <- d + sum(v . r) / sum(v . v) reaches the all-sample optimum in one or two passes.
    sub = slice(None, None, max(1, len(t_s) // REFINE_SAMPLES))
    delta = refine_offset(truth, t_s[sub], pos[sub], float(grid[i]), step,
                          (float(grid[0]), float(grid[-1])), min(min_samples, len(t_s[sub])))
    for _ in range(GAUSS_NEWTON_STEPS):
        at = truth.evaluate(t_s + delta, exact=False) if isinstance(truth, SampledTruth) else \
            truth.evaluate(t_s + delta)
        m = at.in_flight
        v = at.velocity_mps[m]
        vv = float(np.einsum("ij,ij->", v, v))
        if not vv > 0:
            break
        step_gn = float(np.einsum("ij,ij->", v, pos[m] - at.position_m[m])) / vv
        delta = float(np.clip(delta + step_gn, grid[0], grid[-1]))
        if abs(step_gn) < 1e-9:
            break
    at = truth.evaluate(t_s + delta, exact=False) if isinstance(truth, SampledTruth) else \
        truth.evaluate(t_s + delta)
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
        window_s=(float(grid[0]), float(grid[-1])), n_used=n, rms_m=float(np.sqrt(rss / n)),
    )


def given_offset(offset_s: float) -> OffsetEstimate:
    """An offset the user gave (no uncertainty is claimed for it)."""
    return OffsetEstimate(offset_s, 0.0, "given", (offset_s, offset_s), 0, float("nan"))
