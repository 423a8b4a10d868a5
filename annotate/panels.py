"""The views a person reviews each bounce in, collected from one decode of the video.

:func:`collect_panels` decodes the video once and keeps, for every bounce to review, the
rectified views (:mod:`annotate.floorview`) of the frames around its time, one
:class:`Panel` per bounce. The camera is solved from the first frame's tags exactly as
``annotate bounces`` solves it. In every frame the panel holds where the automatic bounce puts
the ball *at that frame's time* (:mod:`annotate.contact_motion`): its image centre's ray
through the view plane and the exact outline of its image there, so that a ball seen off its
outline means a floor point off by the same vector (:meth:`Panel.floor_point_from_click`).
The window (:mod:`annotate.review_window`) and the sheet (:mod:`annotate.review_sheet`) draw
the same panels (:mod:`annotate.panel_drawing`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from annotate.contact_motion import BounceMotion, ball_centre_at, bounce_motion
from annotate.errors import RectificationError
from annotate.floorview import FloorView, grid_lines_in_view, view_bgr
from annotate.review import flagged
from hitme.ballistics import DEFAULT_BALL_DIAMETER_M, G_STANDARD
from hitme.camera import CameraModel
from hitme.gridfile import GridSpec

if TYPE_CHECKING:
    import pandas as pd

    from annotate.video import VideoInfo
    from hitme.video import Frame


@dataclass
class Panel:
    """One bounce to review: its row of the table and the views of the frames around it.

    Filled in by :func:`collect_panels` while the video is decoded (the per-frame lists).
    """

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
    motion: BounceMotion | None = None
    """The flights to the throw's neighbouring bounces (None: the throw's only bounce)."""
    frame_times_s: list[float] = field(default_factory=list)
    images: list[NDArray[np.uint8]] = field(default_factory=list)
    expected_xy: list[NDArray[np.float64]] = field(default_factory=list)
    """Per frame: where the automatic bounce puts the ball's image centre on the view plane."""
    outlines: list[NDArray[np.float64]] = field(default_factory=list)
    """Per frame: the exact outline of the ball's image there, on the view plane (n, 2)."""
    grid_lines: list[NDArray[np.float64]] = field(default_factory=list)

    @property
    def moving(self) -> bool:
        """The throw's neighbouring bounces give the ball's motion around this one."""
        return self.motion is not None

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


@dataclass(frozen=True)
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
    ball_diameter_m: float = DEFAULT_BALL_DIAMETER_M,
    frames_around: int = 2,
    half_m: float = 0.3, m_per_px: float = 0.002,
    tag_backend: str = "apriltag",
    g: float = G_STANDARD,
    progress: Callable | None = None,
) -> ReviewData:
    """Decode ``video`` once and build the panels of the rows ``order`` of ``table``.

    The camera comes from the first frame's tags exactly as ``annotate bounces`` solves it
    (PnP with ``camera_in``'s intrinsics, or calibration from the tags without). Decoding
    stops after the last frame any panel needs. (The served review feeds a
    :class:`PanelCollector` from its own one decode instead, :mod:`annotate.review_scan`.)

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
    ball_diameter_m : float
        Ball diameter D: the views are on the plane z = D/2.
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
    from annotate.video import read_frames

    collector = PanelCollector(video, table, order, spec, camera_in, ball_diameter_m,
                               frames_around, half_m, m_per_px, tag_backend, g)
    times: list[float] = []
    frames = read_frames(str(video))
    if progress is not None:
        frames = progress(frames, collector.info.frame_count_hint)
    for frame in frames:
        times.append(frame.t_s)
        if not collector.see(frame):
            break
    # read_frames raises on a video without a decodable frame, so the camera is solved here.
    return collector.result(times)


class PanelCollector:
    """The panels of :func:`collect_panels` built from frames handed over in decode order
    (:meth:`see`), so that one decode of the video can feed them and other work at once.

    The parameters are :func:`collect_panels`'; :attr:`camera` is solved from the first frame
    seen (:attr:`panels` then have their grid lines), :meth:`result` makes the panels'
    frames the nearest one and ``frames_around`` on each side.

    Raises
    ------
    VideoError, RectificationError
        (:meth:`see`) An unreadable video, or no usable tags on its first frame.
    """

    def __init__(self, video: str | os.PathLike, table: pd.DataFrame, order: Sequence[int],
                 spec: GridSpec, camera_in: CameraModel | None,
                 ball_diameter_m: float = DEFAULT_BALL_DIAMETER_M,
                 frames_around: int = 2, half_m: float = 0.3, m_per_px: float = 0.002,
                 tag_backend: str = "apriltag", g: float = G_STANDARD) -> None:
        from annotate.video import probe

        self.path = str(video)
        self.info = probe(self.path)
        if camera_in is not None:
            camera_in.check_image_size(self.info.width, self.info.height)
        self.spec = spec
        self.camera_in = camera_in
        self.tag_backend = tag_backend
        self.frames_around = frames_around
        self.radius_m = ball_diameter_m / 2
        # Trimmed to the nearest frame +- frames_around by result() (the real times).
        self.half_window = (frames_around + 1.0) * _nominal_interval_s(self.info)
        self.panels = _empty_panels(table, order, self.radius_m, half_m, m_per_px, g)
        self.t_end = max((p.t_s + self.half_window for p in self.panels), default=-np.inf)
        self.camera: CameraModel | None = None
        self.method = ""
        self.warnings: list[str] = []
        self.maps: list = []
        """Each panel's view's remap tables (:meth:`FloorView.maps`), once the camera is known."""

    def see(self, frame: Frame) -> bool:
        """Take the next frame (views of it for the panels near its time); whether any panel
        needs a later frame."""
        if self.camera is None:
            self.camera, self.method, solve_warnings = _solve_camera(
                frame.y, self.spec, self.camera_in, self.info, self.path, self.tag_backend)
            self.warnings.extend(solve_warnings)
            self.maps = [p.view.maps(self.camera) for p in self.panels]
            for p in self.panels:
                p.grid_lines = grid_lines_in_view(self.camera, p.view, self.spec.size_m,
                                                  self.spec.cells)
        for p, m in zip(self.panels, self.maps, strict=True):
            if abs(frame.t_s - p.t_s) <= self.half_window:
                p.frame_times_s.append(frame.t_s)
                p.images.append(view_bgr(frame.y, frame.cb, frame.cr, m))
        return frame.t_s <= self.t_end

    def result(self, frame_times_s: Sequence[float]) -> ReviewData:
        """The panels (each with its nearest frame and ``frames_around`` on each side) and
        the times of the frames seen."""
        if self.camera is None:
            raise RectificationError("no frame was decoded to solve the camera from", self.path)
        for p in self.panels:
            _keep_nearest(p, self.frames_around, self.camera, self.radius_m)
        return ReviewData(self.panels, self.camera, self.method,
                          np.asarray(frame_times_s, dtype=float),
                          self.warnings + _review_warnings(self.method, self.panels))


def _nominal_interval_s(info: VideoInfo) -> float:
    """The container's average frame interval (only to bound which frames to keep)."""
    fps = info.average_fps
    return 1.0 / fps if np.isfinite(fps) and fps > 0 else 1.0 / 30.0


