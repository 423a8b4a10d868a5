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

A rejection must survive re-running the automatic pass (DESIGN.md: manual edits survive), but a
rejected bounce cannot stay in ``bounces.csv`` (every reader of the file would take it for a
bounce). So the rejected bounces are kept beside the table, in ``<name>.rejected.csv``
(:func:`rejections_path`), and ``annotate bounces --merge`` drops a new automatic bounce within
:data:`SAME_BOUNCE_S` of one (:func:`merge_automatic`), as it does for a manual row.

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
from hitme.schemas import BOUNCE_CORRELATION_COLUMNS, BOUNCE_SOURCES, BOUNCES_COLUMNS

if TYPE_CHECKING:
    import pandas as pd

ACTIONS: tuple[str, ...] = ("keep", "reject", "move", "add")
"""What a person can decide about a bounce."""

DECISION_COLUMNS: tuple[str, ...] = ("throw", "bounce", "action", "t_s", "x_m", "y_m")
"""Columns of a decisions CSV; ``t_s``, ``x_m``, ``y_m`` may be empty where not changed
(``bounce`` is empty for ``add``). Optional: ``sigma_t_s``, ``sigma_xy_m``, ``note``."""

REJECTED_COLUMNS: tuple[str, ...] = ("throw", "bounce", "t_s", "x_m", "y_m", "note")
"""Columns of the rejections file beside a reviewed table (:func:`rejections_path`)."""

SAME_BOUNCE_S = 0.1
"""An automatic bounce this close in time to a manual or rejected one is that bounce."""

AUDIO_TIME_COLUMNS: tuple[str, ...] = ("t_video_s", "sigma_t_video_s", "t_audio_s",
                                       "audio_minus_video_s")
"""annotate's audio columns: they describe the automatic time, so a new time clears them."""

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
            if self.bounce is not None:
                raise ValueError("add takes no bounce number (bounces are numbered by time)")
        elif self.bounce is None:
            raise ValueError(f"{self.action} needs the bounce number")
        if self.action == "move" and all(v is None for v in values):
            raise ValueError("move needs at least one of t_s, x_m, y_m")
        if self.action in ("keep", "reject") and (
                any(v is not None for v in values)
                or self.sigma_t_s is not None or self.sigma_xy_m is not None):
            raise ValueError(f"{self.action} takes no t_s, x_m, y_m or sigmas")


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
    from hitme.fileio import read_table

    p = Path(path)
    table = read_table(p, DECISION_COLUMNS, numeric=[], allow_empty=True)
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
    if len(ft) == 1:
        return np.zeros(len(t), dtype=np.int64)
    j = np.clip(np.searchsorted(ft, t), 1, len(ft) - 1)
    return np.where(np.abs(t - ft[j - 1]) <= np.abs(ft[j] - t), j - 1, j)


