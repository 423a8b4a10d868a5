"""Writing and reading the truth: ``truth.csv`` (DESIGN.md's contract) and TUM trajectories.

The TUM format (``timestamp tx ty tz qx qy qz qw``, space separated, ``#`` comments) is what
evo and most SLAM tools read; the truth is a point, so its orientation is the identity
quaternion ``0 0 0 1``. Positions are in frame G, metres; timestamps are the ``t_s`` column.
"""

from __future__ import annotations

import io
import os

import pandas as pd

from hitme.fileio import read_table, write_csv_atomic, write_text_atomic
from hitme.schemas import TRUTH_COLUMNS

FORMATS: tuple[str, ...] = ("csv", "tum")

CSV_FLOAT_FORMAT = "%.15g"
"""Enough digits that a reloaded truth matches to ~1e-14 m (the exactness tests need 1e-9)."""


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


def write_truth(path: str | os.PathLike, samples: pd.DataFrame, fmt: str = "csv") -> None:
    """Write a truth table atomically as ``csv`` (all columns) or ``tum`` (positions).

    The caller checks beforehand that ``path`` may be written (:func:`hitme.fileio.check_writable`).
    """
    if fmt not in FORMATS:
        raise ValueError(f"fmt must be one of {FORMATS}, got {fmt!r}")
    if fmt == "csv":
        write_csv_atomic(path, samples, float_format=CSV_FLOAT_FORMAT)
    else:
        write_text_atomic(path, truth_to_tum(samples))


def load_truth(path: str | os.PathLike) -> pd.DataFrame:
    """Read a ``truth.csv`` and check DESIGN.md's columns (NaN-free).

    Raises
    ------
    hitme.errors.InputError
        Missing columns, non-numeric or NaN values, naming the file, column and row.
    """
    return read_table(path, TRUTH_COLUMNS)
