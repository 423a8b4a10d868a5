"""A person's review of the automatic bounces, as one library call: :func:`run_review`.

The automatic pass (``annotate bounces``) measures every bounce with an error bar and a
confidence; the review is the second, semi-automatic half of the annotation: a person looks
at the bounces the automatic pass is least sure of (:func:`review_order`), and keeps, rejects,
moves or adds bounces (:mod:`annotate.review_decisions`). Three ways (:class:`ReviewMode`):

- ``WINDOW``: the interactive window (:mod:`annotate.review_window`) on the views of each
  bounce (:mod:`annotate.panels`), whose decisions are applied to the table;
- ``SHEET``: the same views for a PDF review sheet (:mod:`annotate.review_sheet`), which the
  console edge writes;
- ``DECISIONS``: a decisions CSV a person wrote after reading the sheet, applied to the table;
- ``SERVE``: the review as a local web page (:mod:`annotate.review_server`), every decision
  written to a decisions CSV beside the output as it is made (:mod:`annotate.review_state`),
  applied to the table when the person finishes.

Nothing is written here: :func:`run_review` returns a :class:`ReviewResult` and
``annotate/cli.py`` writes what it holds (the reviewed table, the rejections, the sheet).

A rejection must survive re-running the automatic pass (docs/formats.md: manual edits survive), but a
rejected bounce cannot stay in ``bounces.csv`` (every reader of the file would take it for a
bounce). So the rejected bounces are kept beside the table, in ``<name>.rejected.csv``
(:func:`rejections_path`), and ``annotate bounces --merge`` drops a new automatic bounce within
:data:`SAME_BOUNCE_S` of one (:func:`merge_automatic`), as it does for a manual row.
"""

from __future__ import annotations

import enum
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from annotate.review_decisions import (
    DEFAULT_CLICK_SIGMA_M,
    Decision,
    DecisionAction,
    apply_decisions,
    read_decisions,
    renumber,
)
from hitme.ballistics import DEFAULT_BALL_DIAMETER_M

if TYPE_CHECKING:
    import pandas as pd

    from annotate.ball import BallConfig
    from annotate.panels import ReviewData
    from annotate.review_server import ServeOptions
    from annotate.review_state import ReviewLog
    from hitme.camera import CameraModel
    from hitme.gridfile import GridSpec


REJECTED_COLUMNS: tuple[str, ...] = ("throw", "bounce", "t_s", "x_m", "y_m", "note")
"""Columns of the rejections file beside a reviewed table (:func:`rejections_path`)."""

SAME_BOUNCE_S = 0.1
"""An automatic bounce this close in time to a manual or rejected one is that bounce."""

FLAG_CONFIDENCE = 0.9
"""A bounce with a lower confidence is flagged for review."""

FLAG_SIGMA_XY_M = 0.005
FLAG_SIGMA_T_S = 0.005
"""A bounce whose error bar exceeds these is flagged (the accuracy the annotation aims at)."""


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

def rejected_rows(table: pd.DataFrame, decisions: Sequence[Decision],
                  earlier: pd.DataFrame | None = None) -> pd.DataFrame:
    """The rows of ``table`` that ``decisions`` reject, as :data:`REJECTED_COLUMNS`, after
    the ``earlier`` rejections of the table (:func:`read_rejections`), which still hold."""
    import pandas as pd

    notes = {(d.throw, d.bounce): d.note for d in decisions if d.action is DecisionAction.REJECT}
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
                    same_bounce_s: float = SAME_BOUNCE_S) -> tuple[str, int]:
    """Re-run merge: the existing file's ``manual`` rows and its rejections win over ``new``.

    The existing file's ``auto`` rows are replaced by ``new``; a new automatic bounce within
    ``same_bounce_s`` of a manual row (the same bounce, corrected by hand) or of a rejected
    one (``<name>.rejected.csv``, :func:`rejections_path`) is dropped. Bounces are renumbered
    by time within each throw. The manual rows come back as the person wrote them, byte for
    byte (their line ending too) unless renumbered (:func:`hitme.tables.bounces_csv_text`).

    Returns
    -------
    text : str
        The merged ``bounces.csv``.
    dropped_as_rejected : int
        How many new bounces a kept rejection removed.

    Raises
    ------
    InputError, AnnotateError
        An unreadable or invalid existing file (:func:`hitme.tables.load_bounces`) or
        rejections file.
    """
    import pandas as pd

    from hitme.tables import KEPT_ROW, bounces_csv_text, load_bounces, read_bounces_text

    p = Path(existing_path)
    if not p.exists():
        return bounces_csv_text(new), 0
    old = load_bounces(p, complete=True).table
    kept = read_bounces_text(p, len(old))
    manual = old[old["source"] == "manual"].assign(**{KEPT_ROW: lambda t: t.index.astype(float)})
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
    return bounces_csv_text(renumber(out), kept), dropped


