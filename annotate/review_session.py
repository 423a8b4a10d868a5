"""A review in the browser, as the server sees it: the bounces, their views, the decisions.

:class:`BrowserReview` holds what the one decode of the video collected
(:func:`annotate.review_scan.scan_video`: the camera, one :class:`annotate.panels.Panel` per
bounce in review order, every frame's time, the stored frames, the ball's track), the
decision log (:class:`annotate.review_state.ReviewLog`), the frame cache
(:mod:`annotate.review_frames`) and the views made from it (:mod:`annotate.review_views`).
The server (:mod:`annotate.review_server`) turns requests into its calls; it answers in plain
dicts (JSON).

A person's gestures become :class:`annotate.review_decisions.Decision` records with the same
meaning as in the window (:mod:`annotate.review_window`):

- a click on the view at plane point ``c`` in frame ``k`` moves the floor point to
  ``p + (c - e_k)``, ``e_k`` being where the automatic bounce puts the ball's centre at frame
  ``k``'s time (:func:`annotate.panels.expected_at`; as
  :meth:`annotate.panels.Panel.floor_point_from_click`, at any frame);
- picking frame ``k`` as the contact sets the time to frame ``k``'s (the frame nearest the
  automatic time means "keep the automatic time");
- reject (again: undo the rejection), accept (``keep``), clear (back to automatic);
- add: a new ``manual`` bounce at a frame's time, at the ball's detection there (or the
  current bounce's point), in the throw whose bounces span that time.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from typing import TYPE_CHECKING

import numpy as np

from annotate.floorview import FloorView, grid_lines_in_view
from annotate.panels import Panel, expected_at
from annotate.review_decisions import Decision, DecisionAction, apply_decisions, nearest_frames
from annotate.review_frames import FrameCache
from annotate.review_views import ViewCache, ViewMaps, encode_view, render_view

if TYPE_CHECKING:
    import pandas as pd

    from annotate.review_scan import Scan
    from annotate.review_state import ReviewLog
    from hitme.gridfile import GridSpec

KEYS: tuple[tuple[str, str], ...] = (
    ("← / →", "previous / next frame (Shift: 5 frames)"),
    ("Home", "the frame nearest the bounce time"),
    ("click", "the ball's centre here: move the floor point"),
    ("t", "this frame is the contact: re-time the bounce"),
    ("Enter / a", "accept and go to the next bounce"),
    ("r", "reject (again: un-reject)"),
    ("x", "clear this bounce's decision (automatic again)"),
    ("b", "add a missed bounce at this frame"),
    ("n / p", "next / previous bounce"),
    ("u / Ctrl+Z", "undo"),
    ("Shift+U / Ctrl+Y", "redo"),
    ("+ / - / 0", "zoom in / out / reset (wheel: zoom, drag: pan)"),
    ("?", "show / hide these keys"),
    ("F", "finish: write the reviewed bounces"),
)
"""Every action of the page and its key (shown on the page)."""


def _num(v: float) -> float | None:
    """A float for JSON (NaN and infinities as null)."""
    v = float(v)
    return v if math.isfinite(v) else None


def _points(a) -> list[list[float]]:
    return np.round(np.asarray(a, dtype=float), 6).tolist()


def panel_key(panel: Panel) -> str:
    """The key of a table bounce's item (as :func:`annotate.review_state.decision_key`)."""
    return f"t{panel.throw}b{panel.bounce}"