def _check_unique(table: pd.DataFrame, source: str) -> None:
    key = table[["throw", "bounce"]].astype(np.int64)
    dup = key.duplicated(keep=False)
    if dup.any():
        r = key[dup].iloc[0]
        raise AnnotateError(f"throw {r.throw} bounce {r.bounce} appears more than once "
                            "(renumber the bounces of each throw)", source)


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
        A (throw, bounce) twice in ``table``, a decision about a bounce that is not in it, two
        about the same bounce, or a changed time with no error bar to give it.
    """
    import pandas as pd

    _check_unique(table, table_source)
    out = table.copy().reset_index(drop=True)
    for col in ("t_s", "x_m", "y_m", "sigma_t_s", "sigma_x_m", "sigma_y_m", "confidence",
                *BOUNCE_CORRELATION_COLUMNS, *AUDIO_TIME_COLUMNS):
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
    return renumber(out)


def renumber(table: pd.DataFrame) -> pd.DataFrame:
    """Rows sorted by throw and time, bounces numbered 1.. within each throw, contract
    columns first."""
    out = table.sort_values(["throw", "t_s"], kind="stable").reset_index(drop=True)
    out["bounce"] = out.groupby("throw").cumcount() + 1
    for col in ("throw", "bounce", "frame"):
        out[col] = out[col].astype(np.int64)
    cols = list(BOUNCES_COLUMNS) + [c for c in out.columns if c not in BOUNCES_COLUMNS]
    return out[cols]


def rejected_rows(table: pd.DataFrame, decisions: Sequence[Decision],
                  earlier: pd.DataFrame | None = None) -> pd.DataFrame:
    """The rows of ``table`` that ``decisions`` reject, as :data:`REJECTED_COLUMNS`, after
    the ``earlier`` rejections of the table (:func:`read_rejections`), which still hold."""
    import pandas as pd

    notes = {(d.throw, d.bounce): d.note for d in decisions if d.action == "reject"}
    rows = [{"throw": int(r.throw), "bounce": int(r.bounce), "t_s": float(r.t_s),
             "x_m": float(r.x_m), "y_m": float(r.y_m),
             "note": notes[(int(r.throw), int(r.bounce))]}
            for r in table.itertuples() if (int(r.throw), int(r.bounce)) in notes]
    out = pd.DataFrame(rows, columns=list(REJECTED_COLUMNS))
    if earlier is None or not len(earlier):
        return out
    earlier = earlier.reindex(columns=list(REJECTED_COLUMNS))
    return pd.concat([earlier, out], ignore_index=True) if len(out) else \
        earlier.reset_index(drop=True)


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


# --- keeping a person's work when the automatic pass runs again -----------------------------

def rejections_path(bounces_path: str | os.PathLike) -> Path:
    """Where the rejected bounces of a reviewed table are kept: ``<name>.rejected.csv``.

    >>> rejections_path("out/reviewed.csv").as_posix()
    'out/reviewed.rejected.csv'
    """
    p = Path(bounces_path)
    return p.with_name(p.stem + ".rejected.csv")


def read_rejections(bounces_path: str | os.PathLike) -> pd.DataFrame | None:
    """The rejections kept beside ``bounces_path``, or None when there are none."""
    from hitme.fileio import read_table

    p = rejections_path(bounces_path)
    if not p.exists():
        return None
    return read_table(p, REJECTED_COLUMNS[:5], numeric=["throw", "bounce", "t_s", "x_m", "y_m"],
                      allow_empty=True)


def merge_automatic(new: pd.DataFrame, existing_path: str | os.PathLike,
                    same_bounce_s: float = SAME_BOUNCE_S) -> tuple[pd.DataFrame, int]:
    """Re-run merge: the existing file's ``manual`` rows and its rejections win over ``new``.

    The existing file's ``auto`` rows are replaced by ``new``; a new automatic bounce within
    ``same_bounce_s`` of a manual row (the same bounce, corrected by hand) or of a rejected
    one (``<name>.rejected.csv``, :func:`rejections_path`) is dropped. Bounces are renumbered
    by time within each throw.

    Returns
    -------
    table : DataFrame
    dropped_as_rejected : int
        How many new bounces a kept rejection removed.

    Raises
    ------
    InputError, AnnotateError
        An unreadable existing file or rejections file, or an unknown ``source``.
    """
    import pandas as pd

    from hitme.fileio import read_table

    p = Path(existing_path)
    if not p.exists():
        return new, 0
    old = read_table(p, BOUNCES_COLUMNS, numeric=["throw", "bounce", "t_s", "x_m", "y_m"])
    bad = ~old["source"].isin(BOUNCE_SOURCES)
    if bad.any():
        raise AnnotateError(f"column source has {old['source'][bad].iloc[0]!r}; expected auto "
                            "or manual", str(p))
    manual = old[old["source"] == "manual"]
    t_new = new["t_s"].to_numpy(dtype=float)
    keep = np.ones(len(new), dtype=bool)
    if len(manual):
        tm = manual["t_s"].to_numpy(dtype=float)
        keep &= np.abs(t_new[:, None] - tm[None, :]).min(axis=1) > same_bounce_s
    dropped = 0
    rejected = read_rejections(p)
    if rejected is not None and len(rejected):
        tr = rejected["t_s"].to_numpy(dtype=float)
        gone = keep & (np.abs(t_new[:, None] - tr[None, :]).min(axis=1) <= same_bounce_s)
        dropped = int(gone.sum())
        keep &= ~gone
    out = pd.concat([manual, new[keep]], ignore_index=True)
    return renumber(out), dropped


__all__ = [
    "ACTIONS",
    "DECISION_COLUMNS",
    "DEFAULT_CLICK_SIGMA_M",
    "REJECTED_COLUMNS",
    "Decision",
    "apply_decisions",
    "decisions_table",
    "flagged",
    "merge_automatic",
    "nearest_frames",
    "read_decisions",
    "read_rejections",
    "rejected_rows",
    "rejections_path",
    "renumber",
    "review_order",
]
