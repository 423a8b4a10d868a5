r"""Bounce tables and the flights between them (paper §3.1).

A throw is a sequence of bounce events :math:`(t_k, x_k, y_k)` with their uncertainties. The
ball's flight between two consecutive bounces of a throw is ballistic and is fixed entirely by
its two end events (eq. 10), so a :class:`Flight` is just that pair: the two events, the model's
end heights and the 6x6 covariance of :math:`(t_0, x_0, y_0, t_1, x_1, y_1)`.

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
  each bounce's 3x3 covariance (default 0: DESIGN.md's bounces.csv has sigmas only).
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from estimate.errors import BouncesError, ImplausibleFlightError, SkippedFlightWarning
from hitme.ballistics import G_STANDARD, flight_velocity, launch_velocity
from hitme.errors import InputError
from hitme.fileio import read_table
from hitme.schemas import BOUNCE_CORRELATION_COLUMNS, BOUNCE_SOURCES

BOUNCE_REQUIRED: tuple[str, ...] = (
    "throw", "bounce", "t_s", "x_m", "y_m", "sigma_t_s", "sigma_x_m", "sigma_y_m",
)
"""The columns of ``bounces.csv`` this stage uses (DESIGN.md lists ``frame``, ``confidence``
and ``source`` as well; they are carried along but not needed here)."""


EVENTS: tuple[str, ...] = ("bounce", "release")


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
    def param_index(self) -> NDArray[np.int64]:
        """Indices of ``(t0, x0, y0, t1, x1, y1)`` in the bounce table's parameter vector."""
        r0, r1 = self.rows
        return np.array([3 * r0, 3 * r0 + 1, 3 * r0 + 2, 3 * r1, 3 * r1 + 1, 3 * r1 + 2])

    def __repr__(self) -> str:
        return (f"Flight(throw={self.throw}, bounces={self.bounce0}->{self.bounce1}, "
                f"t0_s={self.t0_s:.6f}, tau_s={self.tau_s:.6f}, kind={self.kind!r})")


def _fail_or_warn(message: str, source: str | None, skip_bad: bool, error=BouncesError) -> None:
    if not skip_bad:
        raise error(message, source)
    where = f"{source}: " if source else ""
    warnings.warn(SkippedFlightWarning(f"{where}{message}; skipped"), stacklevel=3)


def load_bounces(path: str | os.PathLike, *, skip_bad: bool = False) -> pd.DataFrame:
    """Read and validate a ``bounces.csv`` (DESIGN.md's bounce contract).

    Parameters
    ----------
    path : path-like
        The CSV file.
    skip_bad : bool
        Warn (:class:`SkippedFlightWarning`) and mark unusable the rows with NaN, negative
        sigmas, duplicate numbers or an overlapping throw, instead of raising.

    Returns
    -------
    pandas.DataFrame
        The table of :func:`validate_bounces`.

    Raises
    ------
    BouncesError
        Unreadable file, missing columns, non-numeric values, or (without ``skip_bad``) any
        bad row, with the file and data row named.
    """
    try:
        table = read_table(path, BOUNCE_REQUIRED, numeric=BOUNCE_REQUIRED, allow_nan=True)
    except InputError as exc:
        raise BouncesError(exc.message, exc.source) from None
    return validate_bounces(table, source=str(path), skip_bad=skip_bad)


