"""``bounces.csv``: read, validate once, write (docs/formats.md).

One row per bounce. Each row is checked for finite values, whole ``throw`` and ``bounce``
numbers, non-negative sigmas, correlations in [-1, 1] with a positive semi-definite 3x3
covariance, an ``event`` of ``bounce`` or ``release`` (release only as a throw's first row) and
a ``source`` of ``auto`` or ``manual``. Then ``(throw, bounce)`` must be unique, and two throws
may not overlap in time (mixed throws). Times within a throw are checked per flight by
``estimate`` (a flight's τ must be positive).

A hand-clicked list (Kinovea, Tracker: ``t_s, x_m, y_m`` only) is read with default sigmas
(:func:`with_default_sigmas`): the missing sigma columns are filled from the given values,
``throw`` is 1 and ``bounce`` the time order when absent, and every row becomes
``source=manual`` (a person's error bars); without the values the file is refused in one line
naming the options.

With ``skip_bad`` a bad row is warned about (:class:`hitme.errors.SkippedRowWarning`) and
marked unusable instead of raising, so the flights touching it are dropped, never bridged.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from hitme.errors import BouncesFileError, InputError, SkippedRowWarning
from hitme.fileio import read_table, write_csv_atomic
from hitme.schemas import (
    BOUNCE_CORRELATION_COLUMNS,
    BOUNCE_SOURCES,
    BOUNCES_COLUMNS,
    SHARED_TIME_COLUMN,
)

BOUNCE_REQUIRED: tuple[str, ...] = (
    "throw", "bounce", "t_s", "x_m", "y_m", "sigma_t_s", "sigma_x_m", "sigma_y_m",
)
"""The columns every reader needs; docs/formats.md lists ``frame``, ``confidence`` and ``source`` as
well (required with ``complete=True``, carried along otherwise)."""

COMPLETE_NUMERIC: tuple[str, ...] = (*BOUNCE_REQUIRED, "frame", "confidence")
"""Numeric columns of a complete table (every docs/formats.md column but ``source``)."""

EVENTS: tuple[str, ...] = ("bounce", "release")
"""Values of the optional ``event`` column."""

HAND_CLICKED_REQUIRED: tuple[str, ...] = ("t_s", "x_m", "y_m")
"""What a hand-clicked list must have; the rest can be defaulted (:func:`with_default_sigmas`)."""

SIGMA_OPTIONS: dict[str, str] = {
    "sigma_t_s": "--default-sigma-ms", "sigma_x_m": "--default-sigma-mm",
    "sigma_y_m": "--default-sigma-mm",
}
"""The option of the commands that read bounces (estimate, report) filling each sigma column."""

BOUNCES_FLOAT_FORMAT = "%.9g"
"""How :func:`save_bounces` writes floats (what ``annotate`` has always written)."""


@dataclass(frozen=True, eq=False)
class BounceTable:
    """A validated ``bounces.csv``.

    Attributes
    ----------
    table : pandas.DataFrame
        The rows and columns as given (file order, every column kept, the numeric ones as
        floats): what an editor of the table (``annotate``) changes and writes back.
    rows : pandas.DataFrame
        The validated view that flights are built from: sorted by ``(throw, bounce)`` with
        integer-valued ``throw`` and ``bounce``, an ``event`` column, the correlation columns
        (0 when absent), ``data_row`` (the 1-based data row of the input, for messages) and
        ``usable`` (False for rows skipped under ``skip_bad``).
    source : str or None
        The file (or a name for messages).
    """

    table: pd.DataFrame
    rows: pd.DataFrame
    source: str | None = None

    def __len__(self) -> int:
        return len(self.rows)

    @property
    def usable(self) -> NDArray[np.bool_]:
        """Which rows of :attr:`rows` are usable."""
        return self.rows["usable"].to_numpy(dtype=bool)


def fail_or_warn(message: str, source: str | None, skip_bad: bool,
                 error: type[Exception] = BouncesFileError,
                 warning: type[Warning] = SkippedRowWarning) -> None:
    """Raise ``error(message, source)``, or with ``skip_bad`` warn that it is skipped."""
    if not skip_bad:
        raise error(message, source)
    where = f"{source}: " if source else ""
    warnings.warn(warning(f"{where}{message}; skipped"), stacklevel=3)


def load_bounces(path: str | os.PathLike, *, skip_bad: bool = False,
                 complete: bool = False, default_sigma_m: float | None = None,
                 default_sigma_s: float | None = None) -> BounceTable:
    """Read and validate a ``bounces.csv``.

    Parameters
    ----------
    path : path-like
        The CSV file.
    skip_bad : bool
        Warn and mark unusable the rows with NaN, negative sigmas, duplicate numbers, an
        unknown source or an overlapping throw, instead of raising.
    complete : bool
        Require every docs/formats.md column (``frame``, ``confidence``, ``source`` too), with
        ``frame`` and ``confidence`` numeric and finite: the contract of a table that will be
        edited and written back.
    default_sigma_m, default_sigma_s : float, optional
        For a table without sigma columns (a hand-clicked list): the 1-sigma of every floor
        point (m) and bounce time (s); see :func:`with_default_sigmas`. Not with ``complete``.

    Returns
    -------
    BounceTable

    Raises
    ------
    BouncesFileError
        Unreadable file, missing columns, non-numeric values, or (without ``skip_bad``) any
        bad row, with the file and data row named.
    """
    required = BOUNCES_COLUMNS if complete else HAND_CLICKED_REQUIRED
    numeric = COMPLETE_NUMERIC if complete else BOUNCE_REQUIRED
    try:
        table = read_table(path, required, numeric=numeric, allow_nan=True)
    except InputError as exc:
        raise BouncesFileError(exc.message, exc.source) from None
    if not complete:
        table = with_default_sigmas(table, str(path), default_sigma_m, default_sigma_s)
    return validate_bounces(table, source=str(path), skip_bad=skip_bad, complete=complete)


def with_default_sigmas(table: pd.DataFrame, source: str | None,
                        sigma_m: float | None, sigma_s: float | None) -> pd.DataFrame:
    """A hand-clicked list completed: missing sigma columns filled with ``sigma_m`` (x, y) and
    ``sigma_s`` (t), ``throw`` 1 and ``bounce`` numbered in time order when absent, and every
    row ``source=manual``; a table with every sigma column is returned as it is.

    Raises
    ------
    BouncesFileError
        A sigma column is missing and its value was not given (naming the options).

    Examples
    --------
    >>> t = pd.DataFrame({"t_s": [0.9, 0.2], "x_m": [1.0, 2.0], "y_m": [0.5, 0.5]})
    >>> out = with_default_sigmas(t, "clicks.csv", 0.01, 0.005)
    >>> out[["throw", "bounce", "sigma_x_m", "sigma_t_s", "source"]].values.tolist()
    [[1, 2, 0.01, 0.005, 'manual'], [1, 1, 0.01, 0.005, 'manual']]
    """
    missing = [c for c in SIGMA_OPTIONS if c not in table.columns]
    if not missing:  # not a hand-clicked list: its other columns are checked as they are
        return table
    given = {"sigma_t_s": sigma_s, "sigma_x_m": sigma_m, "sigma_y_m": sigma_m}
    lacking = [c for c in missing if given[c] is None]
    if lacking:
        options = sorted({SIGMA_OPTIONS[c] for c in lacking}, reverse=True)
        raise BouncesFileError(
            f"has no {', '.join(lacking)} column (a hand-clicked list?): give the 1-sigma "
            f"with {' and '.join(options)}", source)
    out = table.copy()
    for c in missing:
        out[c] = float(given[c])
    if "throw" not in out:
        out["throw"] = 1
    if "bounce" not in out:
        order = pd.to_numeric(out["t_s"], errors="coerce")
        out["bounce"] = order.groupby(out["throw"]).rank(method="first").fillna(0).astype(int)
    out["source"] = "manual"  # the error bars are a person's, not the automatic pass's
    return out


def save_bounces(path: str | os.PathLike,
                 bounces: BounceTable | pd.DataFrame | Mapping[str, ArrayLike]) -> None:
    """Write a bounce table atomically: a :class:`BounceTable`'s :attr:`~BounceTable.table`
    as it is, or a DataFrame or a mapping of columns (what ``annotate`` builds), floats by
    :data:`BOUNCES_FLOAT_FORMAT`.

    A command passes the staged path of its :class:`hitme.outputs.Outputs`, which checked
    beforehand that the file may be written.
    """
    table = bounces.table if isinstance(bounces, BounceTable) else bounces
    write_csv_atomic(path, table, float_format=BOUNCES_FLOAT_FORMAT)


KEPT_ROW = "_kept_row"
"""Column of a merged table: the 0-based data row of the existing file a row was kept from
(NaN for a new row); :func:`bounces_csv_text` gives those rows back as they were written."""


@dataclass(frozen=True)
class BouncesText:
    """A ``bounces.csv`` as it was written: line ending, header, each data row's text.

    What ``--merge`` needs to give a person's rows back byte for byte instead of parsing and
    reformatting them (which would round their values to :data:`BOUNCES_FLOAT_FORMAT`).
    """

    newline: str
    header_line: str
    header: tuple[str, ...]
    lines: tuple[str, ...]
    fields: tuple[tuple[str, ...], ...]


def read_bounces_text(path: str | os.PathLike, rows: int) -> BouncesText | None:
    """The text of ``path``'s data rows, or None when they do not match ``rows`` parsed rows
    one to one (quoted line breaks): the caller then formats the values instead."""
    import csv

    raw = Path(path).read_bytes().decode("utf-8", errors="surrogateescape")
    lines = [ln for ln in raw.splitlines(keepends=True)
             if ln.strip() and not ln.lstrip().startswith("#")]
    if len(lines) != rows + 1:
        return None
    newline = "\r\n" if lines[0].endswith("\r\n") else "\n"
    bare = [ln.rstrip("\r\n") for ln in lines]
    fields = [tuple(f.strip() for f in next(csv.reader([ln]), [])) for ln in bare]
    return BouncesText(newline, bare[0], fields[0], tuple(bare[1:]), tuple(fields[1:]))


def bounces_csv_text(table: pd.DataFrame, kept: BouncesText | None = None) -> str:
    """The CSV text of a bounce table whose :data:`KEPT_ROW` rows come from ``kept``.

    A kept row is given back as its line of ``kept`` when the columns are the same and its
    ``bounce`` number did not change; otherwise its cells are the texts it had (the new
    number in ``bounce``). Other rows are formatted by :data:`BOUNCES_FLOAT_FORMAT`; the
    line ending is ``kept``'s (a CRLF file stays CRLF).
    """
    from hitme.fileio import csv_cells, csv_line

    rows_from = table[KEPT_ROW].to_numpy(dtype=float) if KEPT_ROW in table else \
        np.full(len(table), np.nan)
    plain = table.drop(columns=[KEPT_ROW], errors="ignore")
    names, cells = csv_cells({c: plain[c].to_numpy() for c in plain.columns},
                             BOUNCES_FLOAT_FORMAT)
    newline = kept.newline if kept is not None else "\n"
    same_header = kept is not None and kept.header == tuple(names)
    out = [kept.header_line + newline if same_header else csv_line(names, newline)]
    for row, k in zip(cells, rows_from, strict=True):
        if kept is None or not np.isfinite(k):
            out.append(csv_line(row, newline))
            continue
        given = dict(zip(kept.header, kept.fields[int(k)], strict=False))
        bounce = given.get("bounce", "")
        renumbered = _as_number(bounce) != _as_number(row[names.index("bounce")])
        if same_header and not renumbered:
            out.append(kept.lines[int(k)] + newline)
            continue
        text = [row[i] if n == "bounce" and renumbered else given.get(n, row[i])
                for i, n in enumerate(names)]
        out.append(csv_line(text, newline))
    return "".join(out)


def _as_number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def as_bounce_table(bounces: BounceTable | pd.DataFrame, *, source: str | None = None,
                    skip_bad: bool = False) -> BounceTable:
    """``bounces`` itself when already validated, else :func:`validate_bounces` of it."""
    if isinstance(bounces, BounceTable):
        return bounces
    return validate_bounces(bounces, source=source, skip_bad=skip_bad)


def validate_bounces(
    table: pd.DataFrame, *, source: str | None = None, skip_bad: bool = False,
    complete: bool = False,
) -> BounceTable:
    """Check a bounce table (see the module docstring for the checks).

    Parameters
    ----------
    table : pandas.DataFrame
        At least the columns of :data:`BOUNCE_REQUIRED` (all of docs/formats.md's with ``complete``).
    source : str, optional
        The file name for messages.
    skip_bad : bool
        Warn and mark bad rows unusable instead of raising.
    complete : bool
        As in :func:`load_bounces`.

    Returns
    -------
    BounceTable

    Raises
    ------
    BouncesFileError
        On the first problem, naming the data row, unless ``skip_bad``.

    Examples
    --------
    >>> t = pd.DataFrame({"throw": 1, "bounce": [2, 1], "t_s": [1.0, 0.0], "x_m": 0.0,
    ...                   "y_m": 0.0, "sigma_t_s": 0.0, "sigma_x_m": 0.0, "sigma_y_m": 0.0})
    >>> validate_bounces(t).rows[["bounce", "data_row", "usable"]].values.tolist()
    [[1.0, 2, True], [2.0, 1, True]]
    """
    required = BOUNCES_COLUMNS if complete else BOUNCE_REQUIRED
    missing = [c for c in required if c not in table.columns]
    if missing:
        raise BouncesFileError(
            f"missing column(s) {', '.join(missing)} (has: {', '.join(map(str, table.columns))})",
            source,
        )
    if len(table) == 0:
        raise BouncesFileError("has no bounce rows", source)
    checked = COMPLETE_NUMERIC if complete else BOUNCE_REQUIRED
    out = _with_defaults(table, checked)
    # A table validated before keeps its verdicts: rows already skipped stay skipped without a
    # second warning; the checks run again on the others.
    usable = out["usable"].to_numpy(dtype=bool) if "usable" in out else np.ones(len(out), bool)
    for i in np.flatnonzero(usable):
        problem = _row_problem(out.iloc[i], checked)
        if problem is not None:
            fail_or_warn(f"data row {int(out['data_row'].iloc[i])}: {problem}", source, skip_bad)
            usable[i] = False
    out["usable"] = usable
    out = _sorted(out)
    _check_duplicates(out, source, skip_bad)
    _check_release_rows(out, source, skip_bad)
    _check_throw_overlap(out, source, skip_bad)
    given = table.assign(**{c: pd.to_numeric(table[c], errors="coerce").astype(float)
                            for c in checked})
    return BounceTable(given, out, source)


def _with_defaults(table: pd.DataFrame, numeric: tuple[str, ...]) -> pd.DataFrame:
    """A copy with ``data_row``, numbers as floats, correlations (0 when absent) and ``event``
    (``bounce`` when absent)."""
    out = table.copy()
    if "data_row" not in out.columns:
        out["data_row"] = np.arange(1, len(out) + 1)
    for col in [*numeric, *[c for c in ("z_m",) if c in out]]:
        out[col] = pd.to_numeric(out[col], errors="coerce").astype(float)
    # Optional numbers whose empty cell means 0 (no correlation, a time nothing shares); text
    # becomes NaN, which the row checks refuse.
    for col in (*BOUNCE_CORRELATION_COLUMNS, *[c for c in (SHARED_TIME_COLUMN,) if c in out]):
        if col not in out:
            out[col] = 0.0
        raw = out[col]
        blank = raw.isna() | raw.astype(str).str.strip().eq("")
        out[col] = pd.to_numeric(raw.where(~blank, 0.0), errors="coerce").astype(float)
    if "event" in out:
        out["event"] = out["event"].fillna("bounce").astype(str).str.strip().str.lower()
    else:
        out["event"] = "bounce"
    return out


def _sorted(out: pd.DataFrame) -> pd.DataFrame:
    """Rows by throw and bounce number; a bad row with valid numbers keeps its place, so the
    flights touching it are dropped rather than bridged; rows without numbers sort last."""
    whole = np.isfinite(out["throw"]) & np.isfinite(out["bounce"])
    whole &= (out["throw"] - out["throw"].round()).abs().le(1e-9)
    whole &= (out["bounce"] - out["bounce"].round()).abs().le(1e-9)
    out["throw"] = out["throw"].where(whole).round()
    out["bounce"] = out["bounce"].where(whole).round()
    out = out.assign(_t=out["throw"].fillna(np.inf), _b=out["bounce"].fillna(np.inf))
    out = out.sort_values(["_t", "_b", "data_row"], kind="stable").drop(columns=["_t", "_b"])
    return out.reset_index(drop=True)


def _row_problem(row: pd.Series, finite: tuple[str, ...] = BOUNCE_REQUIRED) -> str | None:
    for col in finite:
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
    shared = row.get(SHARED_TIME_COLUMN, 0.0)
    if not (np.isfinite(shared) and 0.0 <= shared <= row["sigma_t_s"]):
        return f"column {SHARED_TIME_COLUMN} must be in [0, sigma_t_s], got {float(shared)!r}"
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


def shared_time_sigma(row: pd.Series) -> float:
    """This bounce's loading (s) on the time error all bounces share (:data:`SHARED_TIME_COLUMN`;
    0 when absent), at most what leaves its own covariance positive semi-definite.

    Two bounces' times then covary by the product of their loadings: a flight between them
    is shifted in time as a whole by it, its duration not at all.
    """
    c = float(row.get(SHARED_TIME_COLUMN, 0.0))  # validated: in [0, sigma_t_s]
    if c <= 0.0:
        return 0.0
    cov = bounce_covariance(row)
    b = cov[0, 1:]
    # What t must keep of its own variance for the (t, x, y) covariance without the shared
    # part to stay positive semi-definite: the Schur complement's floor.
    floor = float(b @ np.linalg.pinv(cov[1:, 1:]) @ b)
    return float(min(c, np.sqrt(max(cov[0, 0] - floor, 0.0))))


def _check_duplicates(table: pd.DataFrame, source: str | None, skip_bad: bool) -> None:
    numbered = table.index[np.isfinite(table["throw"]) & np.isfinite(table["bounce"])
                           & table["usable"]]
    keys = table.loc[numbered, ["throw", "bounce"]]
    for i in numbered[keys.duplicated().to_numpy()]:
        row = table.loc[i]
        twins = numbered[(keys["throw"] == row["throw"]).to_numpy()
                         & (keys["bounce"] == row["bounce"]).to_numpy()]
        fail_or_warn(
            f"data rows {', '.join(str(int(table.loc[j, 'data_row'])) for j in twins)}: "
            f"throw {int(row['throw'])} bounce {int(row['bounce'])} appears more than once "
            "(which one is right is unknown)", source, skip_bad)
        table.loc[twins, "usable"] = False


def _check_release_rows(table: pd.DataFrame, source: str | None, skip_bad: bool) -> None:
    good = table[table["usable"]]
    for _, rows in good.groupby("throw", sort=False):
        for pos, (i, row) in enumerate(rows.iterrows()):
            if row["event"] == "release" and pos > 0:
                fail_or_warn(
                    f"data row {int(row['data_row'])}: a release can only be the first event "
                    f"of throw {int(row['throw'])}", source, skip_bad)
                table.loc[i, "usable"] = False


def _check_throw_overlap(table: pd.DataFrame, source: str | None, skip_bad: bool) -> None:
    good = table[table["usable"]]
    spans = good.groupby("throw")["t_s"].agg(["min", "max"]).sort_values("min")
    latest_end, latest_throw = -np.inf, None
    for throw, (start, end) in spans.iterrows():
        if start <= latest_end:
            fail_or_warn(
                f"throws {int(latest_throw)} and {int(throw)} overlap in time (throw {int(throw)} "
                f"starts at {start:.6f} s, before throw {int(latest_throw)} ends at "
                f"{latest_end:.6f} s): mixed throws", source, skip_bad)
            table.loc[table["throw"] == throw, "usable"] = False
            continue
        latest_end, latest_throw = end, throw

