"""A tracker's ``run.csv``: read and validate once, write (docs/formats.md).

A run is ``t_s, x_m, y_m, z_m`` and optionally ``vx_mps, vy_mps, vz_mps``, one row per
tracker sample, in frame P unless the report is told otherwise. Everything that would make
scores meaningless is caught here, before any output exists:

- missing columns, non-numeric values (:func:`hitme.fileio.read_table`);
- rows with NaN or infinite values: counted and dropped with a warning, or an error when
  ``strict`` (a velocity that is NaN in a row whose position is fine keeps the position
  and drops only the velocity);
- timestamps that go backwards, or repeat: an error naming the row (a tracker that emits
  two estimates for one frame has a bug the report must not hide);
- positions that look like millimetres (median distance from the origin above
  :data:`MM_SUSPECT_M` metres): an error that points at ``--units mm``;
- finite but physically absurd values (a coordinate beyond :data:`MAX_POSITION_M` or a
  velocity component beyond :data:`MAX_VELOCITY_MPS`, in metres after ``--units``): treated
  like NaN — the row (or only its velocity) dropped with one warning naming the rows, an
  error when ``strict`` — so that one corrupt value cannot overflow every statistic.

:func:`load_run_times` reads only the timestamps (what ``estimate truth --at run.csv``
samples at), with the same time checks.
"""

from __future__ import annotations

import enum
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from hitme.errors import InputError, RunFileError
from hitme.fileio import read_table, write_csv_atomic
from hitme.schemas import RUN_COLUMNS, RUN_VELOCITY_COLUMNS

if TYPE_CHECKING:
    import pandas as pd

MM_SUSPECT_M = 50.0
"""A ball tracked by a robot's webcam is metres away: a median distance from the origin
above this many 'metres' is a file in millimetres."""

M_SUSPECT_MM = 0.02
"""With ``--units mm``, a median distance below this many metres (20 mm) is a file in metres."""

MAX_POSITION_M = 1000.0
"""No coordinate of a ball a webcam tracks is a kilometre from the grid: beyond this a value
is corrupt (dropped like NaN)."""

MAX_VELOCITY_MPS = 1000.0
"""No thrown ball moves at 1 km/s (three times the speed of sound): beyond this a velocity
component is corrupt (dropped like NaN)."""

RUN_FLOAT_FORMAT = "%.9g"


class LengthUnit(enum.Enum):
    """The length unit of a run file's columns (velocities per second)."""

    M = "m"
    MM = "mm"

    @property
    def metres(self) -> float:
        """Metres per file unit."""
        return {"m": 1.0, "mm": 1e-3}[self.value]


@dataclass(frozen=True)
class RunTable:
    """A validated tracker run, in SI units, in the frame of its file.

    Attributes
    ----------
    name : str
        A label for tables (the file's stem unless the caller names it).
    path : Path
        The file read.
    t_s : ndarray, shape (N,)
        Strictly increasing timestamps on the tracker's clock.
    position_m : ndarray, shape (N, 3)
    velocity_mps : ndarray, shape (N, 3) or None
        The tracker's own velocities when the file has them (NaN where a row had none).
    dropped_rows : int
        Rows dropped for NaN / infinite time or position.
    dropped_velocity_rows : int
        Rows whose position was kept but whose velocity was NaN.
    warnings : tuple of str
    """

    name: str
    path: Path
    t_s: NDArray[np.float64]
    position_m: NDArray[np.float64]
    velocity_mps: NDArray[np.float64] | None
    dropped_rows: int = 0
    dropped_velocity_rows: int = 0
    warnings: tuple[str, ...] = field(default_factory=tuple)

    @property
    def n(self) -> int:
        return len(self.t_s)

    @property
    def has_velocity(self) -> bool:
        return self.velocity_mps is not None


@dataclass(frozen=True)
class RunTimes:
    """The timestamps of a ``run.csv`` (all rows, strictly increasing), and the file."""

    path: Path
    t_s: NDArray[np.float64]


def _read(p: Path, columns: list[str] | tuple[str, ...]) -> pd.DataFrame:
    try:
        return read_table(p, columns, allow_nan=True)
    except InputError as exc:
        raise RunFileError(exc.message, exc.source) from None


