"""File I/O at the edges: atomic writes, no silent overwrite, validated table reads.

Annotations are hours of a person's work, so every write goes to a temporary file in the
destination folder and is renamed into place only when complete (README,
"The tools"); an existing file is replaced only when the caller says so.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import os
import sys
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hitme.errors import InputError, OverwriteError

if TYPE_CHECKING:  # pandas costs a quarter of a second to import: only the readers load it
    import pandas as pd


STDOUT = "-"
"""The output name that means standard output (``-o -``), where a command allows it."""


def check_writable(path: str | os.PathLike, force: bool = False, stdout_ok: bool = False,
                   folder_made: bool = False) -> Path:
    """Refuse to replace an existing file unless ``force``; return the path.

    ``folder_made``: the caller creates the file's folder (an output folder of
    :class:`hitme.outputs.Outputs`), so a missing one is no error.

    ``-`` is standard output where the caller allows it (``stdout_ok``: the writers below send
    it there), and refused elsewhere rather than written as a file named ``-``.

    Raises
    ------
    OverwriteError
        When ``path`` exists and ``force`` is false.
    """
    if str(path) == STDOUT:
        if not stdout_ok:
            raise InputError("this output cannot go to standard output: name a file", STDOUT)
        return Path(STDOUT)
    p = Path(path)
    if p.is_dir():
        raise InputError("is a folder, not a file", str(p))
    if p.exists() and not force:
        raise OverwriteError("exists; refusing to overwrite it (pass --force to replace it)", str(p))
    if not folder_made and not p.parent.exists():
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


def temp_beside(dest: Path) -> Path:
    """A new empty temporary file ``.<name>.<random>.tmp`` in ``dest``'s folder (so a rename
    onto ``dest`` is atomic), with the mode an ordinary ``open()`` gives (0666 & ~umask)
    rather than mkstemp's 0600."""
    fd, tmp = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=".tmp", dir=dest.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    return Path(tmp)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    On any exception the temporary file is removed and ``path`` is left untouched. ``-`` is
    standard output: the complete file is copied there on success.
    """
    if str(path) == STDOUT:
        with _stdout_path() as tmp:
            yield tmp
        return
    dest = Path(path)
    tmp_path = temp_beside(dest)
    try:
        yield tmp_path
        os.replace(tmp_path, dest)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


@contextlib.contextmanager
def _stdout_path() -> Iterator[Path]:
    fd, tmp = tempfile.mkstemp(prefix=".hitme-stdout.", suffix=".tmp")
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        data = tmp_path.read_bytes()
        sys.stdout.flush()
        if hasattr(sys.stdout, "buffer"):
            sys.stdout.buffer.write(data)
        else:  # a text-only stream (some test harnesses)
            sys.stdout.write(data.decode("utf-8"))
        sys.stdout.flush()
    finally:
        tmp_path.unlink(missing_ok=True)


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_csv_atomic(
    path: str | os.PathLike,
    table: pd.DataFrame | Mapping[str, ArrayLike],
    float_format: str = "%.9g",
) -> None:
    """Write a table as CSV atomically, without the index.

    ``table`` is a DataFrame, or a mapping of column name to a 1-D array (a command that
    needs pandas for nothing else writes its table without importing it). Both give the
    same text: floats by ``float_format``, NaN as an empty field, integers and strings as
    they are, quoted only where the CSV needs it.
    """
    if not isinstance(table, Mapping):
        with atomic_path(path) as tmp:
            table.to_csv(tmp, index=False, float_format=float_format)
        return
    text = csv_text(*csv_cells(table, float_format))
    with atomic_path(path) as tmp:
        tmp.write_bytes(text.encode("utf-8"))


def csv_cells(table: Mapping[str, ArrayLike],
              float_format: str = "%.9g") -> tuple[list[str], list[list[str]]]:
    """The header and the rows of a table of columns as the text of each cell (what
    :func:`write_csv_atomic` writes: floats by ``float_format``, NaN as an empty field)."""
    names = list(table)
    columns = [np.asarray(table[n]) for n in names]
    if any(c.ndim != 1 for c in columns):
        raise ValueError("every column must be one-dimensional")
    lengths = {len(c) for c in columns}
    if len(lengths) > 1:
        raise ValueError(f"columns of different lengths: {sorted(lengths)}")

    def cell(v) -> str:
        if v is None or (isinstance(v, float) and v != v):
            return ""  # missing, as pandas writes it
        return float_format % v if isinstance(v, float) else str(v)

    def cells(col: NDArray) -> list[str]:
        if col.dtype.kind == "f":
            return ["" if np.isnan(v) else float_format % v for v in col.tolist()]
        if col.dtype.kind == "O":
            return [cell(v) for v in col.tolist()]
        if col.dtype.kind not in "biuUS":
            raise ValueError(f"cannot write a column of dtype {col.dtype} (numbers, bools and "
                             "strings only)")
        return [str(v) for v in col.tolist()]

    text = [cells(c) for c in columns]
    return names, [list(r) for r in zip(*text, strict=True)]


def csv_line(cells: Sequence[str], newline: str = "\n") -> str:
    """One CSV line of ``cells``, quoted only where the CSV needs it."""
    buf = io.StringIO()
    csv.writer(buf, lineterminator=newline).writerow(cells)
    return buf.getvalue()


def csv_text(names: Sequence[str], rows: Sequence[Sequence[str]], newline: str = "\n") -> str:
    """The CSV text of a header and rows of cell texts."""
    return "".join(csv_line(r, newline) for r in (names, *rows))


def read_table(
    path: str | os.PathLike,
    required: Sequence[str],
    *,
    numeric: Sequence[str] | None = None,
    allow_nan: bool = False,
    allow_empty: bool = False,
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
    allow_empty : bool
        Accept a header without rows (a table where no row is a meaningful answer).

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
    import pandas as pd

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
    if len(table) == 0 and not allow_empty:
        raise InputError("has a header but no rows", str(p))
    _parse_numbers(table, required if numeric is None else numeric, allow_nan, p)
    return table


def _parse_numbers(table: pd.DataFrame, columns: Sequence[str], allow_nan: bool, p: Path) -> None:
    """Parse ``columns`` of ``table`` as floats in place, naming the first bad value's row."""
    import pandas as pd

    for col in columns:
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


def sha256_file(path: str | os.PathLike) -> str:
    """SHA-256 of a file's bytes, hex (read in 1 MiB chunks: videos too)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()
