"""The review page's views and track: rectified views encoded, cached, and the ball's track.

A view is one frame resampled onto the plane of the ball's centre around one bounce
(:mod:`annotate.floorview`, the library's only implementation), encoded as JPEG with the
largest y on top (the page draws it with y up, as the window does). The frames come from
:class:`annotate.review_frames.FrameCache`; this module keeps what is made from them:

- :class:`ViewCache`: encoded views by (item, frame), least recently used dropped past a byte
  cap (a 300 x 300 view is ~40 kB);
- :class:`ViewMaps`: each item's remap tables, computed once (a few hundred kB each, capped);
- :func:`views_crop`: the part of a frame any view of the floor can see, what the frame cache
  stores;
- :class:`TrackBuilder`: the ball's detection in every frame of the review's one decode,
  mapped onto the plane of its centre at contact (the page's timeline).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np
from numpy.typing import NDArray

from annotate.floorview import FloorView, view_bgr
from annotate.review_frames import Crop, floor_crop

if TYPE_CHECKING:
    from annotate.ball import BallConfig
    from hitme.camera import CameraModel
    from hitme.video import Frame

JPEG_QUALITY = 92
"""High enough that a 2 mm/px view shows the ball's edge as it decoded."""


def encode_view(image_bgr: NDArray[np.uint8]) -> bytes:
    """A view (rows of increasing y) as JPEG bytes with the largest y on top."""
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(image_bgr[::-1]),
                           [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise ValueError("could not encode a view as JPEG")
    return buf.tobytes()


def render_view(frame: Frame, maps: tuple) -> bytes:
    """One frame as a view (``maps`` from :meth:`FloorView.maps`), encoded."""
    return encode_view(view_bgr(frame.y, frame.cb, frame.cr, maps))


def views_crop(camera: CameraModel, size_m: float, view: FloorView, width: int,
               height: int, samples: int = 41) -> Crop:
    """The image rectangle that a view like ``view`` (its half side, its plane) centred
    anywhere on the ``size_m`` grid square can sample: the square widened by the half side
    (and 5 cm), on the view's plane, projected through the full camera model."""
    pad = view.half_m * np.sqrt(2) + 0.05
    s = np.linspace(-pad, size_m + pad, samples)
    xx, yy = np.meshgrid(s, s)
    pts = np.column_stack([xx.ravel(), yy.ravel(), np.full(xx.size, view.z_m)])
    return floor_crop(camera.project(pts), width, height)


class ViewCache:
    """Encoded views by (item key, frame index), least recently used dropped past
    ``max_bytes``; thread-safe."""

    def __init__(self, max_bytes: int = 256 << 20) -> None:
        self.max_bytes = int(max_bytes)
        self.bytes = 0
        self._views: OrderedDict[tuple[str, int], bytes] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: str, index: int) -> bytes | None:
        with self._lock:
            out = self._views.get((key, index))
            if out is not None:
                self._views.move_to_end((key, index))
            return out

    def put(self, key: str, index: int, data: bytes) -> None:
        with self._lock:
            old = self._views.pop((key, index), None)
            self.bytes += len(data) - (len(old) if old is not None else 0)
            self._views[(key, index)] = data
            while self.bytes > self.max_bytes and len(self._views) > 1:
                _, dropped = self._views.popitem(last=False)
                self.bytes -= len(dropped)

    def __len__(self) -> int:
        with self._lock:
            return len(self._views)


class ViewMaps:
    """The remap tables of each item's view, computed once per item, the least recently
    used of more than ``max_items`` dropped (thread-safe)."""

    def __init__(self, camera: CameraModel, max_items: int = 64) -> None:
        self.camera = camera
        self.max_items = max_items
        self._maps: OrderedDict[str, tuple] = OrderedDict()
        self._lock = threading.Lock()

    def seed(self, key: str, view: FloorView, maps: tuple) -> None:
        """Keep ``view``'s tables ``maps``, computed elsewhere, for item ``key``."""
        with self._lock:
            self._maps[key] = (view, maps)
            while len(self._maps) > self.max_items:
                self._maps.popitem(last=False)

    def of(self, key: str, view: FloorView) -> tuple:
        with self._lock:
            if key in self._maps and self._maps[key][0] == view:
                self._maps.move_to_end(key)
                return self._maps[key][1]
        maps = view.maps(self.camera)
        self.seed(key, view, maps)
        return maps


@dataclass(frozen=True)
class Track:
    """The ball's detections through the video, on the plane z = D/2 (frame G, m)."""

    t_s: NDArray[np.float64]
    x_m: NDArray[np.float64]
    y_m: NDArray[np.float64]

    @classmethod
    def empty(cls) -> Track:
        return cls(np.zeros(0), np.zeros(0), np.zeros(0))


class TrackBuilder:
    """The ball detector run on every frame in order (:meth:`see`), then the track; ``ball``
    its settings (default: the detector's, a yellow ball and centred chroma)."""

    def __init__(self, camera: CameraModel, radius_m: float, ball: BallConfig | None = None) -> None:
        from annotate.ball import BallConfig, BallDetector

        self.camera = camera
        self.radius_m = radius_m
        self._det = BallDetector(ball if ball is not None else BallConfig())
        self._t: list[float] = []
        self._uv: list[tuple[float, float]] = []

    def see(self, frame: Frame) -> None:
        obs = self._det.detect(frame)
        if obs is not None:
            self._t.append(obs.t_s)
            self._uv.append((obs.u_px, obs.v_px))

    def track(self) -> Track:
        if not self._uv:
            return Track.empty()
        xy = self.camera.pixels_to_plane(np.asarray(self._uv, dtype=float), self.radius_m)
        return Track(np.asarray(self._t), xy[:, 0], xy[:, 1])


__all__ = ["JPEG_QUALITY", "Track", "TrackBuilder", "ViewCache", "ViewMaps", "encode_view",
           "render_view", "views_crop"]