def _check_increasing(t_s: NDArray[np.float64], rows: NDArray[np.int64], p: Path) -> None:
    """Timestamps must increase strictly; ``rows`` are their 0-based data rows."""
    dt = np.diff(t_s)
    if (dt < 0).any():
        i = int(np.flatnonzero(dt < 0)[0])
        raise RunFileError(
            f"timestamps go backwards at data row {rows[i + 1] + 1} "
            f"(t_s {t_s[i + 1]:.6g} after {t_s[i]:.6g}); sort the file by t_s",
            str(p),
        )
    if (dt == 0).any():
        i = int(np.flatnonzero(dt == 0)[0])
        raise RunFileError(
            f"duplicate timestamp t_s = {t_s[i]:.6g} at data rows {rows[i] + 1} and "
            f"{rows[i + 1] + 1}; one estimate per frame expected",
            str(p),
        )


def load_run_times(path: str | os.PathLike) -> RunTimes:
    """The ``t_s`` column of a run file: finite and strictly increasing.

    Raises
    ------
    RunFileError
        Missing ``t_s``, a non-numeric, NaN or infinite time, times that go backwards or
        repeat.
    """
    p = Path(path)
    t_s = _read(p, ["t_s"])["t_s"].to_numpy(dtype=np.float64)
    bad = ~np.isfinite(t_s)
    if bad.any():
        raise RunFileError(f"column t_s has an empty, NaN or infinite value at data row "
                           f"{int(np.flatnonzero(bad)[0]) + 1}", str(p))
    _check_increasing(t_s, np.arange(len(t_s)), p)
    return RunTimes(p, t_s)


def load_run(
    path: str | os.PathLike,
    *,
    units: LengthUnit | str = LengthUnit.M,
    strict: bool = False,
    name: str | None = None,
) -> RunTable:
    """Read and validate one ``run.csv`` (the checks of the module docstring).

    Parameters
    ----------
    path : path-like
    units : LengthUnit or {"m", "mm"}
        Unit of the position (and velocity, per second) columns of the file.
    strict : bool
        Make NaN rows an error instead of a warned drop.
    name : str, optional
        Label of the run; the file's stem by default.

    Raises
    ------
    RunFileError
        Any of the problems listed in the module docstring, naming the file.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (d / "run.csv").write_text("t_s,x_m,y_m,z_m\\n0,0,2,1\\n0.1,nan,2,1\\n0.2,0,2,1\\n")
    >>> run = load_run(d / "run.csv")
    >>> run.n, run.dropped_rows, run.has_velocity
    (2, 1, False)
    """
    unit = LengthUnit(units)
    p = Path(path)
    table = _read(p, RUN_COLUMNS)
    vel_cols = [c for c in RUN_VELOCITY_COLUMNS if c in table.columns]
    if vel_cols and len(vel_cols) != len(RUN_VELOCITY_COLUMNS):
        missing = [c for c in RUN_VELOCITY_COLUMNS if c not in vel_cols]
        raise RunFileError(
            f"has velocity column(s) {', '.join(vel_cols)} but not {', '.join(missing)}", str(p)
        )
    if vel_cols:
        table = _read(p, RUN_COLUMNS + RUN_VELOCITY_COLUMNS)
    t_s = table["t_s"].to_numpy(dtype=np.float64)
    pos = table[list(RUN_COLUMNS[1:])].to_numpy(dtype=np.float64)
    vel = table[list(RUN_VELOCITY_COLUMNS)].to_numpy(dtype=np.float64) if vel_cols else None
    scale = unit.metres
    _check_units(p, pos[np.isfinite(t_s) & np.isfinite(pos).all(axis=1)], unit)
    pos_m, vel_mps = pos * scale, None if vel is None else vel * scale
    rows, n_bad, n_bad_vel, warnings = _usable_rows(p, t_s, pos_m, vel_mps, strict)
    t_s, pos_m = t_s[rows], pos_m[rows]
    if vel_mps is not None:
        vel_mps = vel_mps[rows]
        vel_mps[(np.abs(vel_mps) > MAX_VELOCITY_MPS).any(axis=1)] = np.nan
    _check_increasing(t_s, rows, p)
    return RunTable(
        name=name or p.stem, path=p, t_s=t_s, position_m=pos_m, velocity_mps=vel_mps,
        dropped_rows=n_bad, dropped_velocity_rows=n_bad_vel, warnings=tuple(warnings),
    )