def _review_warnings(method: str, panels: Sequence[Panel]) -> list[str]:
    out = []
    if method == "homography":
        out.append("the camera's focal length is not known (no --camera, straight-down "
                   "view): floor points placed in the review carry its uncertainty; pass "
                   "the camera that annotate bounces --save-camera wrote")
    for p in panels:
        if not p.frame_times_s:
            out.append(f"throw {p.throw} bounce {p.bounce}: no frame of the video near "
                       f"t = {p.t_s:.3f} s")
    return out


def _empty_panels(table: pd.DataFrame, order: Sequence[int], radius_m: float, half_m: float,
                  m_per_px: float, g: float) -> list[Panel]:
    """One panel per reviewed row, without frames yet; its view on the plane z = D/2."""
    flags = flagged(table)
    rows = table.reset_index(drop=True)
    panels = []
    for i in order:
        r = rows.iloc[i]
        corr = float(r.corr_xy) if "corr_xy" in rows and np.isfinite(r.corr_xy) else 0.0
        panels.append(Panel(
            int(i), int(r.throw), int(r.bounce), float(r.t_s), float(r.x_m), float(r.y_m),
            float(r.sigma_t_s), float(r.sigma_x_m), float(r.sigma_y_m), float(r.confidence),
            str(r.source), bool(flags[i]),
            FloorView(float(r.x_m), float(r.y_m), half_m, m_per_px, radius_m),
            corr_xy=corr, motion=bounce_motion(rows, int(i), radius_m, g),
        ))
    return panels


def _solve_camera(y: NDArray[np.uint8], spec: GridSpec, camera_in: CameraModel | None,
                  info: VideoInfo, path: str, tag_backend: str):
    """The camera from one frame's tags, as ``annotate bounces`` solves it:
    (camera, method, warnings)."""
    from annotate.corners import FRAME_QUAD_DECIMATE
    from annotate.rectification import rectify_tags
    from hitme.tags import detect_tags

    tags = detect_tags(y, spec.family, backend=tag_backend, quad_decimate=FRAME_QUAD_DECIMATE)
    if len(tags) == 0:
        raise RectificationError("no grid tag found on the first frame", path)
    _, rect = rectify_tags(tags, spec, camera_in, info.width, info.height, path,
                           leave_one_out=False)
    return rect.camera, rect.method, list(rect.warnings)


def _keep_nearest(panel: Panel, frames_around: int, camera: CameraModel, radius_m: float) -> None:
    """Keep the frame nearest the bounce and ``frames_around`` on each side, and where the
    bounce puts the ball in each."""
    if not panel.images:
        return
    k = panel.nearest
    lo, hi = max(k - frames_around, 0), k + frames_around + 1
    panel.frame_times_s, panel.images = panel.frame_times_s[lo:hi], panel.images[lo:hi]
    _place_expected(panel, camera, radius_m)


def _place_expected(panel: Panel, camera: CameraModel, radius_m: float) -> None:
    """Per frame: where the bounce puts the ball then, as the view plane shows it."""
    for t in panel.frame_times_s:
        xy, outline = expected_at(panel, camera, radius_m, t)
        panel.expected_xy.append(xy)
        panel.outlines.append(outline)


def expected_at(panel: Panel, camera: CameraModel, radius_m: float,
                t_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Where the automatic bounce of ``panel`` puts the ball at ``t_s``, as its view plane
    shows it: the centre's ray through the plane ``(2,)`` and the image outline ``(n, 2)``
    (any time, not only the panel's frames: the review page steps to any frame)."""
    contact = np.array([panel.x_m, panel.y_m, radius_m])
    centre = contact if panel.motion is None else ball_centre_at(panel.motion, t_s)
    return _seen_on_plane(camera, centre, radius_m, panel.view.z_m)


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


__all__ = ["Panel", "PanelCollector", "ReviewData", "collect_panels", "expected_at"]
