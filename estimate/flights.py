r"""The flights between the bounces of a validated ``bounces.csv`` (paper §3.1).

A throw is a sequence of bounce events :math:`(t_k, x_k, y_k)` with their uncertainties. The
ball's flight between two consecutive bounces of a throw is ballistic and is fixed entirely by
its two end events (eq. 10), so a :class:`Flight` is just that pair: the two events, the model's
end heights and the 6x6 covariance of :math:`(t_0, x_0, y_0, t_1, x_1, y_1)`.

The table itself is read and validated by :mod:`hitme.tables` (:func:`~hitme.tables.load_bounces`).
Conventions (``docs/estimate.md`` has the full list):

- Rows are bounces of the ball on the floor at contact point ``(x_m, y_m, 0)``. With the
  centre-height term on, the ball's *centre* is at ``z = centre_height_m`` (D/2) at contact.
- Flights join consecutive bounces of one throw, in ``bounce`` order. A flight that touches a
  row skipped under ``skip_bad`` is dropped, never bridged (bridging would hide a bounce).
- An optional ``event`` column may mark the first row of a throw as ``release`` (the ball
  leaving the hand, e.g. in a simulator's truth). Such a row is not a bounce: by default it starts
  no flight (the paper's flights are bounce to bounce); with ``use_release`` it does, at the
  height given in its ``z_m`` column.
- Optional correlation columns ``corr_tx``, ``corr_ty``, ``corr_xy`` fill the off-diagonal of
  each bounce's 3x3 covariance (default 0: bounces.csv (docs/formats.md) has sigmas only).

Examples
--------
>>> table = pd.DataFrame({"throw": [1, 1, 1], "bounce": [1, 2, 3],
...                       "t_s": [0.0, 1.0, 1.8], "x_m": [0.0, 2.0, 3.5],
...                       "y_m": [0.0, 1.0, 1.5], "sigma_t_s": 0.005,
...                       "sigma_x_m": 0.01, "sigma_y_m": 0.01})
>>> [round(f.tau_s, 3) for f in flights_from_bounces(table)]
[1.0, 0.8]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from estimate.errors import BouncesError, ImplausibleFlightError, SkippedFlightWarning
from hitme.ballistics import G_STANDARD, flight_velocity, launch_velocity
from hitme.limits import APEX_HEIGHT, check_metres
from hitme.tables import BounceTable, as_bounce_table, bounce_covariance, fail_or_warn, shared_time_sigma


@dataclass(frozen=True)
class PlausibilityLimits:
    """What a flight between two bounces may look like before it is called implausible.

    Attributes
    ----------
    max_speed_mps : float
        Largest speed anywhere on the flight (its ends, for a ballistic arc).
    ceiling_m : float
        Highest apex of the ball (centre) above the floor.
    max_flight_s : float
        Longest flight time τ.
    max_growth : float
        A bouncing ball only loses height, so a flight may be at most this fraction longer
        than the previous flight of its throw (plus 3σ of the two τ); a longer one probably
        hides a missed bounce.
    """

    max_speed_mps: float = 30.0
    ceiling_m: float = 5.0
    max_flight_s: float = 3.0
    max_growth: float = 0.05

    def __post_init__(self) -> None:
        for name in ("max_speed_mps", "ceiling_m", "max_flight_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        if not (math.isfinite(self.max_growth) and self.max_growth >= 0):
            raise ValueError(f"max_growth must be a finite number >= 0, got {self.max_growth!r}")
        check_metres(self.ceiling_m, "--ceiling", APEX_HEIGHT)


@dataclass(frozen=True, eq=False)
class Flight:
    """One ballistic flight between two bounce events of a throw.

    Attributes
    ----------
    throw : int
        The throw's id.
    bounce0, bounce1 : int
        The ``bounce`` numbers of the start and end events.
    t0_s, t1_s : float
        Event times on the truth (overhead) clock, s.
    x0_m, x1_m : ndarray, shape (3,)
        Start and end points in frame G, m (``z`` is the model's height at the event).
    covariance : ndarray, shape (6, 6)
        Covariance of the two events' measured parameters, ordered
        ``(t0, x0, y0, t1, x1, y1)`` (s, m).
    rows : tuple of int
        Positions of the two events in the validated bounce table; event ``r``'s parameters are
        entries ``3r, 3r+1, 3r+2`` (t, x, y) of the table's parameter vector, so a bounce shared
        by two flights is *one* set of parameters (this is how correlations are propagated).
    kind : str
        ``"bounce"`` (bounce to bounce, the paper's flight) or ``"release"`` (hand to bounce).
    """

    throw: int
    bounce0: int
    bounce1: int
    t0_s: float
    t1_s: float
    x0_m: NDArray[np.float64]
    x1_m: NDArray[np.float64]
    covariance: NDArray[np.float64]
    rows: tuple[int, int]
    kind: str = "bounce"

    def __post_init__(self) -> None:
        for name, shape in (("x0_m", (3,)), ("x1_m", (3,)), ("covariance", (6, 6))):
            a = np.array(getattr(self, name), dtype=np.float64)
            if a.shape != shape:
                raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        if not self.t1_s > self.t0_s:
            raise ValueError(f"t1_s must be after t0_s, got {self.t0_s} and {self.t1_s}")

    @property
    def tau_s(self) -> float:
        """Flight time τ = t1 − t0, s."""
        return self.t1_s - self.t0_s

    @property
    def sigma_tau_s(self) -> float:
        """σ of τ from :attr:`covariance`: a time error both bounces share cancels in it."""
        return flight_time_sigma(self.covariance)

    @property
    def param_index(self) -> NDArray[np.int64]:
        """Indices of ``(t0, x0, y0, t1, x1, y1)`` in the bounce table's parameter vector."""
        r0, r1 = self.rows
        return np.array([3 * r0, 3 * r0 + 1, 3 * r0 + 2, 3 * r1, 3 * r1 + 1, 3 * r1 + 2])

    def __repr__(self) -> str:
        return (f"Flight(throw={self.throw}, bounces={self.bounce0}->{self.bounce1}, "
                f"t0_s={self.t0_s:.6f}, tau_s={self.tau_s:.6f}, kind={self.kind!r})")


def flights_from_bounces(
    bounces: BounceTable | pd.DataFrame,
    *,
    centre_height_m: float = 0.0,
    g: float = G_STANDARD,
    limits: PlausibilityLimits | None = None,
    skip_bad: bool = False,
    use_release: bool = False,
    source: str | None = None,
) -> tuple[Flight, ...]:
    r"""The ballistic flights between consecutive bounces of each throw.

    Parameters
    ----------
    bounces : BounceTable or pandas.DataFrame
        A validated table (:func:`hitme.tables.load_bounces`), or a raw one, validated here.
    centre_height_m : float
        Height of the ball's centre at contact (D/2 with the centre-height term, 0 for the
        paper's model where the tracked point is on the floor at each bounce).
    g : float
        Gravity, m/s^2.
    limits : PlausibilityLimits, optional
        What counts as an implausible flight (defaults of :class:`PlausibilityLimits`).
    skip_bad, use_release : bool
        Warn and drop bad rows and flights instead of raising; also start a flight at a
        throw's ``release`` row (needs its ``z_m``).
    source : str, optional
        The file name for messages (default: the table's).

    Returns
    -------
    tuple of Flight
        Sorted by time.

    Raises
    ------
    hitme.errors.BouncesFileError
        Bad rows of a raw table (:func:`hitme.tables.validate_bounces`).
    BouncesError
        τ <= 0 (non-monotonic times), a release without its height, no usable flight.
    ImplausibleFlightError
        A flight above the ceiling, faster than the speed limit, or too long.
    """
    table = as_bounce_table(bounces, source=source, skip_bad=skip_bad)
    rules = _Rules(centre_height_m, g, PlausibilityLimits() if limits is None else limits,
                   skip_bad, use_release, source or table.source)
    rows = table.rows
    flights: list[Flight] = []
    for throw, group in rows.groupby("throw", sort=True):
        if np.isfinite(throw):  # unusable rows without numbers sorted last
            flights += _throw_flights(rows, group.index.to_numpy(), int(throw), rules)
    if not flights:
        raise BouncesError("no usable flight: a flight needs two consecutive bounces of one "
                           "throw", rules.source)
    return tuple(sorted(flights, key=lambda f: f.t0_s))


@dataclass(frozen=True)
class _Rules:
    """What :func:`flights_from_bounces` was asked for, handed to its helpers."""

    centre_height_m: float
    g: float
    limits: PlausibilityLimits
    skip_bad: bool
    use_release: bool
    source: str | None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.centre_height_m) and self.centre_height_m >= 0):
            raise ValueError(f"centre_height_m must be finite and >= 0, got "
                             f"{self.centre_height_m!r}")

    def fail(self, message: str, error: type[BouncesError] = BouncesError) -> None:
        fail_or_warn(message, self.source, self.skip_bad, error, SkippedFlightWarning)