def _data_rows(mask: NDArray[np.bool_]) -> str:
    """``data row 5`` / ``data rows 5, 9, 12 (and 3 more)`` for the True entries of ``mask``."""
    idx = np.flatnonzero(mask) + 1
    shown = ", ".join(str(i) for i in idx[:5])
    more = f" (and {len(idx) - 5} more)" if len(idx) > 5 else ""
    return f"data row{'s' if len(idx) > 1 else ''} {shown}{more}"


def _usable_rows(p: Path, t_s: NDArray, pos_m: NDArray, vel_mps: NDArray | None,
                 strict: bool) -> tuple[NDArray[np.int64], int, int, list[str]]:
    """The rows kept (finite time, finite and physically possible position), the counts
    dropped, and the warnings (``pos_m``, ``vel_mps`` in metres)."""
    warnings: list[str] = []
    finite = np.isfinite(t_s) & np.isfinite(pos_m).all(axis=1)
    with np.errstate(invalid="ignore"):
        absurd = finite & (np.abs(pos_m) > MAX_POSITION_M).any(axis=1)
        bad_vel = np.zeros(len(t_s), bool)
        absurd_vel = np.zeros(len(t_s), bool)
        if vel_mps is not None:
            bad_vel = finite & ~absurd & ~np.isfinite(vel_mps).all(axis=1)
            absurd_vel = (finite & ~absurd & ~bad_vel
                          & (np.abs(vel_mps) > MAX_VELOCITY_MPS).any(axis=1))
    bad_row = ~finite | absurd
    n_bad, n_bad_vel = int(bad_row.sum()), int((bad_vel | absurd_vel).sum())
    if strict and (n_bad or n_bad_vel):
        first = int(np.flatnonzero(bad_row | bad_vel | absurd_vel)[0])
        raise RunFileError(
            f"{n_bad + n_bad_vel} row(s) with NaN, infinite or absurd values (beyond "
            f"{MAX_POSITION_M:g} m or {MAX_VELOCITY_MPS:g} m/s), first at data row {first + 1} "
            "(--strict)",
            str(p),
        )
    if (~finite).any():
        warnings.append(
            f"{p}: dropped {int((~finite).sum())} of {len(t_s)} row(s) with NaN or infinite "
            f"time or position (first at data row {int(np.flatnonzero(~finite)[0]) + 1})"
        )
    if absurd.any():
        warnings.append(f"{p}: dropped {_data_rows(absurd)}: a coordinate beyond "
                        f"{MAX_POSITION_M:g} m (not a ball's position; corrupt)")
    if bad_vel.any():
        warnings.append(f"{p}: {int(bad_vel.sum())} row(s) have no velocity; v_error skips them")
    if absurd_vel.any():
        warnings.append(f"{p}: ignored the velocity of {_data_rows(absurd_vel)}: a component "
                        f"beyond {MAX_VELOCITY_MPS:g} m/s (corrupt); v_error skips them")
    rows = np.flatnonzero(~bad_row)
    if len(rows) < 2:
        raise RunFileError(f"only {len(rows)} usable row(s); need at least 2", str(p))
    return rows, n_bad, n_bad_vel, warnings


def _check_units(p: Path, pos: NDArray[np.float64], unit: LengthUnit) -> None:
    if len(pos) == 0:
        return
    # the median is robust to a few absurd rows; their squares may overflow to inf (ignored)
    with np.errstate(over="ignore", invalid="ignore"):
        median_m = float(np.median(np.sqrt(np.sum(pos**2, axis=1)))) * unit.metres
    if unit is LengthUnit.M and median_m > MM_SUSPECT_M:
        raise RunFileError(
            f"positions look like millimetres (median distance from the origin "
            f"{median_m:.4g}); pass --units mm",
            str(p),
        )
    if unit is LengthUnit.MM and median_m < M_SUSPECT_MM:
        raise RunFileError(
            f"with --units mm the median distance from the origin is only {median_m:.3g} m; "
            "the file looks like metres: drop --units mm",
            str(p),
        )


def save_run(path: str | os.PathLike, run: RunTable) -> None:
    """Write a run atomically in metres (``t_s, x_m, y_m, z_m`` and the velocities it has)."""
    columns = {"t_s": run.t_s}
    columns.update({c: run.position_m[:, i] for i, c in enumerate(RUN_COLUMNS[1:])})
    if run.velocity_mps is not None:
        columns.update({c: run.velocity_mps[:, i] for i, c in enumerate(RUN_VELOCITY_COLUMNS)})
    write_csv_atomic(path, columns, float_format=RUN_FLOAT_FORMAT)
