"""A person's decisions about the automatic bounces, and applying them to ``bounces.csv``.

A decision is one small record (:class:`Decision`); the review window
(:mod:`annotate.review_window`) and a decisions CSV written by hand after reading the review
sheet (:mod:`annotate.review_sheet`) produce the same records, and :func:`apply_decisions` is
the one place that turns them into a new table. What a decision does
(:class:`DecisionAction`, docs/formats.md, "bounces.csv"):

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

import enum
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from annotate.errors import AnnotateError
from hitme.schemas import BOUNCE_CORRELATION_COLUMNS, BOUNCES_COLUMNS, SHARED_TIME_COLUMN

if TYPE_CHECKING:
    import pandas as pd


class DecisionAction(enum.Enum):
    """What a person can decide about a bounce (the ``action`` column of a decisions CSV)."""

    KEEP = "keep"
    REJECT = "reject"
    MOVE = "move"
    ADD = "add"


DECISION_COLUMNS: tuple[str, ...] = ("throw", "bounce", "action", "t_s", "x_m", "y_m")
"""Columns of a decisions CSV; ``t_s``, ``x_m``, ``y_m`` may be empty where not changed
(``bounce`` is empty for ``add``). Optional: ``sigma_t_s``, ``sigma_xy_m``, ``note``."""

AUDIO_TIME_COLUMNS: tuple[str, ...] = ("t_video_s", "sigma_t_video_s", "t_audio_s",
                                       "audio_minus_video_s", SHARED_TIME_COLUMN)
"""annotate's audio columns: they describe the automatic time, so a new time clears them."""

DEFAULT_CLICK_SIGMA_M = 0.005
"""A person's floor-point error bar by default, m (see the module notes)."""