class BrowserReview:
    """The state of one browser review (see the module notes).

    Parameters
    ----------
    scan : Scan
        The one decode of the video (:func:`annotate.review_scan.scan_video`) on the bounces
        in review order; its store becomes the frame cache's (:meth:`close` removes it).
    table : DataFrame
        The bounces as read.
    spec : GridSpec
    video : path-like
    log : ReviewLog
    radius_m : float
        D/2: the views' plane and the outlines' ball.
    click_sigma_m : float
        For the check at finish (:func:`apply_decisions`).
    """

    def __init__(self, scan: Scan, table: pd.DataFrame, spec: GridSpec, video,
                 log: ReviewLog, radius_m: float, click_sigma_m: float) -> None:
        self.data = scan.data
        self.table = table
        self.spec = spec
        self.video = str(video)
        self.times = np.asarray(scan.frame_times_s, dtype=float)
        self.log = log
        self.radius_m = radius_m
        self.click_sigma_m = click_sigma_m
        self.frames = FrameCache(video, self.times, scan.crop, scan.store)
        self.views = ViewCache()
        self.maps = ViewMaps(self.data.camera)
        self.panels = {panel_key(p): p for p in self.data.panels}
        self._added_views: dict[str, FloorView] = {}
        self._covered: dict[str, bool] = {}  # item key: its view is inside the stored crop
        self.track = scan.track
        # A gesture reads the decision it changes: two at once (two tabs) must not interleave.
        self._gesture = threading.Lock()
        self._seed_views(scan.maps)

    # --- items: the table's bounces under review, and the added ones ------------------------

    def item(self, key: str) -> Panel:
        """The panel of item ``key`` (an added bounce's is made from its decision).

        Raises
        ------
        KeyError
            No such item.
        """
        if key in self.panels:
            return self.panels[key]
        d = self.log.state.as_dict().get(key)
        if d is None or d.action is not DecisionAction.ADD:
            raise KeyError(key)
        view = self._added_views.setdefault(key, self._view_at(d.x_m, d.y_m))
        nan = float("nan")
        return Panel(-1, d.throw, 0, d.t_s, d.x_m, d.y_m, nan, nan, nan, 1.0, "manual", False,
                     view)

    def _view_at(self, x_m: float, y_m: float) -> FloorView:
        ref = self.data.panels[0].view
        return FloorView(x_m, y_m, ref.half_m, ref.m_per_px, ref.z_m)

    def nearest_index(self, t_s: float) -> int:
        return int(nearest_frames(self.times, t_s)[0])

    def _seed_views(self, maps_of_panels: tuple) -> None:
        """The frames the panels rectified during the decode go into the view cache,
        encoded, and out of the panels (raw, 0.27 MB each); their remap tables are kept."""
        for (key, p), maps in zip(self.panels.items(), maps_of_panels, strict=True):
            self.maps.seed(key, p.view, maps)
            for t, image in zip(p.frame_times_s, p.images, strict=True):
                self.views.put(key, self.nearest_index(t), encode_view(image))
            p.images = []

    # --- what the page shows ----------------------------------------------------------------

    def session_json(self) -> dict:
        """What does not change during the review: frames, bounces, items, keys."""
        t = self.table
        return {
            "video": self.video.rsplit("/", 1)[-1],
            "camera_method": self.data.camera_method,
            "warnings": list(self.data.warnings),
            "frame_times_s": np.round(self.times, 6).tolist(),
            "radius_m": self.radius_m,
            "keys": [list(k) for k in KEYS],
            "items": [self._item_json(k, p) for k, p in self.panels.items()],
            "bounces": [{"key": f"t{int(r.throw)}b{int(r.bounce)}", "throw": int(r.throw),
                         "bounce": int(r.bounce), "t_s": float(r.t_s)}
                        for r in t.itertuples()],
        }

    def _item_json(self, key: str, p: Panel) -> dict:
        x0, x1, y0, y1 = p.view.extent
        lines = p.grid_lines if p.row >= 0 else grid_lines_in_view(
            self.data.camera, p.view, self.spec.size_m, self.spec.cells)
        return {
            "key": key, "throw": p.throw, "bounce": p.bounce, "t_s": p.t_s, "x_m": p.x_m,
            "y_m": p.y_m, "sigma_t_s": _num(p.sigma_t_s), "sigma_x_m": _num(p.sigma_x_m),
            "sigma_y_m": _num(p.sigma_y_m), "corr_xy": p.corr_xy,
            "confidence": _num(p.confidence), "source": p.source, "flagged": p.flagged,
            "moving": p.moving, "added": p.row < 0, "extent": [x0, x1, y0, y1],
            "size_px": p.view.size_px, "nearest_frame": self.nearest_index(p.t_s),
            "grid_lines": [_points(line) for line in lines],
        }

    def state_json(self) -> dict:
        """The decisions as they stand, the added items, undo/redo depth, the log's version."""
        undo, redo = self.log.counts()
        decisions = {}
        added = []
        for key, d in self.log.state.decisions:
            decisions[key] = {"action": d.action.value, "t_s": d.t_s, "x_m": d.x_m,
                              "y_m": d.y_m}
            if d.action is DecisionAction.ADD:
                added.append(self._item_json(key, self.item(key)))
        return {"version": self.log.version, "decisions": decisions, "added": added,
                "undo": undo, "redo": redo, "log": str(self.log.path),
                "track_ready": self.track is not None}

    def track_json(self) -> dict:
        tr = self.track
        if tr is None:
            return {"ready": False}
        return {"ready": True, "t_s": _points(tr.t_s), "x_m": _points(tr.x_m),
                "y_m": _points(tr.y_m), "size_m": self.spec.size_m}

    def overlay(self, key: str, index: int) -> dict:
        """Where the automatic bounce puts the ball at frame ``index``'s time, in item
        ``key``'s view (plane metres)."""
        p = self.item(key)
        t = float(self.times[self._check_index(index)])
        xy, outline = expected_at(p, self.data.camera, self.radius_m, t)
        return {"frame": index, "t_s": t, "dt_ms": 1e3 * (t - p.t_s),
                "expected_xy": _points(xy), "outline": _points(outline)}

    def view(self, key: str, index: int) -> bytes:
        """Item ``key``'s view of frame ``index``, encoded (cached)."""
        p = self.item(key)
        self._check_index(index)
        cached = self.views.get(key, index)
        if cached is not None:
            return cached
        maps = self.maps.of(key, p.view)
        # A view reaching past what the frame cache stores (an added bounce off the grid)
        # is made from a whole decoded frame.
        covered = self._covered.get(key)
        if covered is None:
            covered = self._covered.setdefault(key, self.frames.crop.covers(maps))
        frame = self.frames.get(index, whole=not covered)
        out = render_view(frame, maps)
        self.views.put(key, index, out)
        return out

    def _check_index(self, index: int) -> int:
        if not 0 <= index < len(self.times):
            raise IndexError(f"frame {index} is outside the video (0..{len(self.times) - 1})")
        return index

    # --- a person's gestures ----------------------------------------------------------------

    def decide(self, key: str, op: str, frame: int | None = None, x_m: float | None = None,
               y_m: float | None = None) -> dict:
        """Apply one gesture (``point``, ``time``, ``reject``, ``accept``, ``clear``) to item
        ``key``; the new state.

        Raises
        ------
        KeyError, IndexError, ValueError
            No such item, a frame outside the video, an unknown gesture or bad values.
        """
        with self._gesture:
            p = self.item(key)
            old = self.log.state.as_dict().get(key)
            if p.row < 0:
                new = self._decide_added(p, old, op, frame, x_m, y_m)
            else:
                new = self._decide_table(p, old, op, frame, x_m, y_m)
            self.log.set(key, new)
            return self.state_json()

    def _clicked(self, p: Panel, frame: int | None, x_m, y_m) -> tuple[float, float]:
        if frame is None or x_m is None or y_m is None:
            raise ValueError("a point needs the frame and the clicked x_m, y_m")
        (ex, ey), _ = expected_at(p, self.data.camera, self.radius_m,
                                  float(self.times[self._check_index(frame)]))
        return float(p.x_m + (float(x_m) - ex)), float(p.y_m + (float(y_m) - ey))

    def _decide_table(self, p: Panel, old: Decision | None, op: str, frame, x_m,
                      y_m) -> Decision | None:
        base = old if old is not None and old.action is DecisionAction.MOVE else None
        values = {"t_s": base.t_s if base else None, "x_m": base.x_m if base else None,
                  "y_m": base.y_m if base else None}
        if op == "point":
            values["x_m"], values["y_m"] = self._clicked(p, frame, x_m, y_m)
        elif op == "time":
            k = self._check_index(int(frame))
            # The frame nearest the automatic time means "keep the automatic time".
            values["t_s"] = None if k == self.nearest_index(p.t_s) else float(self.times[k])
        elif op == "reject":
            rejected = old is not None and old.action is DecisionAction.REJECT
            return None if rejected else Decision(p.throw, p.bounce, DecisionAction.REJECT)
        elif op == "accept":
            return old if old is not None else Decision(p.throw, p.bounce, DecisionAction.KEEP)
        elif op == "clear":
            return None
        else:
            raise ValueError(f"unknown gesture {op!r}")
        if all(v is None for v in values.values()):
            return None
        return Decision(p.throw, p.bounce, DecisionAction.MOVE, **values)

    def _decide_added(self, p: Panel, old: Decision, op: str, frame, x_m,
                      y_m) -> Decision | None:
        if op == "point":
            x, y = self._clicked(p, frame, x_m, y_m)
            return dataclasses.replace(old, x_m=x, y_m=y)
        if op == "time":
            return dataclasses.replace(old, t_s=float(self.times[self._check_index(int(frame))]))
        if op in ("reject", "clear"):
            return None  # an added bounce rejected is no bounce at all
        if op == "accept":
            return old
        raise ValueError(f"unknown gesture {op!r}")

    def add(self, frame: int, near: str | None = None) -> dict:
        """Add a bounce at frame ``frame``'s time (see the module notes); the new state and
        the new item's key."""
        t = float(self.times[self._check_index(int(frame))])
        x, y = self._point_at(frame, near)
        with self._gesture:
            key = self.log.add(Decision(self._throw_at(t), None, DecisionAction.ADD, t_s=t,
                                        x_m=x, y_m=y))
            return {**self.state_json(), "key": key}

    def _point_at(self, frame: int, near: str | None) -> tuple[float, float]:
        """The ball's detection at ``frame`` if the track has one, else item ``near``'s point."""
        tr = self.track
        t = self.times[frame]
        if tr is not None and len(tr.t_s):
            j = int(np.argmin(np.abs(tr.t_s - t)))
            if abs(tr.t_s[j] - t) < 1e-6:
                return float(tr.x_m[j]), float(tr.y_m[j])
        p = self.item(near) if near is not None else self.data.panels[0]
        return float(p.x_m), float(p.y_m)

    def _throw_at(self, t_s: float) -> int:
        """The throw whose bounces span ``t_s``, else that of the bounce nearest in time."""
        g = self.table.groupby("throw")["t_s"].agg(["min", "max"])
        inside = g[(g["min"] <= t_s) & (g["max"] >= t_s)]
        if len(inside):
            return int(inside.index[0])
        tt = self.table["t_s"].to_numpy(dtype=float)
        return int(self.table["throw"].iloc[int(np.argmin(np.abs(tt - t_s)))])

    def undo(self) -> dict:
        with self._gesture:
            self.log.undo()
            return self.state_json()

    def redo(self) -> dict:
        with self._gesture:
            self.log.redo()
            return self.state_json()

    def checked_decisions(self) -> list[Decision]:
        """The decisions, checked by applying them (as finish will).

        Raises
        ------
        AnnotateError
            Decisions the table does not allow.
        """
        decisions = self.log.decisions()
        apply_decisions(self.table, decisions, frame_times_s=self.times,
                        click_sigma_m=self.click_sigma_m, source=str(self.log.path))
        return decisions

    # --- the background work --------------------------------------------------------------

    def start(self) -> None:
        """Start the frame cache's fill thread (:meth:`annotate.review_frames.FrameCache.start`)."""
        self.frames.start()

    def close(self) -> None:
        """Stop it and remove the stored frames (memory and temporary folder)."""
        self.frames.close()


__all__ = ["KEYS", "BrowserReview", "panel_key"]