# --- the review as one call ------------------------------------------------------------------

class ReviewMode(enum.Enum):
    """How a person reviews the bounces (see the module notes)."""

    WINDOW = "window"
    SHEET = "sheet"
    DECISIONS = "decisions"
    SERVE = "serve"


@dataclass(frozen=True)
class ReviewConfig:
    """What to review, and how.

    Attributes
    ----------
    bounces : Path
        The ``bounces.csv`` to review.
    mode : ReviewMode
    video, grid, camera : Path, optional
        The overhead video, its grid.json and a camera file (best: the one ``annotate
        bounces --save-camera`` wrote). ``WINDOW`` and ``SHEET`` need the video and the grid;
        ``DECISIONS`` takes only the video (for the frame of a changed time, and its error bar).
    decisions : Path, optional
        ``DECISIONS``: the decisions CSV to apply.
    only_flagged : bool
        ``WINDOW``, ``SHEET``: only the flagged bounces (:func:`flagged`).
    ball_diameter_m : float
        The ball diameter ``annotate bounces`` used: the views are on the plane ``z = D/2``.
    click_sigma_m : float
        A person's floor-point error bar, per axis, m.
    serve : ServeOptions, optional
        ``SERVE``: where to serve the page (:class:`annotate.review_server.ServeOptions`).
    log : Path, optional
        ``SERVE``: the decisions CSV every decision is written to as it is made (read first
        if it exists: the review resumes), :func:`annotate.review_state.log_path` of the
        output.
    ball : BallConfig, optional
        ``SERVE``: the ball detector's settings for the ball's track on the floor view, whose
        detection at a frame is where a bounce added there lies (``--ball-colour``,
        ``--chroma-siting``; None: the detector's defaults, a yellow ball, centred chroma).

    Raises
    ------
    ValueError
        A mode without the files it needs, or a diameter or error bar that is not positive.
    """

    bounces: Path
    mode: ReviewMode = ReviewMode.WINDOW
    video: Path | None = None
    grid: Path | None = None
    camera: Path | None = None
    decisions: Path | None = None
    only_flagged: bool = False
    ball_diameter_m: float = DEFAULT_BALL_DIAMETER_M
    click_sigma_m: float = DEFAULT_CLICK_SIGMA_M
    serve: ServeOptions | None = None
    log: Path | None = None
    progress: Callable | None = None  # wraps the decode of the video: progress(frames, total)
    ball: BallConfig | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "mode", ReviewMode(self.mode))
        if self.mode is ReviewMode.SERVE and (self.serve is None or self.log is None):
            raise ValueError("the serve mode needs the serve options and the decisions log")
        if self.mode is ReviewMode.DECISIONS and self.decisions is None:
            raise ValueError("the decisions mode needs a decisions file")
        if self.mode is not ReviewMode.DECISIONS and (self.video is None or self.grid is None):
            raise ValueError(f"the {self.mode.value} mode needs the video and the grid")
        if not (self.ball_diameter_m > 0 and self.click_sigma_m > 0):
            raise ValueError("ball_diameter_m and click_sigma_m must be positive")