def _throw_flights(rows: pd.DataFrame, positions: NDArray[np.int64], throw: int,
                   rules: _Rules) -> list[Flight]:
    """The flights of one throw, whose rows are ``positions`` of the validated ``rows``."""
    flights: list[Flight] = []
    tau_prev = None
    sigma_tau_prev = 0.0
    for a, b in zip(positions[:-1], positions[1:], strict=True):
        ra, rb = rows.loc[a], rows.loc[b]
        if not (ra["usable"] and rb["usable"]):
            tau_prev = None
            continue
        kind = "release" if ra["event"] == "release" else "bounce"
        if kind == "release" and not rules.use_release:
            continue
        where = (f"throw {throw}, bounces {int(ra['bounce'])}->{int(rb['bounce'])} "
                 f"(data rows {int(ra['data_row'])}, {int(rb['data_row'])})")
        tau = rb["t_s"] - ra["t_s"]
        if not tau > 0:
            rules.fail(f"{where}: flight time {tau:.6g} s is not positive "
                       "(times must increase with the bounce number)")
            tau_prev = None
            continue
        z0 = rules.centre_height_m
        if kind == "release":
            z0 = ra.get("z_m", np.nan)
            if not (np.isfinite(z0) and z0 >= 0):
                rules.fail(f"{where}: a release row needs its height in column z_m "
                           "(finite, >= 0)")
                continue
        x0 = np.array([ra["x_m"], ra["y_m"], z0])
        x1 = np.array([rb["x_m"], rb["y_m"], rules.centre_height_m])
        cov = np.zeros((6, 6))
        cov[:3, :3] = bounce_covariance(ra)
        cov[3:, 3:] = bounce_covariance(rb)
        # A time error every bounce shares moves the flight in time, not its duration.
        cov[0, 3] = cov[3, 0] = shared_time_sigma(ra) * shared_time_sigma(rb)
        sigma_tau = flight_time_sigma(cov)
        problem = _implausible(x0, x1, tau, rules.g, rules.limits)
        if problem is None and kind == "bounce" and tau_prev is not None:
            problem = _grew(tau, sigma_tau, tau_prev, sigma_tau_prev, rules.limits)
        if kind == "bounce":
            tau_prev, sigma_tau_prev = tau, sigma_tau
        if problem is not None:
            rules.fail(f"{where}: {problem}", ImplausibleFlightError)
            continue
        flights.append(Flight(
            throw=throw, bounce0=int(ra["bounce"]), bounce1=int(rb["bounce"]),
            t0_s=float(ra["t_s"]), t1_s=float(rb["t_s"]), x0_m=x0, x1_m=x1,
            covariance=cov, rows=(int(a), int(b)), kind=kind,
        ))
    return flights