@dataclass(frozen=True)
class Decision:
    """A person's decision about one bounce.

    Attributes
    ----------
    throw : int
    bounce : int or None
        The bounce's number in ``bounces.csv`` as it was reviewed (None for ``add``).
    action : DecisionAction
        Given as a :class:`DecisionAction` or its value in any case (``"reject"``,
        ``"Reject"``, ...).
    t_s, x_m, y_m : float or None
        New values (``move``: only those that change; ``add``: all three).
    sigma_t_s, sigma_xy_m : float or None
        The person's error bars; None takes the defaults of :func:`apply_decisions`.
    note : str

    Raises
    ------
    ValueError
        An unknown action, values that are not finite, error bars that are not positive, or
        values the action does not take.

    Examples
    --------
    >>> Decision(2, 3, "reject").action
    <DecisionAction.REJECT: 'reject'>
    >>> Decision(2, 3, "Reject").action  # action names in any case
    <DecisionAction.REJECT: 'reject'>
    """

    throw: int
    bounce: int | None
    action: DecisionAction
    t_s: float | None = None
    x_m: float | None = None
    y_m: float | None = None
    sigma_t_s: float | None = None
    sigma_xy_m: float | None = None
    note: str = ""

    def __post_init__(self) -> None:
        try:
            # A person types "Reject" or "MOVE" as readily as "reject".
            raw = self.action.lower() if isinstance(self.action, str) else self.action
            action = DecisionAction(raw)
        except ValueError:
            known = ", ".join(a.value for a in DecisionAction)
            raise ValueError(f"unknown action {self.action!r} (known: {known})") from None
        object.__setattr__(self, "action", action)  # frozen: normalised once, here
        values = (self.t_s, self.x_m, self.y_m)
        if any(v is not None and not math.isfinite(v) for v in values):
            raise ValueError("t_s, x_m and y_m must be finite numbers")
        for name in ("sigma_t_s", "sigma_xy_m"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number")
        self._check_values_for(action, values)

    def _check_values_for(self, action: DecisionAction, values: tuple) -> None:
        if action is DecisionAction.ADD:
            if any(v is None for v in values):
                raise ValueError("add needs t_s, x_m and y_m")
            if self.bounce is not None:
                raise ValueError("add takes no bounce number (bounces are numbered by time)")
        elif self.bounce is None:
            raise ValueError(f"{action.value} needs the bounce number")
        if action is DecisionAction.MOVE and all(v is None for v in values):
            raise ValueError("move needs at least one of t_s, x_m, y_m")
        if action in (DecisionAction.KEEP, DecisionAction.REJECT) and (
                any(v is not None for v in values)
                or self.sigma_t_s is not None or self.sigma_xy_m is not None):
            raise ValueError(f"{action.value} takes no t_s, x_m, y_m or sigmas")


def _optional_float(value, what: str, source: str) -> float | None:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return None
    if isinstance(value, str) and not value.strip():
        return None
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise AnnotateError(f"{what} is not a number: {value!r}", source) from None
    if not math.isfinite(out):
        raise AnnotateError(f"{what} is not a finite number: {value!r}", source)
    return out


def _optional_int(value, what: str, source: str) -> int | None:
    v = _optional_float(value, what, source)
    if v is None:
        return None
    if v != int(v):
        raise AnnotateError(f"{what} is not a whole number: {value!r}", source)
    return int(v)


def read_decisions(path: str | os.PathLike) -> list[Decision]:
    """Read a decisions CSV (:data:`DECISION_COLUMNS`); a header alone is no decision.

    Raises
    ------
    InputError, AnnotateError
        Unreadable file, missing columns, unknown actions, values that are not numbers,
        throw or bounce numbers that are not whole, values an action does not take; the
        message names the file and the data row.
    """
    import pandas as pd

    from hitme.fileio import read_table

    p = Path(path)
    read_table(p, DECISION_COLUMNS, numeric=[], allow_empty=True)  # the file and its columns
    # The cells' own text: pandas reads "nan" like an empty cell, but an empty cell means
    # "unchanged" and "nan" is not the finite number a changed value must be.
    table = pd.read_csv(p, comment="#", skipinitialspace=True, dtype=str, keep_default_na=False)
    table.columns = [str(c).strip() for c in table.columns]
    out: list[Decision] = []
    for i, row in enumerate(table.to_dict(orient="records"), start=1):
        where = f"data row {i}"
        throw = _optional_int(row.get("throw"), f"throw at {where}", str(p))
        if throw is None:
            raise AnnotateError(f"{where}: missing throw", str(p))
        note = row.get("note")
        try:
            out.append(Decision(
                throw=throw,
                bounce=_optional_int(row.get("bounce"), f"bounce at {where}", str(p)),
                action=str(row["action"]).strip(),
                t_s=_optional_float(row.get("t_s"), f"t_s at {where}", str(p)),
                x_m=_optional_float(row.get("x_m"), f"x_m at {where}", str(p)),
                y_m=_optional_float(row.get("y_m"), f"y_m at {where}", str(p)),
                sigma_t_s=_optional_float(row.get("sigma_t_s"), f"sigma_t_s at {where}",
                                          str(p)),
                sigma_xy_m=_optional_float(row.get("sigma_xy_m"), f"sigma_xy_m at {where}",
                                           str(p)),
                note="" if note is None or (isinstance(note, float) and math.isnan(note))
                else str(note),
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
        "action": np.array([d.action.value for d in ds], dtype=object),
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
    if len(ft) == 1:
        return np.zeros(len(t), dtype=np.int64)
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
    table_source: str = "bounces",
) -> pd.DataFrame:
    """The reviewed bounces table: ``table`` with ``decisions`` applied (see the module notes).

    Parameters
    ----------
    table : DataFrame
        A ``bounces.csv`` table (BOUNCES_COLUMNS, any extra columns kept); each
        (throw, bounce) once.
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
    source, table_source : str
        Name the decisions and the table in error messages.

    Raises
    ------
    AnnotateError
        A decision about a bounce that is not in ``table``, two about the same bounce, or a
        changed time with no error bar to give it.
    BouncesFileError
        ``table`` itself is invalid (:func:`hitme.tables.validate_bounces`: a (throw, bounce)
        twice, a NaN, an unknown source, ...).
    """
    import pandas as pd

    from hitme.tables import validate_bounces

    # The one table check (a (throw, bounce) twice could not say which bounce a decision means).
    validate_bounces(table, source=table_source, complete=True)
    out = _editable_copy(table)
    ft = None if frame_times_s is None else np.asarray(frame_times_s, dtype=float)
    drop, added = _apply_each(out, decisions, ft, click_sigma_m,
                              _picked_time_sigma(ft, frame_interval_s), source)
    out = out.drop(index=drop)
    if added:
        out = pd.concat([out, pd.DataFrame(added)], ignore_index=True)
    return renumber(out)


def _apply_each(out: pd.DataFrame, decisions: Sequence[Decision], ft: np.ndarray | None,
                click_sigma_m: float, sigma_t_pick: float | None,
                source: str) -> tuple[list[int], list[dict]]:
    """Moves applied to ``out`` in place; the rows to drop and the rows to add."""
    keys = {(int(r.throw), int(r.bounce)): i for i, r in enumerate(out.itertuples())}
    seen: set[tuple[int, int]] = set()
    drop: list[int] = []
    added: list[dict] = []
    for d in decisions:
        if d.action is DecisionAction.ADD:
            added.append(_manual_row(out, d, ft, click_sigma_m, sigma_t_pick, source))
            continue
        i = _decided_row(keys, seen, d, source)
        if d.action is DecisionAction.REJECT:
            drop.append(i)
        elif d.action is DecisionAction.MOVE:
            _move(out, i, d, ft, click_sigma_m, sigma_t_pick, source)
    return drop, added


def _editable_copy(table: pd.DataFrame) -> pd.DataFrame:
    """A copy of ``table``, its value columns float (a decision may set or clear any)."""
    out = table.copy().reset_index(drop=True)
    for col in ("t_s", "x_m", "y_m", "sigma_t_s", "sigma_x_m", "sigma_y_m", "confidence",
                *BOUNCE_CORRELATION_COLUMNS, *AUDIO_TIME_COLUMNS):
        if col in out:
            out[col] = out[col].astype(float)
    return out


def _picked_time_sigma(ft: np.ndarray | None, frame_interval_s: float | None) -> float | None:
    """A time picked as one frame: uniform within half a frame interval, ``dt / sqrt(12)``."""
    dt = frame_interval_s
    if dt is None and ft is not None and len(ft) > 1:
        dt = float(np.median(np.diff(ft)))
    return dt / math.sqrt(12.0) if dt else None


def _decided_row(keys: dict[tuple[int, int], int], seen: set[tuple[int, int]], d: Decision,
                 source: str) -> int:
    """The table row a decision about an existing bounce is about (each decided once)."""
    key = (int(d.throw), int(d.bounce))
    if key not in keys:
        raise AnnotateError(f"decision about throw {key[0]} bounce {key[1]}, which the "
                            "bounces table does not have", source)
    if key in seen:
        raise AnnotateError(f"two decisions about throw {key[0]} bounce {key[1]}", source)
    seen.add(key)
    return keys[key]


def renumber(table: pd.DataFrame) -> pd.DataFrame:
    """Rows sorted by throw and time, bounces numbered 1.. within each throw, contract
    columns first."""
    out = table.sort_values(["throw", "t_s"], kind="stable").reset_index(drop=True)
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
                            "video to take the frame interval from (pass --video)", source)
    return sigma_t_pick


def _move(out: pd.DataFrame, i: int, d: Decision, ft, click_sigma_m: float,
          sigma_t_pick: float | None, source: str) -> None:
    s_xy = d.sigma_xy_m if d.sigma_xy_m is not None else click_sigma_m
    changed = set()
    if d.t_s is not None:
        out.loc[i, "t_s"] = d.t_s
        out.loc[i, "sigma_t_s"] = _time_sigma(d, sigma_t_pick, source)
        if ft is not None:
            out.loc[i, "frame"] = int(nearest_frames(ft, d.t_s)[0])
        # The audio columns describe the automatic time: they no longer apply.
        for col in AUDIO_TIME_COLUMNS:
            if col in out:
                out.loc[i, col] = np.nan
        changed.add("t")
    if d.x_m is not None:
        out.loc[i, "x_m"] = d.x_m
        out.loc[i, "sigma_x_m"] = s_xy
        changed.add("x")
    if d.y_m is not None:
        out.loc[i, "y_m"] = d.y_m
        out.loc[i, "sigma_y_m"] = s_xy
        changed.add("y")
    # A value a person set is measured independently of the fit: its correlations go, those
    # between two values the fit still gives stay.
    for col in BOUNCE_CORRELATION_COLUMNS:
        a, b = col[-2], col[-1]
        if col in out and (a in changed or b in changed):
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
    for col in BOUNCE_CORRELATION_COLUMNS:
        if col in out:
            row[col] = 0.0
    return row


__all__ = [
    "AUDIO_TIME_COLUMNS",
    "DECISION_COLUMNS",
    "DEFAULT_CLICK_SIGMA_M",
    "Decision",
    "DecisionAction",
    "apply_decisions",
    "decisions_table",
    "nearest_frames",
    "read_decisions",
    "renumber",
]