def validate_bounces(
    table: pd.DataFrame, *, source: str | None = None, skip_bad: bool = False
) -> pd.DataFrame:
    """Check a bounce table and return it sorted by throw and bounce number.

    Each row is checked for finite values, whole ``throw`` and ``bounce`` numbers, non-negative
    sigmas, correlations in [-1, 1] with a positive semi-definite 3x3 covariance, and an
    ``event`` of ``bounce`` or ``release`` (release only as a throw's first row). Then
    ``(throw, bounce)`` must be unique, and two throws may not overlap in time (mixed throws).
    Times within a throw are checked per flight by :func:`flights_from_bounces`.

    Parameters
    ----------
    table : pandas.DataFrame
        At least the columns of :data:`BOUNCE_REQUIRED`.
    source : str, optional
        The file name for messages.
    skip_bad : bool
        Warn and mark bad rows unusable instead of raising.

    Returns
    -------
    pandas.DataFrame
        A new table sorted by ``(throw, bounce)`` with integer ``throw`` and ``bounce``, an
        ``event`` column, ``data_row`` (the 1-based data row of the input, for messages) and
        ``usable`` (False for rows skipped under ``skip_bad``).

    Raises
    ------
    BouncesError
        On the first problem, naming the data row, unless ``skip_bad``.
    """
    missing = [c for c in BOUNCE_REQUIRED if c not in table.columns]
    if missing:
        raise BouncesError(
            f"missing column(s) {', '.join(missing)} (has: {', '.join(map(str, table.columns))})",
            source,
        )
    if len(table) == 0:
        raise BouncesError("has no bounce rows", source)
    out = table.copy()
    if "data_row" not in out.columns:
        out["data_row"] = np.arange(1, len(out) + 1)
    numeric = [*BOUNCE_REQUIRED, *[c for c in (*BOUNCE_CORRELATION_COLUMNS, "z_m") if c in out]]
    for col in numeric:
        out[col] = pd.to_numeric(out[col], errors="coerce").astype(float)
    for col in BOUNCE_CORRELATION_COLUMNS:
        if col not in out:
            out[col] = 0.0
        out[col] = out[col].fillna(0.0)
    if "event" in out:
        out["event"] = out["event"].fillna("bounce").astype(str).str.strip().str.lower()
    else:
        out["event"] = "bounce"
    # A table validated before keeps its verdicts: rows already skipped stay skipped without a
    # second warning; the checks run again on the others.
    usable = out["usable"].to_numpy(dtype=bool) if "usable" in out else np.ones(len(out), bool)
    for i in np.flatnonzero(usable):
        problem = _row_problem(out.iloc[i])
        if problem is not None:
            _fail_or_warn(f"data row {int(out['data_row'].iloc[i])}: {problem}", source, skip_bad)
            usable[i] = False
    out["usable"] = usable
    # A bad row with valid numbers keeps its place, so the flights touching it are dropped
    # rather than bridged; rows without a throw or bounce number sort last.
    whole = np.isfinite(out["throw"]) & np.isfinite(out["bounce"])
    whole &= (out["throw"] - out["throw"].round()).abs().le(1e-9)
    whole &= (out["bounce"] - out["bounce"].round()).abs().le(1e-9)
    out["throw"] = out["throw"].where(whole).round()
    out["bounce"] = out["bounce"].where(whole).round()
    out = out.assign(_t=out["throw"].fillna(np.inf), _b=out["bounce"].fillna(np.inf))
    out = out.sort_values(["_t", "_b", "data_row"], kind="stable").drop(columns=["_t", "_b"])
    out = out.reset_index(drop=True)
    _check_duplicates(out, source, skip_bad)
    _check_release_rows(out, source, skip_bad)
    _check_throw_overlap(out, source, skip_bad)
    return out


def _row_problem(row: pd.Series) -> str | None:
    for col in BOUNCE_REQUIRED:
        value = row[col]
        if not np.isfinite(value):
            return f"column {col} is {'empty or NaN' if np.isnan(value) else 'infinite'}"
    for col in ("throw", "bounce"):
        if abs(row[col] - round(row[col])) > 1e-9:
            return f"column {col} must be a whole number, got {float(row[col])!r}"
    for col in ("sigma_t_s", "sigma_x_m", "sigma_y_m"):
        if row[col] < 0:
            return f"column {col} is negative ({float(row[col])!r})"
    for col in BOUNCE_CORRELATION_COLUMNS:
        if not (np.isfinite(row[col]) and -1.0 <= row[col] <= 1.0):
            return f"column {col} must be a correlation in [-1, 1], got {float(row[col])!r}"
    if np.linalg.eigvalsh(bounce_covariance(row))[0] < -1e-12 * (1.0 + row["sigma_t_s"] ** 2):
        return "the correlations give a covariance that is not positive semi-definite"
    if row["event"] not in EVENTS:
        return f"column event must be one of {', '.join(EVENTS)}, got {row['event']!r}"
    if "source" in row.index and row["source"] not in BOUNCE_SOURCES:
        return f"column source must be one of {', '.join(BOUNCE_SOURCES)}, got {row['source']!r}"
    return None


