"""The review of bounces by a person: the views of each bounce, an interactive window, a sheet.

:func:`collect_panels` decodes the video once and keeps, for every bounce to review, the
rectified views (:mod:`annotate.floorview`) of the frames around its time. A panel shows the
frame nearest the bounce large, with the automatic floor point and its 2-sigma ellipse, and the
neighbouring frames small, titled by their time relative to the bounce. In every frame the
dashed outline is where the automatic bounce puts the ball *at that frame's time*: a frame is
up to half a frame interval from the contact, and by then the ball has moved on (1-3 m/s) and
risen, so its image is not on the contact point. The motion comes from the neighbouring
bounces of the throw (the flights between them, drag-free); a throw's only bounce has none,
and its outline is drawn at the contact point.

Two ways to review, with the same panels:

- :class:`ReviewSession`, a matplotlib window: ``→``/``n`` and ``←``/``p`` move between
  bounces, a click on the ball's centre in the large view moves the floor point by the
  click's offset from the dashed outline's centre (the ball seen where the outline says
  it should be is the automatic point), a click on a small view
  sets the bounce time to that frame's, ``r`` rejects (again: undo), ``k`` clears the
  decision, ``w`` writes the reviewed table and closes, ``q`` closes without writing;
- :func:`write_sheet`, a PDF with one page per bounce (any machine, no display), after which
  the person writes a decisions CSV (:data:`annotate.review.DECISION_COLUMNS`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from annotate.errors import RectificationError
from annotate.floorview import FloorView, grid_lines_in_view, view_bgr
from annotate.review import Decision, flagged
from hitme.ballistics import G_STANDARD
from hitme.camera import CameraModel
from hitme.gridfile import GridSpec

if TYPE_CHECKING:
    import pandas as pd

HELP = ("→/n next, ←/p previous · click the large view: floor point · click a small view: "
        "bounce time · r reject · k keep as found · w write and close · q close")


@dataclass
class Panel:
    """One bounce to review: its row of the table and the views of the frames around it."""

    row: int
    throw: int
    bounce: int
    t_s: float
    x_m: float
    y_m: float
    sigma_t_s: float
    sigma_x_m: float
    sigma_y_m: float
    confidence: float
    source: str
    flagged: bool
    view: FloorView
    corr_xy: float = 0.0
    moving: bool = False
    """The throw's neighbouring bounces give the ball's motion around this one."""
    frame_times_s: list[float] = field(default_factory=list)
    images: list[NDArray[np.uint8]] = field(default_factory=list)
    expected_xy: list[NDArray[np.float64]] = field(default_factory=list)
    """Per frame: where the automatic bounce puts the ball's image centre on the view plane."""
    outlines: list[NDArray[np.float64]] = field(default_factory=list)
    """Per frame: the exact outline of the ball's image there, on the view plane (n, 2)."""
    grid_lines: list[NDArray[np.float64]] = field(default_factory=list)

    @property
    def nearest(self) -> int:
        """Index (into the panel's frames) of the frame nearest the bounce time."""
        return int(np.argmin(np.abs(np.asarray(self.frame_times_s) - self.t_s)))

    def floor_point_from_click(self, x_m: float, y_m: float,
                               frame: int | None = None) -> tuple[float, float]:
        """The floor point a click on the ball's centre in ``frame`` (default: the nearest)
        means: the automatic point moved by the click's offset from the expected centre."""
        k = self.nearest if frame is None else frame
        if not self.expected_xy:
            return float(x_m), float(y_m)
        ex, ey = self.expected_xy[k]
        return float(self.x_m + (x_m - ex)), float(self.y_m + (y_m - ey))


@dataclass
class ReviewData:
    """Everything the review shows: the panels in review order, the camera and how it was
    solved, the decoded frames' times (from the first to the last any panel needs)."""

    panels: list[Panel]
    camera: CameraModel
    camera_method: str
    frame_times_s: NDArray[np.float64]
    warnings: list[str] = field(default_factory=list)


