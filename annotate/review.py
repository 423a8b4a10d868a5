"""A person's review of the automatic bounces: decisions, and applying them to ``bounces.csv``.

The automatic pass (``annotate bounces``) measures every bounce with an error bar and a
confidence; the review is the second, semi-automatic half of the annotation: a person looks
at the bounces the automatic pass is least sure of (:func:`review_order`), and keeps, rejects,
moves or adds bounces. A decision is one small record (:class:`Decision`); the interactive
window (:mod:`annotate.review_ui`) and a decisions CSV written by hand after reading the
review sheet produce the same records, and :func:`apply_decisions` is the one place that turns
them into a new table.

What a decision does to ``bounces.csv`` (DESIGN.md, "bounces.csv"):

- ``reject``: the row is removed;
- ``move``: the given ``t_s`` / ``x_m`` / ``y_m`` replace the automatic ones, the row becomes
  ``source=manual`` (so ``annotate bounces --merge`` keeps it), its changed components take a
  person's error bar (below) and its within-bounce correlations become 0;
- ``add``: a new ``manual`` row in the given throw;
- ``keep``: nothing changes (the default for every bounce without a decision).

Bounces are renumbered within each throw by time afterwards.

A person's error bars: a floor point placed by eye on the rectified view of the ball at
contact is good to about the ``click_sigma_m`` given (default 5 mm: a few pixels of a 2 mm/px
view of a 17 cm ball; measure your own by placing known bounces of the simulator); a time
chosen as one frame of the video is uniform within half a frame interval of the true contact,
so ``sigma_t = dt / sqrt(12)``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from annotate.errors import AnnotateError
from hitme.schemas import BOUNCES_COLUMNS

if TYPE_CHECKING:
    import pandas as pd

ACTIONS: tuple[str, ...] = ("keep", "reject", "move", "add")
"""What a person can decide about a bounce."""

DECISION_COLUMNS: tuple[str, ...] = ("throw", "bounce", "action", "t_s", "x_m", "y_m")
"""Columns of a decisions CSV; ``t_s``, ``x_m``, ``y_m`` may be empty where not changed
(``bounce`` is empty for ``add``). Optional: ``sigma_t_s``, ``sigma_xy_m``, ``note``."""

CORRELATION_COLUMNS: tuple[str, ...] = ("corr_tx", "corr_ty", "corr_xy")

DEFAULT_CLICK_SIGMA_M = 0.005
"""A person's floor-point error bar by default, m (see the module notes)."""

FLAG_CONFIDENCE = 0.9
"""A bounce with a lower confidence is flagged for review."""

FLAG_SIGMA_XY_M = 0.005
FLAG_SIGMA_T_S = 0.005
"""A bounce whose error bar exceeds these is flagged (the accuracy the annotation aims at)."""


