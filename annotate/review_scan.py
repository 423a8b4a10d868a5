"""The served review's one decode of the video: panels, frame clock, frame store and track.

``annotate review --serve`` reads the overhead video once, in order, through
:func:`hitme.video.read_frames`, before the server starts (:func:`scan_video`), and hands
every frame, as it is decoded, to

- the panels (:class:`annotate.panels.PanelCollector`: the camera from the first frame's
  tags, the views of the frames around each bounce),
- the frame clock (every frame's presentation time, the one :mod:`hitme.video` reads),
- the frame store (:class:`annotate.review_frames.FramePacker`, on a worker thread, in order),
- the ball's detection track (:class:`annotate.review_views.TrackBuilder`, on another worker
  thread, in order: the detector's background model is sequential).

The decoder's own threads, the packer and the detector run side by side (zlib and most of
numpy release the GIL), with at most :data:`IN_FLIGHT` frames waiting for each. Once it is
done, every view the page asks for is made from the store; the on-demand decoder of
:mod:`annotate.review_frames` is left for frames past the store's caps and for views off the
stored rectangle (an added bounce off the grid).
"""

from __future__ import annotations

import os
import time
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from annotate.review_frames import Crop, FramePacker, FrameStore
from annotate.review_views import Track, TrackBuilder, views_crop
from hitme.ballistics import DEFAULT_BALL_DIAMETER_M

if TYPE_CHECKING:
    import pandas as pd

    from annotate.ball import BallConfig
    from annotate.panels import PanelCollector, ReviewData
    from hitme.camera import CameraModel
    from hitme.gridfile import GridSpec
    from hitme.video import Frame

IN_FLIGHT = 4
"""Frames decoded ahead of the packer and of the detector (a 1080p frame is 3 MB)."""


@dataclass(frozen=True)
class Scan:
    """What the one decode produced.

    Attributes
    ----------
    data : ReviewData
        The panels in review order and the camera (:func:`annotate.panels.collect_panels`'s).
    frame_times_s : ndarray, shape (n,)
        Every frame's presentation time.
    crop : Crop
        The rectangle of each frame the store holds.
    store : FrameStore
        Every frame's :class:`annotate.review_frames.FramePacker` blob (the caller closes it).
    track : Track
        The ball's detections, on the plane z = D/2.
    maps : tuple
        Each panel's view's remap tables (as ``data.panels``).
    seconds : float
        How long the decode took.
    """

    data: ReviewData
    frame_times_s: NDArray[np.float64]
    crop: Crop
    store: FrameStore
    track: Track
    maps: tuple
    seconds: float


def scan_video(video: str | os.PathLike, table: pd.DataFrame, order: Sequence[int],
               spec: GridSpec, camera_in: CameraModel | None,
               ball_diameter_m: float = DEFAULT_BALL_DIAMETER_M,
               store: FrameStore | None = None, progress: Callable | None = None,
               ball: BallConfig | None = None) -> Scan:
    """Decode ``video`` once and build everything a served review needs (module notes).

    Parameters
    ----------
    video : path-like
    table, order, spec, camera_in, ball_diameter_m
        As :func:`annotate.panels.collect_panels`.
    store : FrameStore, optional
        Where the frames go (default: 512 MB in memory, 16 GB on disk); closed on an error.
    progress : callable, optional
        ``progress(frames, total)`` wraps the decode (a progress bar).
    ball : BallConfig, optional
        The ball detector's settings for the track (the ball's colour, the chroma's siting);
        default: the detector's defaults.

    Raises
    ------
    VideoError, RectificationError
        An unreadable video, or no usable tags on its first frame.
    """
    from annotate.panels import PanelCollector
    from hitme.video import PixelFormat, read_frames

    t0 = time.perf_counter()
    store = store if store is not None else FrameStore()
    collector = PanelCollector(video, table, order, spec, camera_in, ball_diameter_m)
    times: list[float] = []
    packer: FramePacker | None = None
    builder: TrackBuilder | None = None
    try:
        with ThreadPoolExecutor(1, "scan-pack") as pack, \
                ThreadPoolExecutor(1, "scan-track") as track:
            pending: deque = deque()
            frames = read_frames(video, PixelFormat.YUV420P)
            if progress is not None:
                frames = progress(frames, collector.info.frame_count_hint)
            for frame in frames:
                times.append(frame.t_s)
                collector.see(frame)
                if packer is None:
                    packer = FramePacker(_crop(collector, spec))
                    builder = TrackBuilder(collector.camera, ball_diameter_m / 2, ball)
                pending.append(pack.submit(_put, store, packer, frame))
                pending.append(track.submit(builder.see, frame))
                while len(pending) > 2 * IN_FLIGHT or (pending and pending[0].done()):
                    pending.popleft().result()
            for f in pending:
                f.result()
        data = collector.result(times)
    except BaseException:
        store.close()
        raise
    return Scan(data, np.asarray(times, dtype=float), packer.crop, store, builder.track(),
                tuple(collector.maps), time.perf_counter() - t0)


def _put(store: FrameStore, packer: FramePacker, frame: Frame) -> None:
    store.put(frame.index, packer.pack(frame))


def _crop(collector: PanelCollector, spec: GridSpec) -> Crop:
    """The part of each frame the store keeps: what a view of the floor can see."""
    info = collector.info
    if not collector.panels:
        return Crop.whole(info.width, info.height)
    return views_crop(collector.camera, spec.size_m, collector.panels[0].view, info.width,
                      info.height)


__all__ = ["IN_FLIGHT", "Scan", "scan_video"]