def bounce_covariance(row: pd.Series) -> NDArray[np.float64]:
    """The 3x3 covariance of one bounce's ``(t, x, y)`` from its sigmas and correlations."""
    s = np.array([row["sigma_t_s"], row["sigma_x_m"], row["sigma_y_m"]], dtype=np.float64)
    corr = np.eye(3)
    corr[0, 1] = corr[1, 0] = row.get("corr_tx", 0.0)
    corr[0, 2] = corr[2, 0] = row.get("corr_ty", 0.0)
    corr[1, 2] = corr[2, 1] = row.get("corr_xy", 0.0)
    return corr * np.outer(s, s)


def _check_duplicates(table: pd.DataFrame, source: str | None, skip_bad: bool) -> None:
    numbered = table.index[np.isfinite(table["throw"]) & np.isfinite(table["bounce"])
                           & table["usable"]]
    keys = table.loc[numbered, ["throw", "bounce"]]
    for i in numbered[keys.duplicated().to_numpy()]:
        row = table.loc[i]
        twins = numbered[(keys["throw"] == row["throw"]).to_numpy()
                         & (keys["bounce"] == row["bounce"]).to_numpy()]
        _fail_or_warn(
            f"data rows {', '.join(str(int(table.loc[j, 'data_row'])) for j in twins)}: "
            f"throw {int(row['throw'])} bounce {int(row['bounce'])} appears more than once "
            "(which one is right is unknown)", source, skip_bad)
        table.loc[twins, "usable"] = False


def _check_release_rows(table: pd.DataFrame, source: str | None, skip_bad: bool) -> None:
    good = table[table["usable"]]
    for _, rows in good.groupby("throw", sort=False):
        for pos, (i, row) in enumerate(rows.iterrows()):
            if row["event"] == "release" and pos > 0:
                _fail_or_warn(
                    f"data row {int(row['data_row'])}: a release can only be the first event "
                    f"of throw {int(row['throw'])}", source, skip_bad)
                table.loc[i, "usable"] = False


def _check_throw_overlap(table: pd.DataFrame, source: str | None, skip_bad: bool) -> None:
    good = table[table["usable"]]
    spans = good.groupby("throw")["t_s"].agg(["min", "max"]).sort_values("min")
    latest_end, latest_throw = -np.inf, None
    for throw, (start, end) in spans.iterrows():
        if start <= latest_end:
            _fail_or_warn(
                f"throws {int(latest_throw)} and {int(throw)} overlap in time (throw {int(throw)} "
                f"starts at {start:.6f} s, before throw {int(latest_throw)} ends at "
                f"{latest_end:.6f} s): mixed throws", source, skip_bad)
            table.loc[table["throw"] == throw, "usable"] = False
            continue
        latest_end, latest_throw = end, throw


