"""``truth.csv``: read and validate once, write (as CSV or as TUM text for evo).

A truth file holds samples of ballistic flights in frame G (docs/formats.md).
Reading it checks the columns, NaN and infinite values, orders the samples on the truth clock
and tells its flights apart:

- the clock is ``t_truth_s`` when present (``estimate truth --at run.csv --time-offset S``
  echoes the tracker's times in ``t_s``), else ``t_s``;
- flights are told apart by the ``flight`` column when the file has it, else by the vertical
  velocity jumping up (a bounce: in flight :math:`v_z` only decreases, with or without drag)
  or a gap of more than three sample spacings;
- two flights may not overlap in time (one ball at a time), and no time may repeat within a
  flight.

The TUM format (``timestamp tx ty tz qx qy qz qw``, space separated, ``#`` comments) is what
evo and most SLAM tools read; the truth is a point, so its orientation is the identity
quaternion ``0 0 0 1``.
"""

from __future__ import annotations

import enum
import io
import os
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from hitme.errors import InputError, TruthFileError
from hitme.fileio import read_table, write_csv_atomic, write_text_atomic
from hitme.schemas import TRUTH_COLUMNS

EXACT_TOL_S = 1e-6
"""Two timestamps closer than this are the same instant."""

POSITION_COLUMNS = ["x_m", "y_m", "z_m"]
VELOCITY_COLUMNS = ["vx_mps", "vy_mps", "vz_mps"]
SIGMA_POSITION_COLUMNS = ["sigma_x_m", "sigma_y_m", "sigma_z_m"]
SIGMA_VELOCITY_COLUMNS = ["sigma_vx_mps", "sigma_vy_mps", "sigma_vz_mps"]
DELTA_V_COLUMN = "delta_v_bound_mps"
TRUTH_CLOCK_COLUMN = "t_truth_s"

TRUTH_FLOAT_FORMAT = "%.15g"
"""Enough digits that a reloaded truth matches to ~1e-14 m (the exactness tests need 1e-9)."""


class TruthFormat(enum.Enum):
    """How :func:`save_truth` writes a truth table."""

    CSV = "csv"
    """``truth.csv`` per docs/formats.md, every column."""
    TUM = "tum"
    """``timestamp tx ty tz qx qy qz qw`` text (positions only), for evo."""


@dataclass(frozen=True, eq=False)
class TruthTable:
    """A validated ``truth.csv``: samples of flights in frame G, sorted on the truth clock.

    Attributes
    ----------
    table : pandas.DataFrame
        The file's rows and columns as read.
    t_s : ndarray, shape (M,)
        Truth-clock times (``t_truth_s`` when the file has it), increasing within a flight.
    throw, flight : ndarray of int, shape (M,)
        ``flight`` is a 0-based index unique over the file, contiguous in time.
    position_m, velocity_mps, sigma_position_m, sigma_velocity_mps : ndarray, shape (M, 3)
    delta_v_mps : ndarray, shape (M,)
        The eq. 12 bound of each sample's flight (NaN when the file does not give it).
    flight_start, flight_stop : ndarray of int, shape (K,)
        Index range ``[start, stop)`` of each flight.
    recorded_offset_s : float
        ``t_truth_s - t_s`` of a file written with a clock offset (NaN without ``t_truth_s``).
    source : str
        The file, for messages.
    """

    table: pd.DataFrame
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
    recorded_offset_s: float = float("nan")
    source: str = "truth"


def load_truth(path: str | os.PathLike) -> TruthTable:
    """Read and validate a ``truth.csv`` (see the module docstring).

    Raises
    ------
    TruthFileError
        Unreadable file, missing columns, non-numeric or NaN values (naming the file, column
        and row), overlapping flights, a time repeated within a flight.
    """
    try:
        table = read_table(path, TRUTH_COLUMNS)
    except InputError as exc:
        raise TruthFileError(exc.message, exc.source) from None
    return validate_truth(table, str(path))