def collect_panels(
    video: str | os.PathLike,
    table: pd.DataFrame,
    order: Sequence[int],
    spec: GridSpec,
    camera_in: CameraModel | None,
    diameter_m: float = 0.17,
    frames_around: int = 2,
    half_m: float = 0.3,
    m_per_px: float = 0.002,
    tag_backend: str = "apriltag",
    g: float = G_STANDARD,
) -> ReviewData:
    """Decode ``video`` once and build the panels of the rows ``order`` of ``table``.

    The camera comes from the first frame's tags exactly as ``annotate bounces`` solves it
    (PnP with ``camera_in``'s intrinsics, or calibration from the tags without). Decoding
    stops after the last frame any panel needs.

    Parameters
    ----------
    video : path-like
    table : DataFrame
        The bounces (``bounces.csv``); the neighbours of a bounce give the ball's motion.
    order : sequence of int
        Row positions of ``table`` to review, in order (:func:`annotate.review.review_order`).
    spec : GridSpec
    camera_in : CameraModel, optional
        Known intrinsics (else calibrated from the tags).
    diameter_m : float
        Ball diameter: the views are on the plane z = D/2.
    frames_around : int
        Frames shown on each side of the one nearest the bounce.
    half_m, m_per_px : float
        Half side and resolution of each view.
    tag_backend : str
    g : float
        Gravity, for the ball's motion near the contact.

    Raises
    ------
    VideoError, RectificationError
        An unreadable video, or no usable tags on its first frame.
    """
    from annotate.homography import rectify_tags
    from annotate.video import probe, read_frames
    from hitme.tags import detect_tags

    path = str(video)
    info = probe(path)
    if camera_in is not None:
        camera_in.check_image_size(info.width, info.height)
    dt = 1.0 / info.average_fps if np.isfinite(info.average_fps) and info.average_fps > 0 \
        else 1.0 / 30.0
    half_window = (frames_around + 1.0) * dt  # trimmed to nearest +- frames_around below
    flags = flagged(table)
    rows = table.reset_index(drop=True)
    panels = []
    motion = {}
    for i in order:
        r = rows.iloc[i]
        corr = float(r.corr_xy) if "corr_xy" in rows and np.isfinite(r.corr_xy) else 0.0
        motion[int(i)] = bounce_motion(rows, int(i), g)
        panels.append(Panel(
            int(i), int(r.throw), int(r.bounce), float(r.t_s), float(r.x_m), float(r.y_m),
            float(r.sigma_t_s), float(r.sigma_x_m), float(r.sigma_y_m), float(r.confidence),
            str(r.source), bool(flags[i]),
            FloorView(float(r.x_m), float(r.y_m), half_m, m_per_px, diameter_m / 2),
            corr_xy=corr, moving=motion[int(i)] is not None,
        ))
    t_end = max((p.t_s + half_window for p in panels), default=-np.inf)
    camera: CameraModel | None = None
    method = ""
    warnings: list[str] = []
    maps: list = []
    times: list[float] = []
    for frame in read_frames(path):
        times.append(frame.t_s)
        if camera is None:
            tags = detect_tags(frame.y, spec.family, backend=tag_backend, quad_decimate=2.0)
            if len(tags) == 0:
                raise RectificationError("no grid tag found on the first frame", path)
            _, rect = rectify_tags(tags, spec, camera_in, info.width, info.height, path,
                                   leave_one_out=False)
            camera, method = rect.camera, rect.method
            warnings.extend(rect.warnings)
            maps = [p.view.maps(camera) for p in panels]
            for p in panels:
                p.grid_lines = grid_lines_in_view(camera, p.view, spec.size_m, spec.cells)
        for p, m in zip(panels, maps, strict=True):
            if abs(frame.t_s - p.t_s) <= half_window:
                p.frame_times_s.append(frame.t_s)
                p.images.append(view_bgr(frame.y, frame.cb, frame.cr, m))
        if frame.t_s > t_end:
            break
    for p in panels:
        if p.images:
            k = p.nearest
            lo, hi = max(k - frames_around, 0), k + frames_around + 1
            p.frame_times_s, p.images = p.frame_times_s[lo:hi], p.images[lo:hi]
            for t in p.frame_times_s:
                centre = ball_centre_at(p, motion[p.row], t, diameter_m / 2, g)
                xy, outline = _seen_on_plane(camera, centre, diameter_m / 2, p.view.z_m)
                p.expected_xy.append(xy)
                p.outlines.append(outline)
    if method == "homography":
        warnings.append("the camera's focal length is not known (no --camera, straight-down "
                        "view): floor points placed in the review carry its uncertainty; pass "
                        "the camera that annotate bounces --save-camera wrote")
    for p in panels:
        if not p.images:
            warnings.append(f"throw {p.throw} bounce {p.bounce}: no frame of the video near "
                            f"t = {p.t_s:.3f} s")
    assert camera is not None  # read_frames raises on a video without frames
    return ReviewData(panels, camera, method, np.asarray(times), warnings)