def flights_from_bounces(
    bounces: pd.DataFrame,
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
    bounces : pandas.DataFrame
        A bounce table (raw, or from :func:`load_bounces`); it is validated here.
    centre_height_m : float
        Height of the ball's centre at contact (D/2 with the centre-height term, 0 for the
        paper's model where the tracked point is on the floor at each bounce).
    g : float
        Gravity, m/s^2.
    limits : PlausibilityLimits, optional
        What counts as an implausible flight (defaults of :class:`PlausibilityLimits`).
    skip_bad : bool
        Warn and drop bad rows and flights instead of raising.
    use_release : bool
        Also start a flight at a throw's ``release`` row (needs its ``z_m``).
    source : str, optional
        The file name for messages.

    Returns
    -------
    tuple of Flight
        Sorted by time.

    Raises
    ------
    BouncesError
        Bad rows, τ <= 0 (non-monotonic times), no usable flight at all.
    ImplausibleFlightError
        A flight above the ceiling, faster than the speed limit, or too long.

    Examples
    --------
    >>> table = pd.DataFrame({"throw": [1, 1, 1], "bounce": [1, 2, 3],
    ...                       "t_s": [0.0, 1.0, 1.8], "x_m": [0.0, 2.0, 3.5],
    ...                       "y_m": [0.0, 1.0, 1.5], "sigma_t_s": 0.005,
    ...                       "sigma_x_m": 0.01, "sigma_y_m": 0.01})
    >>> [round(f.tau_s, 3) for f in flights_from_bounces(table)]
    [1.0, 0.8]
    """
    limits = PlausibilityLimits() if limits is None else limits
    if not (math.isfinite(centre_height_m) and centre_height_m >= 0):
        raise ValueError(f"centre_height_m must be finite and >= 0, got {centre_height_m!r}")
    table = validate_bounces(bounces, source=source, skip_bad=skip_bad)
    flights: list[Flight] = []
    for throw, rows in table.groupby("throw", sort=True):
        if not np.isfinite(throw):
            continue  # unusable rows sorted last
        positions = rows.index.to_numpy()
        tau_prev = None
        sigma_tau_prev = 0.0
        for a, b in zip(positions[:-1], positions[1:], strict=True):
            ra, rb = table.loc[a], table.loc[b]
            if not (ra["usable"] and rb["usable"]):
                tau_prev = None
                continue
            kind = "release" if ra["event"] == "release" else "bounce"
            if kind == "release" and not use_release:
                continue
            where = (f"throw {int(throw)}, bounces {int(ra['bounce'])}->{int(rb['bounce'])} "
                     f"(data rows {int(ra['data_row'])}, {int(rb['data_row'])})")
            tau = rb["t_s"] - ra["t_s"]
            if not tau > 0:
                _fail_or_warn(f"{where}: flight time {tau:.6g} s is not positive "
                              "(times must increase with the bounce number)", source, skip_bad)
                tau_prev = None
                continue
            z0 = centre_height_m
            if kind == "release":
                z0 = ra.get("z_m", np.nan)
                if not (np.isfinite(z0) and z0 >= 0):
                    _fail_or_warn(f"{where}: a release row needs its height in column z_m "
                                  "(finite, >= 0)", source, skip_bad)
                    continue
            x0 = np.array([ra["x_m"], ra["y_m"], z0])
            x1 = np.array([rb["x_m"], rb["y_m"], centre_height_m])
            cov = np.zeros((6, 6))
            cov[:3, :3] = bounce_covariance(ra)
            cov[3:, 3:] = bounce_covariance(rb)
            sigma_tau = math.sqrt(ra["sigma_t_s"] ** 2 + rb["sigma_t_s"] ** 2)
            problem = _implausible(x0, x1, tau, g, limits)
            if problem is None and kind == "bounce" and tau_prev is not None:
                allowed = tau_prev * (1.0 + limits.max_growth) + 3.0 * math.hypot(
                    sigma_tau, sigma_tau_prev)
                if tau > allowed:
                    problem = (f"flight time {tau:.3f} s is longer than the previous flight's "
                               f"{tau_prev:.3f} s; a bouncing ball only loses height, so a "
                               "bounce was probably missed")
            if kind == "bounce":
                tau_prev, sigma_tau_prev = tau, sigma_tau
            if problem is not None:
                _fail_or_warn(f"{where}: {problem}", source, skip_bad, ImplausibleFlightError)
                continue
            flights.append(Flight(
                throw=int(throw), bounce0=int(ra["bounce"]), bounce1=int(rb["bounce"]),
                t0_s=float(ra["t_s"]), t1_s=float(rb["t_s"]), x0_m=x0, x1_m=x1,
                covariance=cov, rows=(int(a), int(b)), kind=kind,
            ))
    if not flights:
        raise BouncesError("no usable flight: a flight needs two consecutive bounces of one "
                           "throw", source)
    return tuple(sorted(flights, key=lambda f: f.t0_s))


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