def validate_truth(table: pd.DataFrame, source: str = "truth") -> TruthTable:
    """Check a table with :data:`hitme.schemas.TRUTH_COLUMNS` (``flight``,
    ``delta_v_bound_mps``, ``t_truth_s`` optional) and index its flights.

    Raises
    ------
    TruthFileError
        Missing columns, fewer than 2 samples, NaN, flights that overlap in time, duplicate
        times within a flight.
    """
    missing = [c for c in TRUTH_COLUMNS if c not in table.columns]
    if missing:
        raise TruthFileError(f"missing column(s) {', '.join(missing)}", source)
    if len(table) < 2:
        raise TruthFileError("needs at least 2 samples", source)
    numeric = [c for c in TRUTH_COLUMNS if c != "throw"]
    values = table[numeric].to_numpy(dtype=np.float64)
    if not np.isfinite(values).all():
        row = int(np.flatnonzero(~np.isfinite(values).all(axis=1))[0])
        raise TruthFileError(f"NaN or infinite value at data row {row + 1}", source)
    has_flight = "flight" in table.columns
    # Flights are functions of the truth clock: t_truth_s when the file echoes a tracker's
    # times in t_s.
    time_col = TRUTH_CLOCK_COLUMN if TRUTH_CLOCK_COLUMN in table.columns else "t_s"
    t_raw = pd.to_numeric(table[time_col], errors="coerce").to_numpy(dtype=np.float64)
    if not np.isfinite(t_raw).all():
        row = int(np.flatnonzero(~np.isfinite(t_raw))[0])
        raise TruthFileError(f"column {time_col} has a bad value at data row {row + 1}", source)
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
    start, stop = _flight_ranges(tab, t, throw, vel, has_flight, source)
    flight = np.repeat(np.arange(len(start)), stop - start)
    same = (np.diff(t) <= EXACT_TOL_S) & (np.diff(flight) == 0)
    if same.any():
        i = int(np.flatnonzero(same)[0])
        raise TruthFileError(f"duplicate time t_s = {t[i]:.6g} within one flight", source)
    delta_v = (
        tab[DELTA_V_COLUMN].to_numpy(dtype=np.float64)
        if DELTA_V_COLUMN in tab.columns else np.full(len(t), np.nan)
    )
    return TruthTable(
        table=table, t_s=t, throw=throw_codes[throw].astype(np.int64),
        flight=flight.astype(np.int64), position_m=tab[POSITION_COLUMNS].to_numpy(dtype=np.float64),
        velocity_mps=vel, sigma_position_m=tab[SIGMA_POSITION_COLUMNS].to_numpy(dtype=np.float64),
        sigma_velocity_mps=tab[SIGMA_VELOCITY_COLUMNS].to_numpy(dtype=np.float64),
        delta_v_mps=delta_v, flight_start=start, flight_stop=stop, recorded_offset_s=recorded,
        source=source,
    )


def _flight_ranges(tab: pd.DataFrame, t: NDArray, throw: NDArray, vel: NDArray,
                   has_flight: bool, source: str) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """``[start, stop)`` of each flight of the time-sorted samples."""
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
    if has_flight:
        seg_key = key.ravel()[start]
        if len(np.unique(seg_key)) != len(seg_key):
            raise TruthFileError(
                "flights overlap in time (two throws at once?); one ball at a time expected",
                source,
            )
    return start, stop


def truth_to_tum(samples: pd.DataFrame) -> str:
    """The positions of a truth table as TUM text with identity orientations.

    Examples
    --------
    >>> df = pd.DataFrame({"t_s": [0.5], "x_m": [1.0], "y_m": [2.0], "z_m": [0.25]})
    >>> print(truth_to_tum(df), end="")
    # timestamp tx ty tz qx qy qz qw
    0.500000000 1.000000000000 2.000000000000 0.250000000000 0 0 0 1
    """
    out = io.StringIO()
    out.write("# timestamp tx ty tz qx qy qz qw\n")
    t = samples["t_s"].to_numpy(dtype=float)
    xyz = samples[["x_m", "y_m", "z_m"]].to_numpy(dtype=float)
    for ti, (x, y, z) in zip(t, xyz, strict=True):
        out.write(f"{ti:.9f} {x:.12f} {y:.12f} {z:.12f} 0 0 0 1\n")
    return out.getvalue()


def save_truth(path: str | os.PathLike, samples: pd.DataFrame,
               fmt: TruthFormat | str = TruthFormat.CSV) -> None:
    """Write a truth table atomically as ``csv`` (all columns) or ``tum`` (positions).

    A command passes the staged path of its :class:`hitme.outputs.Outputs`, which checked
    beforehand that the file may be written.
    """
    fmt = TruthFormat(fmt)
    if fmt is TruthFormat.CSV:
        write_csv_atomic(path, samples, float_format=TRUTH_FLOAT_FORMAT)
    else:
        write_text_atomic(path, truth_to_tum(samples))