def flight_time_sigma(cov: NDArray[np.float64]) -> float:
    """σ of a flight time t1 − t0 from its (t0, x0, y0, t1, x1, y1) covariance."""
    return math.sqrt(max(cov[0, 0] + cov[3, 3] - 2.0 * cov[0, 3], 0.0))


def _grew(tau: float, sigma_tau: float, tau_prev: float, sigma_tau_prev: float,
          limits: PlausibilityLimits) -> str | None:
    """Why a flight longer than the previous one of its throw hides a missed bounce, or None."""
    allowed = tau_prev * (1.0 + limits.max_growth) + 3.0 * math.hypot(sigma_tau, sigma_tau_prev)
    if tau > allowed:
        return (f"flight time {tau:.3f} s is longer than the previous flight's "
                f"{tau_prev:.3f} s; a bouncing ball only loses height, so a "
                "bounce was probably missed")
    return None


def _implausible(x0, x1, tau: float, g: float, limits: PlausibilityLimits) -> str | None:
    """Why a drag-free flight cannot be real, or None."""
    if tau > limits.max_flight_s:
        return (f"flight time {tau:.3f} s exceeds {limits.max_flight_s:g} s "
                "(a bounce was probably missed)")
    v0 = launch_velocity(x0, x1, tau, g)
    v1 = flight_velocity(x0, x1, tau, tau, g)
    speed = max(float(np.linalg.norm(v0)), float(np.linalg.norm(v1)))
    if speed > limits.max_speed_mps:
        return f"speed {speed:.1f} m/s exceeds {limits.max_speed_mps:g} m/s"
    apex = max(x0[2], x1[2])
    if v0[2] > 0:
        apex = max(apex, x0[2] + v0[2] ** 2 / (2.0 * g))
    if apex > limits.ceiling_m:
        return (f"apex {apex:.2f} m is above the {limits.ceiling_m:g} m ceiling "
                "(a bounce was probably missed)")
    return None