@dataclass(frozen=True)
class ReviewResult:
    """What a review produced; the console edge writes it.

    Attributes
    ----------
    mode : ReviewMode
    table : DataFrame
        The bounces as read.
    data : ReviewData or None
        ``WINDOW``, ``SHEET``: the views shown (the sheet is drawn from them); None in
        ``DECISIONS`` mode, and when no bounce was to be reviewed (:attr:`nothing_to_review`).
    decisions : tuple of Decision
        The person's decisions (read from the file, or made in the window).
    reviewed, rejected : DataFrame or None
        The reviewed table and the rejections to keep beside it (:data:`REJECTED_COLUMNS`,
        earlier ones carried along); None when there is no table to write (``SHEET``, or a
        window closed without ``w``).
    lonely_throws : tuple of int
        Throws of ``reviewed`` left with a single bounce (no flight for ``estimate``).
    warnings : tuple of str
    summary : dict
        The counts the console prints (``--json``).
    """

    mode: ReviewMode
    table: pd.DataFrame
    data: ReviewData | None = None
    decisions: tuple[Decision, ...] = ()
    reviewed: pd.DataFrame | None = None
    rejected: pd.DataFrame | None = None
    lonely_throws: tuple[int, ...] = ()
    warnings: tuple[str, ...] = ()
    summary: dict = field(default_factory=dict)

    @property
    def nothing_to_review(self) -> bool:
        """``WINDOW``, ``SHEET``: no bounce was to be reviewed (none flagged, with
        ``only_flagged``)."""
        return self.mode is not ReviewMode.DECISIONS and self.data is None


def run_review(config: ReviewConfig, *,
               on_warning: Callable[[str], None] | None = None,
               on_ready: Callable[[str, int], None] | None = None) -> ReviewResult:
    """Review the bounces of ``config.bounces`` as ``config.mode`` says (see the module notes).

    Bad input fails before any work (before a window opens): the table, its earlier
    rejections and the decisions are read first.

    Parameters
    ----------
    config : ReviewConfig
    on_warning : callable, optional
        Called with each warning as soon as it is known, before a window opens (so that a
        person sees, say, an uncertain focal length before reviewing); the result's
        ``warnings`` hold them too.
    on_ready : callable, optional
        ``SERVE``: called with the page's URL (token included) and the number of decisions
        resumed from the log, once the server is bound and before it serves.

    Raises
    ------
    InputError, AnnotateError, VideoError, RectificationError
        An unreadable or inconsistent table, rejections file, decisions file, video or grid;
        a decision the table does not allow (:func:`annotate.review_decisions.apply_decisions`).
    """
    from hitme.tables import load_bounces
    from hitme.video import read_frame_times

    table = load_bounces(config.bounces, complete=True).table
    earlier = read_rejections(config.bounces)  # read now: bad input fails early
    log = _resumed_log(config, table)
    if config.mode is ReviewMode.DECISIONS:
        decisions = read_decisions(config.decisions)
        # Applying decisions needs only the video's clock: the frame of a corrected time,
        # and the frame interval for its error bar.
        frame_times = None if config.video is None else read_frame_times(config.video)
        return _applied(config, table, decisions, earlier, frame_times, ())
    spec, camera_in = _grid_and_camera(config, on_warning)
    order = review_order(table, only_flagged=config.only_flagged)
    if not order:
        return ReviewResult(config.mode, table)
    if config.mode is ReviewMode.SERVE:
        return _served(config, table, spec, camera_in, order, earlier, log, on_warning,
                       on_ready)
    from annotate.panels import collect_panels

    data = collect_panels(config.video, table, order, spec, camera_in, config.ball_diameter_m,
                          progress=config.progress)
    _warn(data, on_warning)
    if config.mode is ReviewMode.SHEET:
        summary = {"bounces": len(table), "reviewed": len(data.panels),
                   "flagged": int(flagged(table).sum())}
        return ReviewResult(config.mode, table, data, warnings=tuple(data.warnings),
                            summary=summary)
    return _windowed(config, table, data, earlier)


def _warn(data: ReviewData, on_warning: Callable[[str], None] | None) -> None:
    if on_warning is not None:
        for w in data.warnings:
            on_warning(w)


def _windowed(config: ReviewConfig, table: pd.DataFrame, data: ReviewData,
              earlier: pd.DataFrame | None) -> ReviewResult:
    """Open the review window; the decisions applied if the person wrote them."""
    from annotate.review_window import run_window

    decisions, written = run_window(data)
    if not written:
        return ReviewResult(config.mode, table, data, tuple(decisions),
                            warnings=tuple(data.warnings))
    return _applied(config, table, decisions, earlier, data.frame_times_s, data.warnings,
                    data=data)


