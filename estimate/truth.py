r"""Ground truth from bounces: the ballistic flights of §3.1 sampled at given times, with errors.

For every flight between consecutive bounces of a throw (:mod:`estimate.flights`), the state at
a truth-clock time :math:`t \in [t_0, t_1]` is eq. 10 and :math:`\vec x(t)`:

.. math::

    \vec v_0 = \frac{\vec x_1 - \vec x_0}{\tau} + \frac{g\tau}{2}\vec e_z, \quad
    \vec v(t) = -g\left(t - t_0 - \frac{\tau}{2}\right)\vec e_z
    + \frac{\vec x_1 - \vec x_0}{\tau}, \quad
    \vec x(t) = \vec x_0 + (t - t_0)\vec v_0 - \frac{g (t - t_0)^2}{2}\vec e_z,

optionally with the ball centre at height D/2 at contact and with quadratic drag
(:mod:`estimate.drag`). Each sample carries two kinds of error:

- ``delta_v_bound_mps``: the paper's worst-case bound on the velocity error of its flight,
  eq. 12 (Table 4's Δv column), with Δx and Δτ mapped from the bounces' sigmas
  (:class:`BoundConfig`), and ``delta_v_bound_strict_mps`` with the position term
  :math:`2\sqrt2\,\Delta x/\tau` that the norm of eq. 11 really needs and the exact change of
  :math:`1/\tau` (erratum 3, :attr:`FlightBound.bound_strict_mps`);
- ``sigma_*``: the 1-sigma of each component from first-order propagation of every bounce's
  covariance (and of the clock offset's and drag coefficient's uncertainty) through the exact
  Jacobian, with bounces shared by two flights as single parameters
  (:mod:`estimate.propagation`), optionally cross-checked by Monte Carlo.

A sample time that lies in no flight (before the first bounce, between throws, in a skipped
flight) gets no row: the truth is never invented.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from estimate.bounds import BoundConfig, FlightBound, flight_bound
from estimate.drag import DragFit, drag_states, fit_drag
from estimate.errors import SamplesError
from estimate.flights import Flight, PlausibilityLimits, flights_from_bounces
from estimate.propagation import (
    MonteCarloCheck,
    SampleJacobian,
    ballistic_jacobian,
    ballistic_states,
    compare_monte_carlo,
    draw_parameters,
)
from estimate.sampling import assign_flights, flight_arrays, rate_times, sample_times
from hitme.ballistics import G_STANDARD
from hitme.limits import BALL_CENTRE, check_allocation, check_metres, check_seed
from hitme.schemas import TRUTH_COLUMNS
from hitme.tables import BounceTable, as_bounce_table, bounce_covariance, shared_time_sigma

__all__ = [
    "BoundConfig", "FlightBound", "TruthConfig", "TruthResult", "assign_flights",
    "estimate_truth", "flight_bound", "rate_times", "sample_truth",
]

STATE_NAMES = ("x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps")
SIGMA_NAMES = tuple(f"sigma_{c}" for c in STATE_NAMES)
EXTRA_COLUMNS = ("flight", "delta_v_bound_mps", "delta_v_bound_strict_mps", "t_truth_s",
                 "sample", "centre_height_m", "drag_per_m")
"""Columns of ``truth.csv`` after :data:`hitme.schemas.TRUTH_COLUMNS`."""

MC_MAX_SAMPLES = 2000

MC_BYTES_PER_DRAW_SAMPLE = 80
"""Peak memory of the Monte Carlo per draw and checked sample, bytes (measured: 72 from 1000
to 11000 draws of 2000 samples)."""


@dataclass(frozen=True)
class TruthConfig:
    """Everything that shapes the truth, besides the bounces and the sample times.

    Attributes
    ----------
    g : float
        Gravity, m/s^2.
    centre_height_m : float
        The ball centre's height at contact: D/2 to reproduce the centre's trajectory (what a
        tracker measures), 0 for the paper's model (off by default).
    drag_per_m : float
        Quadratic drag coefficient k of ``-k |v| v``, 1/m (0: the paper's drag-free model).
    drag_sigma_per_m : float
        Its 1-sigma, propagated into the sample sigmas.
    bound : BoundConfig
        Eq. 12's Δx and Δτ.
    limits : PlausibilityLimits
        Implausible-flight checks.
    skip_bad : bool
        Warn and skip bad rows and flights instead of failing.
    use_release : bool
        Start a flight at a throw's ``release`` row.
    """

    g: float = G_STANDARD
    centre_height_m: float = 0.0
    drag_per_m: float = 0.0
    drag_sigma_per_m: float = 0.0
    bound: BoundConfig = field(default_factory=BoundConfig)
    limits: PlausibilityLimits = field(default_factory=PlausibilityLimits)
    skip_bad: bool = False
    use_release: bool = False

    def __post_init__(self) -> None:
        for name in ("g", "centre_height_m", "drag_per_m", "drag_sigma_per_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0) or (name == "g" and v == 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        check_metres(self.centre_height_m, "--centre-height", BALL_CENTRE)

    @staticmethod
    def for_ball(ball_diameter_m: float, **kwargs) -> TruthConfig:
        """The config whose centre height is half the ball's diameter."""
        return TruthConfig(centre_height_m=0.5 * ball_diameter_m, **kwargs)

    def flights(self, bounces: BounceTable, source: str | None = None) -> tuple[Flight, ...]:
        """The flights of ``bounces`` under this config's model and rules."""
        return flights_from_bounces(
            bounces, centre_height_m=self.centre_height_m, g=self.g, limits=self.limits,
            skip_bad=self.skip_bad, use_release=self.use_release, source=source)

    @property
    def has_drag(self) -> bool:
        return self.drag_per_m > 0 or self.drag_sigma_per_m > 0

    def model(self) -> str:
        """A short name of the model terms in use, e.g. ``eq10+centre+drag``."""
        terms = ["eq10"]
        if self.centre_height_m > 0:
            terms.append("centre")
        if self.has_drag:
            terms.append("drag")
        return "+".join(terms)


def _evaluate(params, z, t, flight_of, k, g, drag: bool) -> NDArray[np.float64]:
    """States (B, N, 6) for flight parameters (B, F, 6), times (B, N) and drag k (B,)."""
    if not drag:
        return ballistic_states(params[:, flight_of], z[flight_of], t, g)
    return drag_states(params, z, t, flight_of, k, g)


def _jacobian_local(params, z, t, flight_of, config: TruthConfig) -> NDArray[np.float64]:
    """d state / d (t0, x0, y0, t1, x1, y1, offset[, k]) for each sample, (N, 6, 7 or 8)."""
    if not config.has_drag:
        return ballistic_jacobian(params[flight_of], z[flight_of], t, config.g)
    chunk = 50_000
    if len(t) > chunk:
        return np.concatenate([_jacobian_local(params, z, t[i:i + chunk],
                                               flight_of[i:i + chunk], config)
                               for i in range(0, len(t), chunk)])
    steps = np.array([1e-5] * 6 + [1e-5, 1e-5])
    n_batch = 2 * len(steps)
    p_batch = np.repeat(params[None], n_batch, axis=0)
    t_batch = np.repeat(t[None], n_batch, axis=0)
    k_batch = np.full(n_batch, config.drag_per_m)
    for j, h in enumerate(steps):
        for sign, b in ((1.0, 2 * j), (-1.0, 2 * j + 1)):
            if j < 6:
                p_batch[b, :, j] += sign * h
            elif j == 6:
                t_batch[b] += sign * h
            else:
                k_batch[b] += sign * h
    states = drag_states(p_batch, z, t_batch, flight_of, k_batch, config.g)
    jac = (states[0::2] - states[1::2]) / (2.0 * steps[:, None, None])
    return np.transpose(jac, (1, 2, 0))


@dataclass(frozen=True, eq=False)
class TruthResult:
    """The truth and everything needed to explain it.

    Attributes
    ----------
    samples : pandas.DataFrame
        One row per sample inside a flight: :data:`hitme.schemas.TRUTH_COLUMNS` then
        :data:`EXTRA_COLUMNS`.
    flights : tuple of Flight
    bounds : tuple of FlightBound
        Eq. 12 per flight.
    jacobian : SampleJacobian
        Of the samples, for joint covariances (:meth:`SampleJacobian.joint_covariance`).
    bounces : hitme.tables.BounceTable
        The validated bounce table.
    config : TruthConfig
        With a fitted drag coefficient filled in.
    time_offset_s, time_offset_sigma_s : float
        Truth time = sample time + offset.
    requested : int
        Number of sample times asked for.
    drag_fit : DragFit or None
    monte_carlo : MonteCarloCheck or None
    """

    samples: pd.DataFrame
    flights: tuple[Flight, ...]
    bounds: tuple[FlightBound, ...]
    jacobian: SampleJacobian
    bounces: BounceTable
    config: TruthConfig
    time_offset_s: float
    time_offset_sigma_s: float
    requested: int
    drag_fit: DragFit | None = None
    monte_carlo: MonteCarloCheck | None = None

    def flight_summaries(self) -> list[dict]:
        """Per flight: τ, v0 and v1 with propagated σ, the apex, the eq. 12 bound."""
        params, z, index = flight_arrays(self.flights)
        nf = len(self.flights)
        flight_of = np.concatenate([np.arange(nf), np.arange(nf)])
        t = np.concatenate([params[:, 0], params[:, 3]])
        cfg = self.config
        states = _evaluate(params[None], z, t[None], flight_of,
                           np.array([cfg.drag_per_m]), cfg.g, cfg.has_drag)[0]
        jac = _sample_jacobian(params, z, index, t, flight_of, self.bounces, cfg, 0.0)
        sig = jac.sigmas()
        counts = np.bincount(self.samples["flight"].to_numpy(dtype=int), minlength=nf)
        out = []
        for i, (f, b) in enumerate(zip(self.flights, self.bounds, strict=True)):
            v0, v1 = states[i, 3:], states[nf + i, 3:]
            apex = max(f.x0_m[2], f.x1_m[2])
            if v0[2] > 0 and not cfg.has_drag:
                apex = max(apex, f.x0_m[2] + v0[2] ** 2 / (2 * cfg.g))
            out.append({
                "flight": i, "throw": f.throw, "bounces": [f.bounce0, f.bounce1],
                "kind": f.kind, "t0_s": f.t0_s, "t1_s": f.t1_s, "tau_s": f.tau_s,
                "sigma_tau_s": f.sigma_tau_s,
                "x0_m": f.x0_m, "x1_m": f.x1_m, "v0_mps": v0, "sigma_v0_mps": sig[i, 3:],
                "v1_mps": v1, "sigma_v1_mps": sig[nf + i, 3:],
                "speed0_mps": float(np.linalg.norm(v0)),
                "sigma_v0_norm_mps": float(np.linalg.norm(sig[i, 3:])),
                "apex_m": float(apex) if not cfg.has_drag else None,
                "delta_v_bound_mps": b.bound_mps, "delta_v_bound_strict_mps": b.bound_strict_mps,
                "eps_position_mps": b.eps_position_mps, "eps_vertical_mps": b.eps_vertical_mps,
                "eps_horizontal_mps": b.eps_horizontal_mps, "dx_m": b.dx_m,
                "dtau_s": b.dtau_s, "samples": int(counts[i]),
            })
        return out

    def summary(self) -> dict:
        """The ``--json`` summary."""
        s = self.samples
        sig = s[list(SIGMA_NAMES)].max() if len(s) else pd.Series(dtype=float)
        cfg = self.config
        return {
            "model": {"terms": cfg.model(), "g_mps2": cfg.g,
                      "centre_height_m": cfg.centre_height_m, "drag_per_m": cfg.drag_per_m,
                      "drag_sigma_per_m": cfg.drag_sigma_per_m,
                      "drag_fit": self.drag_fit.as_dict() if self.drag_fit else None},
            "bound": {"mapping": cfg.bound.describe(),
                      "mean_delta_v_bound_mps": float(s["delta_v_bound_mps"].mean())
                      if len(s) else None},
            "time_offset_s": self.time_offset_s,
            "time_offset_sigma_s": self.time_offset_sigma_s,
            "requested_samples": self.requested,
            "samples": int(len(s)),
            "dropped_samples": int(self.requested - len(s)),
            "throws": sorted({f.throw for f in self.flights}),
            "max_sigma": {k: float(v) for k, v in sig.items()},
            "flights": self.flight_summaries(),
            "monte_carlo": self.monte_carlo.as_dict() if self.monte_carlo else None,
        }

    def check_monte_carlo(self, draws: int = 2000, seed: int = 0,
                          progress: Callable[[Iterable[int]], Iterable[int]] | None = None,
                          ) -> TruthResult:
        """This result with :attr:`monte_carlo` filled in.

        Draws every bounce's ``(t, x, y)`` (each once per draw, so shared bounces stay
        shared), the clock offset and the drag coefficient from their covariances,
        re-evaluates the truth exactly (not linearised) at up to :data:`MC_MAX_SAMPLES` evenly
        spaced samples, and compares σ and correlations with the propagated ones. ``progress``
        wraps the loop over chunks of draws (a progress bar; one chunk without drag).
        """
        if draws < 10:
            raise ValueError(f"draws must be >= 10, got {draws}")
        check_seed(seed)
        n = len(self.samples)
        if n == 0:
            raise ValueError("no samples to check")
        rows = np.unique(np.linspace(0, n - 1, min(n, MC_MAX_SAMPLES)).round().astype(int))
        check_allocation(draws, MC_BYTES_PER_DRAW_SAMPLE * len(rows), "--check-mc",
                         "Monte Carlo draws")
        jac = self.jacobian.subset(rows)
        globals_ = np.array([self.time_offset_s, self.config.drag_per_m])
        theta = np.concatenate([_theta(self.bounces), globals_[:len(jac.global_var)]])
        rng = np.random.default_rng(seed)
        theta_draws = draw_parameters(theta, jac, draws, rng)
        _, z, index = flight_arrays(self.flights)
        params = theta_draws[:, index]
        sub = self.samples.iloc[rows]
        flight_of = sub["flight"].to_numpy(dtype=int)
        t_req = sub["t_truth_s"].to_numpy() - self.time_offset_s
        offset = theta_draws[:, 3 * len(self.bounces)]
        t = t_req[None, :] + offset[:, None]
        cfg = self.config
        k = theta_draws[:, -1] if cfg.has_drag else np.zeros(draws)
        chunk = max(1, 20000 // len(self.flights)) if cfg.has_drag else draws
        states = np.concatenate([
            _evaluate(params[i:i + chunk], z, t[i:i + chunk], flight_of, k[i:i + chunk],
                      cfg.g, cfg.has_drag)
            for i in (progress or iter)(range(0, draws, chunk))])
        sigma_lin = sub[list(SIGMA_NAMES)].to_numpy()
        picked = np.unique(np.linspace(0, len(rows) - 1, min(len(rows), 100)).round()
                           .astype(int))
        cov = jac.subset(picked).joint_covariance()
        mc = compare_monte_carlo(sigma_lin, states, None)
        corr = compare_monte_carlo(sigma_lin[picked], states[:, picked], cov)
        return replace(self, monte_carlo=replace(mc, max_corr_diff=corr.max_corr_diff))


def _theta(bounces: BounceTable) -> NDArray[np.float64]:
    values = bounces.rows[["t_s", "x_m", "y_m"]].to_numpy(dtype=np.float64).copy()
    values[~np.isfinite(values)] = 0.0
    return values.ravel()


def _bounce_covs(bounces: BounceTable) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Each bounce row's (t, x, y) covariance (R, 3, 3) and its loading on the time error all
    bounces share (R,) (:func:`hitme.tables.shared_time_sigma`)."""
    covs, shared = np.zeros((len(bounces), 3, 3)), np.zeros(len(bounces))
    for i, (_, row) in enumerate(bounces.rows.iterrows()):
        if row["usable"]:
            covs[i] = bounce_covariance(row)
            shared[i] = shared_time_sigma(row)
    return covs, shared


def _sample_jacobian(params, z, index, t, flight_of, bounces, config: TruthConfig,
                     offset_sigma: float) -> SampleJacobian:
    local = _jacobian_local(params, z, t, flight_of, config)
    names: tuple[str, ...] = ("time_offset_s",)
    var = [offset_sigma**2]
    if config.has_drag:
        names += ("drag_per_m",)
        var.append(config.drag_sigma_per_m**2)
    covs, shared = _bounce_covs(bounces)
    return SampleJacobian(local, index[flight_of], covs, np.array(var), names, shared)


def estimate_truth(
    bounces: BounceTable | pd.DataFrame,
    t_s: ArrayLike | None = None,
    *,
    rate_hz: float | None = None,
    time_offset_s: float = 0.0,
    time_offset_sigma_s: float = 0.0,
    config: TruthConfig | None = None,
    fit_points: pd.DataFrame | None = None,
    source: str | None = None,
) -> TruthResult:
    """The truth at times ``t_s`` (shifted by the clock offset) or at a fixed rate.

    Parameters
    ----------
    bounces : BounceTable or pandas.DataFrame
        A bounce table (:func:`hitme.tables.load_bounces`, or raw and validated here).
    t_s : array_like, shape (N,), or rate_hz : float
        Sample times on the tracker's clock (truth time = ``t_s + time_offset_s``), or
        instead every ``1 / rate_hz`` s of the truth clock.
    time_offset_s, time_offset_sigma_s : float
        The tracker clock's offset and its 1-sigma (propagated into the sigmas).
    config : TruthConfig, optional
        Model terms, bound mapping, validation (default: the paper's model).
    fit_points : pandas.DataFrame, optional
        ``t_s, x_m, y_m, z_m`` (frame G, the clock of ``t_s``), optional ``sigma_m``: fit k.
    source : str, optional
        The bounce file's name for messages.

    Returns
    -------
    TruthResult

    Raises
    ------
    BouncesFileError, BouncesError, ImplausibleFlightError, SamplesError, DragFitError
    """
    config = TruthConfig() if config is None else config
    _check_request(t_s, rate_hz, time_offset_s, time_offset_sigma_s)
    table = as_bounce_table(bounces, source=source, skip_bad=config.skip_bad)
    flights = config.flights(table, source)
    params, z, index = flight_arrays(flights)
    drag_fit = None if fit_points is None else _fit_drag(fit_points, flights, params, z,
                                                         time_offset_s, config.g)
    if drag_fit is not None:
        config = replace(config, drag_per_m=drag_fit.drag_per_m,
                         drag_sigma_per_m=drag_fit.drag_sigma_per_m)
    requested = rate_times(flights, rate_hz) if t_s is None else sample_times(t_s)
    flight_all = assign_flights(flights, requested + time_offset_s)
    sample = np.flatnonzero(flight_all >= 0)
    flight_of, t_truth = flight_all[sample], (requested + time_offset_s)[sample]
    states = _evaluate(params[None], z, t_truth[None], flight_of, np.array([config.drag_per_m]),
                       config.g, config.has_drag)[0]
    jac = _sample_jacobian(params, z, index, t_truth, flight_of, table, config,
                           time_offset_sigma_s)
    bounds = tuple(flight_bound(f, config.bound, config.g) for f in flights)
    samples = _samples_table(flights, bounds, requested, sample, flight_of, t_truth, states,
                             jac.sigmas(), config)
    return TruthResult(samples, flights, bounds, jac, table, config, float(time_offset_s),
                       float(time_offset_sigma_s), int(len(requested)), drag_fit)


def _check_request(t_s, rate_hz, time_offset_s: float, time_offset_sigma_s: float) -> None:
    """Exactly one of ``t_s`` and ``rate_hz``; a finite offset (σ >= 0), for ``t_s`` only."""
    if (t_s is None) == (rate_hz is None):
        raise ValueError("give exactly one of t_s and rate_hz")
    for name, v in (("time_offset_s", time_offset_s), ("time_offset_sigma_s",
                                                        time_offset_sigma_s)):
        if not math.isfinite(v) or (name.endswith("sigma_s") and v < 0):
            raise ValueError(f"{name} must be finite (sigma >= 0), got {v!r}")
    if t_s is None and (time_offset_s != 0.0 or time_offset_sigma_s != 0.0):
        raise ValueError("a clock offset applies to given timestamps t_s, not to rate_hz")


def _samples_table(flights: tuple[Flight, ...], bounds: tuple[FlightBound, ...],
                   requested: NDArray, sample: NDArray, flight_of: NDArray, t_truth: NDArray,
                   states: NDArray, sigmas: NDArray, config: TruthConfig) -> pd.DataFrame:
    """The ``truth.csv`` table: :data:`hitme.schemas.TRUTH_COLUMNS` then :data:`EXTRA_COLUMNS`
    for the ``sample``-th requested times, which lie in flights ``flight_of``."""
    b = np.array([x.bound_mps for x in bounds])
    b_strict = np.array([x.bound_strict_mps for x in bounds])
    throws = np.array([f.throw for f in flights])
    columns = {"throw": throws[flight_of], "t_s": requested[sample]}
    columns.update({c: states[:, i] for i, c in enumerate(STATE_NAMES)})
    columns.update({c: sigmas[:, i] for i, c in enumerate(SIGMA_NAMES)})
    columns.update({
        "flight": flight_of, "delta_v_bound_mps": b[flight_of],
        "delta_v_bound_strict_mps": b_strict[flight_of], "t_truth_s": t_truth,
        "sample": sample, "centre_height_m": config.centre_height_m,
        "drag_per_m": config.drag_per_m,
    })
    return pd.DataFrame(columns)[[*TRUTH_COLUMNS, *EXTRA_COLUMNS]]


def _fit_drag(points: pd.DataFrame, flights, params, z, time_offset_s: float,
              g: float) -> DragFit:
    missing = [c for c in ("t_s", "x_m", "y_m", "z_m") if c not in points.columns]
    if missing:
        raise SamplesError(f"drag-fit points lack column(s) {', '.join(missing)}")
    t = sample_times(points["t_s"].to_numpy(dtype=float), "drag-fit point times") + time_offset_s
    xyz = points[["x_m", "y_m", "z_m"]].to_numpy(dtype=float)
    if not np.all(np.isfinite(xyz)):
        raise SamplesError("drag-fit points contain NaN or infinite positions")
    sigma = points["sigma_m"].to_numpy(dtype=float) if "sigma_m" in points else None
    flight_of = assign_flights(flights, t)
    inside = flight_of >= 0
    return fit_drag(params, z, t[inside], flight_of[inside], xyz[inside],
                    None if sigma is None else sigma[inside], g)


def sample_truth(
    bounces: BounceTable | pd.DataFrame,
    t_s: ArrayLike,
    *,
    time_offset_s: float = 0.0,
    time_offset_sigma_s: float = 0.0,
    config: TruthConfig | None = None,
    source: str | None = None,
) -> pd.DataFrame:
    """The truth at a tracker's timestamps: the ``samples`` table of :func:`estimate_truth`.

    Parameters
    ----------
    bounces : BounceTable or pandas.DataFrame
        A bounce table (:func:`hitme.tables.load_bounces`, or raw).
    t_s : array_like, shape (N,)
        The tracker's timestamps; the truth is evaluated at ``t_s + time_offset_s``.
    time_offset_s, time_offset_sigma_s : float
        The tracker clock's offset to the truth clock and its 1-sigma.
    config : TruthConfig, optional
        Model terms (centre height, drag) and validation.

    Returns
    -------
    pandas.DataFrame
        :data:`hitme.schemas.TRUTH_COLUMNS` then :data:`EXTRA_COLUMNS` (``flight``,
        ``delta_v_bound_mps``, ..., ``sample`` = the index into ``t_s``), NaN-free, with the
        timestamps outside every flight dropped; ``t_s`` echoes the given timestamps.

    Examples
    --------
    >>> table = pd.DataFrame({"throw": 1, "bounce": [1, 2], "t_s": [0.0, 1.0],
    ...                       "x_m": [0.0, 2.0], "y_m": 0.0, "sigma_t_s": 0.0,
    ...                       "sigma_x_m": 0.01, "sigma_y_m": 0.01})
    >>> truth = sample_truth(table, [-0.5, 0.5, 2.0])
    >>> truth[["t_s", "x_m", "z_m", "vx_mps", "vz_mps", "sigma_x_m"]].round(5).values.tolist()
    [[0.5, 1.0, 1.22625, 2.0, 0.0, 0.00707]]
    """
    return estimate_truth(bounces, t_s, time_offset_s=time_offset_s,
                          time_offset_sigma_s=time_offset_sigma_s, config=config,
                          source=source).samples
