"""File I/O at the edges: atomic writes, no silent overwrite, validated table reads.

Annotations are hours of a person's work, so every write goes to a temporary file in the
destination folder and is renamed into place only when complete (DESIGN.md, "Bad input and
user data"); an existing file is replaced only when the caller says so.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from hitme.errors import InputError, OverwriteError


def check_writable(path: str | os.PathLike, force: bool = False) -> Path:
    """Refuse to replace an existing file unless ``force``; return the path.

    Raises
    ------
    OverwriteError
        When ``path`` exists and ``force`` is false.
    """
    p = Path(path)
    if p.is_dir():
        raise InputError("is a folder, not a file", str(p))
    if p.exists() and not force:
        raise OverwriteError("exists; refusing to overwrite it (pass --force to replace it)", str(p))
    if p.parent and not p.parent.exists():
        raise InputError("output folder does not exist", str(p.parent))
    return p


def check_figure_path(path: str | os.PathLike, force: bool = False) -> Path:
    """:func:`check_writable` for a figure: its suffix must name a format matplotlib writes.

    Checked before any work, so a typo in ``--plot fig.pgn`` costs nothing.

    Examples
    --------
    >>> check_figure_path("/tmp/does-not-exist-fig3.png").suffix
    '.png'
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    p = check_writable(path, force)
    formats = FigureCanvasAgg(Figure()).get_supported_filetypes()
    if p.suffix.lstrip(".").lower() not in formats:
        raise InputError(f"cannot write a figure with suffix {p.suffix!r}; use one of "
                         f"{', '.join('.' + f for f in sorted(formats))}", str(p))
    return p


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    On any exception the temporary file is removed and ``path`` is left untouched.
    """
    dest = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=".tmp", dir=dest.parent or ".")
    os.close(fd)
    # mkstemp creates 0600; give the result the mode an ordinary open() would (0666 & ~umask).
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, dest)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_csv_atomic(path: str | os.PathLike, table: pd.DataFrame, float_format: str = "%.9g") -> None:
    """Write a table as CSV atomically, without the index."""
    with atomic_path(path) as tmp:
        table.to_csv(tmp, index=False, float_format=float_format)


def read_table(
    path: str | os.PathLike,
    required: Sequence[str],
    *,
    numeric: Sequence[str] | None = None,
    allow_nan: bool = False,
) -> pd.DataFrame:
    """Read a CSV and check the columns a contract requires.

    Parameters
    ----------
    path : path-like
        The CSV file.
    required : sequence of str
        Columns that must be present.
    numeric : sequence of str, optional
        Columns that must parse as numbers (default: all of ``required``).
    allow_nan : bool
        When false, a missing or NaN value in a numeric column is an error naming the row.

    Raises
    ------
    InputError
        Unreadable file, missing columns, non-numeric or NaN values; the message names the
        file and the first offending column and row.
    """
    p = Path(path)
    if p.is_dir():
        raise InputError("is a folder, not a CSV file", str(p))
    if not p.is_file():
        raise InputError("no such file", str(p))
    try:
        table = pd.read_csv(p, comment="#", skipinitialspace=True)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise InputError(f"not a readable CSV table ({type(exc).__name__})", str(p)) from None
    table.columns = [str(c).strip() for c in table.columns]
    missing = [c for c in required if c not in table.columns]
    if missing:
        raise InputError(
            f"missing column(s) {', '.join(missing)} (has: {', '.join(table.columns)})", str(p)
        )
    if len(table) == 0:
        raise InputError("has a header but no rows", str(p))
    for col in required if numeric is None else numeric:
        if col not in table.columns:
            continue
        values = pd.to_numeric(table[col], errors="coerce")
        bad = values.isna() & table[col].notna()
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0])
            raise InputError(
                f"column {col} has a non-numeric value {table[col].iloc[row]!r} at data row {row + 1}",
                str(p),
            )
        if not allow_nan and values.isna().any():
            row = int(np.flatnonzero(values.isna().to_numpy())[0])
            raise InputError(f"column {col} has an empty or NaN value at data row {row + 1}", str(p))
        table[col] = values.astype(float)
    return table