@dataclass(frozen=True)
class Decision:
    """A person's decision about one bounce.

    Attributes
    ----------
    throw : int
    bounce : int or None
        The bounce's number in ``bounces.csv`` as it was reviewed (None for ``add``).
    action : {"keep", "reject", "move", "add"}
    t_s, x_m, y_m : float or None
        New values (``move``: only those that change; ``add``: all three).
    sigma_t_s, sigma_xy_m : float or None
        The person's error bars; None takes the defaults of :func:`apply_decisions`.
    note : str
    """

    throw: int
    bounce: int | None
    action: str
    t_s: float | None = None
    x_m: float | None = None
    y_m: float | None = None
    sigma_t_s: float | None = None
    sigma_xy_m: float | None = None
    note: str = ""

    def __post_init__(self) -> None:
        if self.action not in ACTIONS:
            raise ValueError(f"unknown action {self.action!r} (known: {', '.join(ACTIONS)})")
        values = (self.t_s, self.x_m, self.y_m)
        if any(v is not None and not math.isfinite(v) for v in values):
            raise ValueError("t_s, x_m and y_m must be finite numbers")
        for name in ("sigma_t_s", "sigma_xy_m"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number")
        if self.action == "add":
            if any(v is None for v in values):
                raise ValueError("add needs t_s, x_m and y_m")
        elif self.bounce is None:
            raise ValueError(f"{self.action} needs the bounce number")
        if self.action == "move" and all(v is None for v in values):
            raise ValueError("move needs at least one of t_s, x_m, y_m")

    @property
    def key(self) -> tuple[int, int | None]:
        return self.throw, self.bounce


def flagged(table: pd.DataFrame) -> np.ndarray:
    """Boolean mask of the bounces a person should look at first.

    Flagged: confidence below :data:`FLAG_CONFIDENCE`, or an error bar above
    :data:`FLAG_SIGMA_XY_M` / :data:`FLAG_SIGMA_T_S`. Manual rows are never flagged.
    """
    conf = table["confidence"].to_numpy(dtype=float)
    sxy = np.maximum(table["sigma_x_m"].to_numpy(dtype=float),
                     table["sigma_y_m"].to_numpy(dtype=float))
    st = table["sigma_t_s"].to_numpy(dtype=float)
    auto = table["source"].astype(str).to_numpy() != "manual"
    with np.errstate(invalid="ignore"):
        bad = (conf < FLAG_CONFIDENCE) | (sxy > FLAG_SIGMA_XY_M) | (st > FLAG_SIGMA_T_S)
    return auto & (bad | ~np.isfinite(conf))


def review_order(table: pd.DataFrame, only_flagged: bool = False) -> list[int]:
    """Row positions in the order a person reviews them: flagged ones first, least
    confident first, then the rest by time.

    Examples
    --------
    >>> import pandas as pd
    >>> t = pd.DataFrame({"t_s": [0.5, 1.0, 1.5], "confidence": [1.0, 0.4, 0.8],
    ...                   "sigma_x_m": 0.002, "sigma_y_m": 0.002, "sigma_t_s": 0.001,
    ...                   "source": "auto"})
    >>> review_order(t)
    [1, 2, 0]
    >>> review_order(t, only_flagged=True)
    [1, 2]
    """
    flag = flagged(table)
    conf = table["confidence"].to_numpy(dtype=float)
    t = table["t_s"].to_numpy(dtype=float)
    first = sorted(np.flatnonzero(flag).tolist(), key=lambda i: (np.nan_to_num(conf[i]), t[i]))
    if only_flagged:
        return first
    rest = sorted(np.flatnonzero(~flag).tolist(), key=lambda i: t[i])
    return first + rest


def _optional_float(value, what: str, source: str) -> float | None:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return None
    if isinstance(value, str) and not value.strip():
        return None
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise AnnotateError(f"{what} is not a number: {value!r}", source) from None
    return out


def read_decisions(path: str | os.PathLike) -> list[Decision]:
    """Read a decisions CSV (:data:`DECISION_COLUMNS`).

    Raises
    ------
    InputError, AnnotateError
        Unreadable file, missing columns, unknown actions or values that are not numbers;
        the message names the file and the data row.
    """
    from hitme.fileio import read_table

    p = Path(path)
    table = read_table(p, DECISION_COLUMNS, numeric=["throw"])
    out: list[Decision] = []
    for i, row in enumerate(table.to_dict(orient="records"), start=1):
        where = f"data row {i}"
        bounce = _optional_float(row.get("bounce"), f"bounce at {where}", str(p))
        try:
            out.append(Decision(
                throw=int(row["throw"]),
                bounce=None if bounce is None else int(bounce),
                action=str(row["action"]).strip(),
                t_s=_optional_float(row.get("t_s"), f"t_s at {where}", str(p)),
                x_m=_optional_float(row.get("x_m"), f"x_m at {where}", str(p)),
                y_m=_optional_float(row.get("y_m"), f"y_m at {where}", str(p)),
                sigma_t_s=_optional_float(row.get("sigma_t_s"), f"sigma_t_s at {where}",
                                          str(p)),
                sigma_xy_m=_optional_float(row.get("sigma_xy_m"), f"sigma_xy_m at {where}",
                                           str(p)),
                note="" if row.get("note") is None or (isinstance(row.get("note"), float)
                                                       and math.isnan(row["note"]))
                else str(row["note"]),
            ))
        except ValueError as exc:
            raise AnnotateError(f"{where}: {exc}", str(p)) from None
    return out


def decisions_table(decisions: Iterable[Decision]) -> dict[str, np.ndarray]:
    """Decisions as the columns of a decisions CSV (for :func:`hitme.fileio.write_csv_atomic`)."""
    ds = list(decisions)

    def col(name: str) -> np.ndarray:
        return np.array([np.nan if getattr(d, name) is None else getattr(d, name) for d in ds],
                        dtype=float)

    return {
        "throw": np.array([d.throw for d in ds], dtype=np.int64),
        "bounce": np.array(["" if d.bounce is None else str(d.bounce) for d in ds], dtype=object),
        "action": np.array([d.action for d in ds], dtype=object),
        "t_s": col("t_s"), "x_m": col("x_m"), "y_m": col("y_m"),
        "sigma_t_s": col("sigma_t_s"), "sigma_xy_m": col("sigma_xy_m"),
        "note": np.array([d.note for d in ds], dtype=object),
    }


def nearest_frames(frame_times_s: ArrayLike, t_s: ArrayLike) -> np.ndarray:
    """Index of the frame nearest each time (frames sorted by time).

    >>> nearest_frames([0.0, 0.1, 0.2], [0.04, 0.06, 0.5]).tolist()
    [0, 1, 2]
    """
    ft = np.asarray(frame_times_s, dtype=float)
    t = np.atleast_1d(np.asarray(t_s, dtype=float))
    j = np.clip(np.searchsorted(ft, t), 1, len(ft) - 1)
    return np.where(np.abs(t - ft[j - 1]) <= np.abs(ft[j] - t), j - 1, j)


def apply_decisions(
    table: pd.DataFrame,
    decisions: Sequence[Decision],
    *,
    frame_times_s: ArrayLike | None = None,
    click_sigma_m: float = DEFAULT_CLICK_SIGMA_M,
    frame_interval_s: float | None = None,
    source: str = "decisions",
) -> pd.DataFrame:
    """The reviewed bounces table: ``table`` with ``decisions`` applied (see the module notes).

    Parameters
    ----------
    table : DataFrame
        A ``bounces.csv`` table (BOUNCES_COLUMNS, any extra columns kept).
    decisions : sequence of Decision
        At most one per bounce; bounces without one are kept as they are.
    frame_times_s : array_like, optional
        The video's frame times: a moved or added bounce gets the nearest frame's index
        (else ``frame`` is -1 for added rows and unchanged for moved ones).
    click_sigma_m : float
        A person's floor-point error bar (per axis), used where a decision gives none.
    frame_interval_s : float, optional
        The video's frame interval, for a person's time error bar ``dt / sqrt(12)`` where a
        decision gives none; default the median interval of ``frame_times_s``.
    source : str
        Names the decisions in error messages.

    Raises
    ------
    AnnotateError
        A decision about a bounce that is not in ``table``, or two about the same bounce.
    """
    import pandas as pd

    out = table.copy().reset_index(drop=True)
    for col in ("t_s", "x_m", "y_m", "sigma_t_s", "sigma_x_m", "sigma_y_m", "confidence",
                *CORRELATION_COLUMNS):
        if col in out:
            out[col] = out[col].astype(float)
    ft = None if frame_times_s is None else np.asarray(frame_times_s, dtype=float)
    dt = frame_interval_s
    if dt is None and ft is not None and len(ft) > 1:
        dt = float(np.median(np.diff(ft)))
    sigma_t_pick = dt / math.sqrt(12.0) if dt else None
    keys = {(int(r.throw), int(r.bounce)): i for i, r in enumerate(out.itertuples())}
    seen: set[tuple[int, int]] = set()
    drop: list[int] = []
    added: list[dict] = []
    for d in decisions:
        if d.action == "add":
            added.append(_manual_row(out, d, ft, click_sigma_m, sigma_t_pick, source))
            continue
        key = (int(d.throw), int(d.bounce))
        if key not in keys:
            raise AnnotateError(f"decision about throw {key[0]} bounce {key[1]}, which the "
                                "bounces table does not have", source)
        if key in seen:
            raise AnnotateError(f"two decisions about throw {key[0]} bounce {key[1]}", source)
        seen.add(key)
        i = keys[key]
        if d.action == "reject":
            drop.append(i)
        elif d.action == "move":
            _move(out, i, d, ft, click_sigma_m, sigma_t_pick, source)
    out = out.drop(index=drop)
    if added:
        out = pd.concat([out, pd.DataFrame(added)], ignore_index=True)
    out = out.sort_values(["throw", "t_s"], kind="stable").reset_index(drop=True)
    out["bounce"] = out.groupby("throw").cumcount() + 1
    for col in ("throw", "bounce", "frame"):
        out[col] = out[col].astype(np.int64)
    cols = list(BOUNCES_COLUMNS) + [c for c in out.columns if c not in BOUNCES_COLUMNS]
    return out[cols]


def _time_sigma(d: Decision, sigma_t_pick: float | None, source: str) -> float:
    if d.sigma_t_s is not None:
        return d.sigma_t_s
    if sigma_t_pick is None:
        raise AnnotateError("a decision changes a time but gives no sigma_t_s, and there is no "
                            "video to take the frame interval from", source)
    return sigma_t_pick


def _move(out: pd.DataFrame, i: int, d: Decision, ft, click_sigma_m: float,
          sigma_t_pick: float | None, source: str) -> None:
    s_xy = d.sigma_xy_m if d.sigma_xy_m is not None else click_sigma_m
    if d.t_s is not None:
        out.loc[i, "t_s"] = d.t_s
        out.loc[i, "sigma_t_s"] = _time_sigma(d, sigma_t_pick, source)
        if ft is not None:
            out.loc[i, "frame"] = int(nearest_frames(ft, d.t_s)[0])
    if d.x_m is not None:
        out.loc[i, "x_m"] = d.x_m
        out.loc[i, "sigma_x_m"] = s_xy
    if d.y_m is not None:
        out.loc[i, "y_m"] = d.y_m
        out.loc[i, "sigma_y_m"] = s_xy
    # The person's values are measured independently of the fit: no correlation left.
    for col in CORRELATION_COLUMNS:
        if col in out:
            out.loc[i, col] = 0.0
    out.loc[i, "confidence"] = 1.0
    out.loc[i, "source"] = "manual"


def _manual_row(out: pd.DataFrame, d: Decision, ft, click_sigma_m: float,
                sigma_t_pick: float | None, source: str) -> dict:
    s_xy = d.sigma_xy_m if d.sigma_xy_m is not None else click_sigma_m
    row = {c: np.nan for c in out.columns}
    row.update({
        "throw": int(d.throw), "bounce": 0, "t_s": d.t_s, "x_m": d.x_m, "y_m": d.y_m,
        "sigma_t_s": _time_sigma(d, sigma_t_pick, source), "sigma_x_m": s_xy,
        "sigma_y_m": s_xy,
        "frame": int(nearest_frames(ft, d.t_s)[0]) if ft is not None else -1,
        "confidence": 1.0, "source": "manual",
    })
    for col in CORRELATION_COLUMNS:
        if col in out:
            row[col] = 0.0
    return row


__all__ = [
    "ACTIONS",
    "DECISION_COLUMNS",
    "DEFAULT_CLICK_SIGMA_M",
    "Decision",
    "apply_decisions",
    "decisions_table",
    "flagged",
    "nearest_frames",
    "read_decisions",
    "review_order",
]