def bounce_motion(table: pd.DataFrame, row: int, g: float = G_STANDARD):
    """The ball's velocity just before and just after bounce ``row``, or None.

    From the drag-free flights to the throw's neighbouring bounces (eq. 10 with both ends at
    the contact height: horizontal ``Δxy / τ``, vertical ``∓ g τ / 2``). A missing side (the
    first or last bounce) takes the other side's; a throw's only bounce has no motion.
    Returns ``(v_in, v_out)``, each ``(3,)`` m/s.
    """
    throw = table["throw"].to_numpy()
    t = table["t_s"].to_numpy(dtype=float)
    xy = table[["x_m", "y_m"]].to_numpy(dtype=float)
    same = np.flatnonzero(throw == throw[row])
    same = same[np.argsort(t[same], kind="stable")]
    k = int(np.flatnonzero(same == row)[0])

    def flight(a: int, b: int) -> NDArray[np.float64] | None:
        tau = t[b] - t[a]
        if not tau > 0:
            return None
        return np.r_[(xy[b] - xy[a]) / tau, 0.5 * g * tau]

    before = flight(same[k - 1], row) if k > 0 else None
    after = flight(row, same[k + 1]) if k + 1 < len(same) else None
    if before is None and after is None:
        return None
    if before is None:
        before = after
    if after is None:
        after = before
    # Descending into the bounce, rising out of it.
    return np.r_[before[:2], -before[2]], after


def ball_centre_at(panel: Panel, motion, t_s: float, radius_m: float,
                   g: float = G_STANDARD) -> NDArray[np.float64]:
    """Where the automatic bounce puts the ball's centre (G, m) at time ``t_s``.

    Near the contact the flight is a parabola through the contact point at the centre's
    contact height with the velocity of :func:`bounce_motion` (at the contact point itself
    when there is none).
    """
    c = np.array([panel.x_m, panel.y_m, radius_m])
    if motion is None:
        return c
    dt = t_s - panel.t_s
    v = motion[1] if dt >= 0 else motion[0]
    return c + v * dt - 0.5 * g * dt**2 * np.array([0.0, 0.0, 1.0])