def _resumed_log(config: ReviewConfig, table: pd.DataFrame) -> ReviewLog | None:
    """``SERVE``: the decision log, read now (a log that cannot be read, or whose decisions
    the table does not allow, fails before any work)."""
    if config.mode is not ReviewMode.SERVE:
        return None
    from annotate.review_state import ReviewLog

    log = ReviewLog(config.log)
    # Only the decisions' consistency with the table is checked here (any frame interval
    # does for that); finish applies them with the video's clock.
    apply_decisions(table, log.decisions(), frame_interval_s=1.0, source=str(config.log),
                    table_source=str(config.bounces))
    return log


def _served(config: ReviewConfig, table: pd.DataFrame, spec: GridSpec,
            camera_in: CameraModel | None, order: Sequence[int], earlier: pd.DataFrame | None,
            log: ReviewLog, on_warning: Callable[[str], None] | None,
            on_ready: Callable[[str, int], None] | None) -> ReviewResult:
    """Decode the video once (:func:`annotate.review_scan.scan_video`: the panels, the frame
    clock, the stored frames, the track), then serve the review page until the person
    finishes; the result as the window's."""
    from annotate.review_scan import scan_video
    from annotate.review_server import ReviewServer
    from annotate.review_session import BrowserReview

    scan = scan_video(config.video, table, order, spec, camera_in, config.ball_diameter_m,
                      progress=config.progress, ball=config.ball)
    data, times = scan.data, scan.frame_times_s
    _warn(data, on_warning)
    review = BrowserReview(scan, table, spec, config.video, log, config.ball_diameter_m / 2,
                           config.click_sigma_m)
    try:
        server = ReviewServer(review, config.serve)
    except BaseException:
        review.close()
        raise
    if on_ready is not None:
        on_ready(server.url, len(log.decisions()))
    decisions = server.serve()
    if decisions is None:  # stopped before finishing: the log holds the decisions
        return ReviewResult(config.mode, table, data, tuple(log.decisions()),
                            warnings=tuple(data.warnings))
    return _applied(config, table, decisions, earlier, times, data.warnings, data=data)


def _grid_and_camera(config: ReviewConfig, on_warning: Callable[[str], None] | None = None,
                     ) -> tuple[GridSpec, CameraModel | None]:
    from hitme.camerafile import load_camera
    from hitme.gridfile import load_grid

    spec = load_grid(config.grid)
    camera = None if config.camera is None else load_camera(config.camera, config.video,
                                                            on_warning)
    return spec, camera


def _applied(config: ReviewConfig, table: pd.DataFrame, decisions: Sequence[Decision],
             earlier: pd.DataFrame | None, frame_times: np.ndarray | None,
             warnings: Sequence[str], data: ReviewData | None = None) -> ReviewResult:
    """The result of applying ``decisions``: the reviewed table, its rejections, the counts."""
    source = str(config.decisions) if config.mode is ReviewMode.DECISIONS else "the review"
    reviewed = apply_decisions(
        table, decisions, frame_times_s=frame_times, click_sigma_m=config.click_sigma_m,
        source=source, table_source=str(config.bounces))
    rejected = rejected_rows(table, decisions, earlier=earlier)
    counts = {a.value: sum(d.action is a for d in decisions)
              for a in (DecisionAction.REJECT, DecisionAction.MOVE, DecisionAction.ADD)}
    lonely = tuple(sorted(int(t) for t, n in reviewed.groupby("throw").size().items() if n == 1))
    summary = {"bounces_in": len(table), "bounces_out": len(reviewed), **counts,
               "manual": int((reviewed["source"] == "manual").sum())}
    return ReviewResult(config.mode, table, data, tuple(decisions), reviewed, rejected, lonely,
                        tuple(warnings), summary)


__all__ = [
    "FLAG_CONFIDENCE",
    "FLAG_SIGMA_T_S",
    "FLAG_SIGMA_XY_M",
    "REJECTED_COLUMNS",
    "SAME_BOUNCE_S",
    "ReviewConfig",
    "ReviewMode",
    "ReviewResult",
    "flagged",
    "merge_automatic",
    "read_rejections",
    "rejected_rows",
    "rejections_path",
    "review_order",
    "run_review",
]