def _seen_on_plane(camera: CameraModel, centre_g: NDArray[np.float64], radius_m: float,
                   z_m: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A ball at ``centre_g`` as the view plane ``z = z_m`` shows it: its centre's ray
    through the plane (x, y), and its exact image outline mapped onto the plane (n, 2)."""
    cam_c = camera.centre_g()
    s = (z_m - cam_c[2]) / (centre_g[2] - cam_c[2])
    xy = (cam_c + s * (centre_g - cam_c))[:2]
    try:
        px = camera.sphere_outline_px(camera.grid_to_camera(centre_g[None])[0], radius_m)
    except ValueError:
        px = np.zeros((0, 2))
    outline = camera.pixels_to_plane(px, z_m)[:, :2] if len(px) else np.zeros((0, 2))
    return xy, outline


# --- drawing ----------------------------------------------------------------------------------

def _layout(fig, n_small: int):
    """The large view above, ``n_small`` small views in a row below, an info line on top."""
    gs = fig.add_gridspec(2, max(n_small, 1), height_ratios=[4, 1], hspace=0.25, wspace=0.05,
                          top=0.88, bottom=0.04, left=0.04, right=0.98)
    main = fig.add_subplot(gs[0, :])
    small = [fig.add_subplot(gs[1, k]) for k in range(n_small)]
    return main, small


def _ellipse_2sigma(ax, x: float, y: float, sx: float, sy: float, rho: float, **style) -> None:
    from matplotlib.patches import Ellipse

    cov = np.array([[sx * sx, rho * sx * sy], [rho * sx * sy, sy * sy]])
    w, v = np.linalg.eigh(cov)
    angle = float(np.degrees(np.arctan2(v[1, 1], v[0, 1])))
    ax.add_patch(Ellipse((x, y), 4 * np.sqrt(max(w[1], 0.0)), 4 * np.sqrt(max(w[0], 0.0)),
                         angle=angle, fill=False, **style))


def _mark(ax, panel: Panel, decision: Decision | None, frame: int, large: bool) -> None:
    _ellipse_2sigma(ax, panel.x_m, panel.y_m, panel.sigma_x_m, panel.sigma_y_m, panel.corr_xy,
                    color="cyan", lw=1.0)
    ax.plot(panel.x_m, panel.y_m, "+", color="cyan", ms=12 if large else 6, mew=1.5)
    if panel.outlines and len(panel.outlines[frame]):
        o = np.vstack([panel.outlines[frame], panel.outlines[frame][:1]])
        ax.plot(o[:, 0], o[:, 1], "--", color="cyan", lw=0.8)
        ex, ey = panel.expected_xy[frame]
        ax.plot(ex, ey, ".", color="cyan", ms=4)
    if decision is not None and decision.action == "move" and (
            decision.x_m is not None or decision.y_m is not None):
        x = decision.x_m if decision.x_m is not None else panel.x_m
        y = decision.y_m if decision.y_m is not None else panel.y_m
        ax.plot(x, y, "x", color="magenta", ms=12 if large else 6, mew=2)
        if panel.outlines and len(panel.outlines[frame]):
            o = np.vstack([panel.outlines[frame], panel.outlines[frame][:1]])
            o = o + np.array([x - panel.x_m, y - panel.y_m])
            ax.plot(o[:, 0], o[:, 1], "--", color="magenta", lw=0.8)


def _title(panel: Panel, decision: Decision | None, index: int, count: int) -> str:
    what = "kept as found"
    if decision is not None and decision.action == "reject":
        what = "REJECTED"
    elif decision is not None and decision.action == "move":
        parts = []
        if decision.t_s is not None:
            parts.append(f"t → {decision.t_s:.4f} s")
        if decision.x_m is not None:
            parts.append(f"x, y → {decision.x_m:.4f}, {decision.y_m:.4f} m")
        what = "moved: " + ", ".join(parts)
    flag = "flagged · " if panel.flagged else ""
    if not panel.moving:
        flag += "single bounce: outline at the contact point · "
    return (f"[{index + 1}/{count}] throw {panel.throw} bounce {panel.bounce} ({panel.source}) · "
            f"{flag}confidence {panel.confidence:.2f}\n"
            f"t = {panel.t_s:.4f} ± {1e3 * panel.sigma_t_s:.1f} ms · x = {panel.x_m:.4f} ± "
            f"{1e3 * panel.sigma_x_m:.1f} mm · y = {panel.y_m:.4f} ± {1e3 * panel.sigma_y_m:.1f} mm"
            f" · {what}")


def draw_panel(fig, panel: Panel, decision: Decision | None, index: int = 0, count: int = 1,
               help_text: str | None = None):
    """Draw ``panel`` into ``fig`` (cleared); return (large axes, small axes)."""
    fig.clear()
    n = len(panel.images)
    main, small = _layout(fig, n)
    ext = panel.view.extent
    if n:
        k = panel.nearest
        main.imshow(panel.images[k][..., ::-1], origin="lower", extent=ext,
                    interpolation="nearest")
        dt_ms = 1e3 * (panel.frame_times_s[k] - panel.t_s)
        main.set_xlabel(f"x (m) · this frame is {dt_ms:+.1f} ms from the bounce time",
                        fontsize=8)
    else:
        main.text(0.5, 0.5, "no frame near this time", ha="center", transform=main.transAxes)
    for line in panel.grid_lines:
        main.plot(line[:, 0], line[:, 1], color="orange", lw=0.6, alpha=0.7)
    if n:
        _mark(main, panel, decision, panel.nearest, large=True)
    main.set_xlim(ext[0], ext[1])
    main.set_ylim(ext[2], ext[3])
    main.set_aspect("equal")
    main.tick_params(labelsize=7)
    chosen_t = decision.t_s if decision is not None and decision.action == "move" else None
    for j, ax in enumerate(small):
        ax.imshow(panel.images[j][..., ::-1], origin="lower", extent=ext, interpolation="nearest")
        _mark(ax, panel, decision, j, large=False)
        t = panel.frame_times_s[j]
        picked = chosen_t is not None and abs(t - chosen_t) < 1e-9
        ax.set_title(f"{1e3 * (t - panel.t_s):+.0f} ms", fontsize=7,
                     color="magenta" if picked else "black")
        ax.set_xticks([])
        ax.set_yticks([])
        if picked:
            for s in ax.spines.values():
                s.set_color("magenta")
                s.set_linewidth(2)
    rejected = decision is not None and decision.action == "reject"
    fig.suptitle(_title(panel, decision, index, count), fontsize=9,
                 color="red" if rejected else "black")
    if help_text:
        fig.text(0.5, 0.005, help_text, ha="center", va="bottom", fontsize=7, color="0.3")
    return main, small


# --- the interactive window -------------------------------------------------------------------

class ReviewSession:
    """Keyboard and mouse review of :class:`ReviewData` in a matplotlib figure.

    The figure's events drive it (so it runs the same under any matplotlib backend, and
    tests drive it with synthetic events). :attr:`decisions` holds one
    :class:`annotate.review.Decision` per bounce the person changed; :attr:`finished` is
    ``"write"`` after ``w``, ``"quit"`` after ``q``, None while reviewing.
    """

    def __init__(self, data: ReviewData, fig=None) -> None:
        if fig is None:
            import matplotlib.pyplot as plt

            fig = plt.figure(figsize=(10, 8))
        self.data = data
        self.fig = fig
        self.index = 0
        self.decisions: dict[tuple[int, int], Decision] = {}
        self.finished: str | None = None
        self._main = None
        self._small: list = []
        manager = getattr(fig.canvas, "manager", None)
        if manager is not None and getattr(manager, "key_press_handler_id", None) is not None:
            # matplotlib's own keys (p pan, k log scale, r home, q quit...) would act too.
            fig.canvas.mpl_disconnect(manager.key_press_handler_id)
        fig.canvas.mpl_connect("key_press_event", self.on_key)
        fig.canvas.mpl_connect("button_press_event", self.on_click)
        fig.canvas.mpl_connect("close_event", self.on_close)
        self.redraw()

    @property
    def panel(self) -> Panel:
        return self.data.panels[self.index]

    def _key(self, panel: Panel | None = None) -> tuple[int, int]:
        p = panel or self.panel
        return p.throw, p.bounce

    def redraw(self) -> None:
        if not self.data.panels:
            self.fig.clear()
            self.fig.suptitle("no bounce to review")
            self.fig.canvas.draw_idle()
            return
        self._main, self._small = draw_panel(
            self.fig, self.panel, self.decisions.get(self._key()), self.index,
            len(self.data.panels), HELP)
        self.fig.canvas.draw_idle()

    def _set(self, decision: Decision | None) -> None:
        if decision is None:
            self.decisions.pop(self._key(), None)
        else:
            self.decisions[self._key()] = decision
        self.redraw()

    def _moved(self, **changes) -> Decision | None:
        """The current bounce's move decision with ``changes`` (keeping earlier ones), or
        None when nothing is left changed."""
        p = self.panel
        old = self.decisions.get(self._key())
        base = old if old is not None and old.action == "move" else None
        values = {"t_s": base.t_s if base else None, "x_m": base.x_m if base else None,
                  "y_m": base.y_m if base else None}
        values.update(changes)
        if all(v is None for v in values.values()):
            return None
        return Decision(p.throw, p.bounce, "move", **values)

    def on_key(self, event) -> None:
        if self.finished or not self.data.panels:
            if event.key in ("w", "q", "escape"):
                self._finish("write" if event.key == "w" else "quit")
            return
        key = event.key
        if key in ("right", "n", " "):
            self.index = (self.index + 1) % len(self.data.panels)
            self.redraw()
        elif key in ("left", "p", "backspace"):
            self.index = (self.index - 1) % len(self.data.panels)
            self.redraw()
        elif key == "r":
            old = self.decisions.get(self._key())
            is_rejected = old is not None and old.action == "reject"
            self._set(None if is_rejected else
                      Decision(self.panel.throw, self.panel.bounce, "reject"))
        elif key == "k":
            self._set(None)
        elif key in ("w", "q", "escape"):
            self._finish("write" if key == "w" else "quit")

    def on_click(self, event) -> None:
        if self.finished or not self.data.panels or event.inaxes is None or event.button != 1:
            return
        if event.inaxes is self._main and event.xdata is not None:
            x, y = self.panel.floor_point_from_click(float(event.xdata), float(event.ydata))
            self._set(self._moved(x_m=x, y_m=y))
        elif event.inaxes in self._small:
            j = self._small.index(event.inaxes)
            # The frame nearest the automatic time means "keep the automatic time".
            t = None if j == self.panel.nearest else float(self.panel.frame_times_s[j])
            self._set(self._moved(t_s=t))

    def on_close(self, event=None) -> None:
        """The window was closed (by ``w``, ``q`` or the window manager)."""
        if self.finished is None:
            self.finished = "quit"

    def _finish(self, how: str) -> None:
        self.finished = how
        import matplotlib.pyplot as plt

        plt.close(self.fig)

    def decision_list(self) -> list[Decision]:
        """The decisions, in the order of the bounces in the table."""
        return sorted(self.decisions.values(), key=lambda d: (d.throw, d.bounce or 0))


# --- the sheet --------------------------------------------------------------------------------

SHEET_INSTRUCTIONS = """\
Review sheet: one page per bounce, the bounces the automatic pass is least sure of first
(the list below: # is the [#/N] in each page's title).

Each page: the frame nearest the bounce time, resampled onto the plane of the ball's centre
at contact (z = D/2), so the ball at contact is centred on its floor point. Cyan: the
automatic floor point (+) and its 2-sigma ellipse, and (dashed) where the automatic bounce
puts the ball at that frame's time: the ball moves on after the contact, so in a frame off the
contact time its image is off the point. Orange: the printed grid lines where the camera sees
them. Below: the neighbouring frames, titled by their time relative to the bounce. Axes read
grid metres. If the ball is off its dashed outline, the floor point is off by the same
vector: move it by that much.

To correct the table, write a decisions CSV with the columns
    throw,bounce,action,t_s,x_m,y_m
one row per bounce to change (leave a value empty to keep it):
    2,3,reject,,,                     not a bounce
    1,2,move,,1.234,0.567             the floor point is elsewhere
    1,3,move,3.7170,,                 the contact is in another frame (its time)
    3,,add,8.1234,2.100,1.050         a bounce the automatic pass missed
and apply it:
    annotate review bounces.csv --decisions decisions.csv --video overhead.mp4 -o reviewed.csv
(the video gives a changed time its frame and its error bar, half a frame's spread)
"""


def bounce_list(panels: Sequence[Panel]) -> list[str]:
    """A header and one line per panel, in review order (# is the [#/N] in each page's title).

    Examples
    --------
    >>> p = Panel(0, 2, 1, 3.5, 1.0, 2.0, 0.001, 0.002, 0.003, 0.75, "auto", True,
    ...           FloorView(1.0, 2.0))
    >>> print("\\n".join(bounce_list([p])))
       # throw bounce      t (s)    x (m)    y (m)  σt (ms) σx (mm) σy (mm) conf
       1     2      1     3.5000   1.0000   2.0000      1.0     2.0     3.0 0.75 flagged
    """
    out = ["   # throw bounce      t (s)    x (m)    y (m)  σt (ms) σx (mm) σy (mm) conf"]
    for i, p in enumerate(panels, start=1):
        out.append(f"{i:4d} {p.throw:5d} {p.bounce:6d} {p.t_s:10.4f} {p.x_m:8.4f} {p.y_m:8.4f} "
                   f"{1e3 * p.sigma_t_s:8.1f} {1e3 * p.sigma_x_m:7.1f} {1e3 * p.sigma_y_m:7.1f} "
                   f"{p.confidence:4.2f}" + (" flagged" if p.flagged else ""))
    return out


def write_sheet(path: str | os.PathLike, data: ReviewData) -> None:
    """Write the review sheet (PDF, one page per panel after an instruction page), atomically."""
    from matplotlib.backends.backend_pdf import PdfPages
    from matplotlib.figure import Figure

    from hitme.fileio import atomic_path

    with atomic_path(path) as tmp, PdfPages(tmp) as pdf:
        fig = Figure(figsize=(8.27, 11.69))
        fig.text(0.06, 0.94, SHEET_INSTRUCTIONS, va="top", family="monospace", fontsize=8.5)
        lines = [f"camera: {data.camera_method}; {len(data.panels)} bounce(s) to review, "
                 f"{sum(p.flagged for p in data.panels)} flagged"]
        lines += data.warnings
        fig.text(0.06, 0.66, "\n".join(lines), va="top", fontsize=8.5, wrap=True)
        rows = bounce_list(data.panels)
        per_page = 40
        fig.text(0.06, 0.58, "\n".join(rows[:per_page + 1]), va="top", family="monospace",
                 fontsize=7.5)
        pdf.savefig(fig)
        for start in range(per_page + 1, len(rows), 90):
            fig = Figure(figsize=(8.27, 11.69))
            fig.text(0.06, 0.96, "\n".join([rows[0], *rows[start:start + 90]]), va="top",
                     family="monospace", fontsize=7.5)
            pdf.savefig(fig)
        for i, p in enumerate(data.panels):
            fig = Figure(figsize=(8.27, 7.5))
            draw_panel(fig, p, None, i, len(data.panels))
            pdf.savefig(fig)


__all__ = [
    "HELP",
    "Panel",
    "ReviewData",
    "ReviewSession",
    "ball_centre_at",
    "bounce_list",
    "bounce_motion",
    "collect_panels",
    "draw_panel",
    "write_sheet",
]
