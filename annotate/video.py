"""Decode the overhead video once, frame by frame, with the container's real timestamps.

Frame rate is never assumed: each frame's time is its presentation timestamp
(``frame.pts * time_base``, PyAV), so variable-frame-rate phone footage, dropped frames and
duplicated frames are timed correctly. :func:`timing_report` summarises what the clock did.

Frames are handed over as YUV 4:2:0 planes, which is what H.264 decodes to: the luma plane
for tag detection and the two half-resolution chroma planes for the ball, with no colour
conversion at all (the ball detector works in chroma, see :mod:`annotate.ball`).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from annotate.errors import VideoError
from hitme.video import decoded_frames, open_video


@dataclass(frozen=True)
class Frame:
    """One decoded frame.

    Attributes
    ----------
    index : int
        Decode order, from 0.
    t_s : float
        Presentation time, seconds, on the video's own clock.
    y : ndarray, shape (H, W), uint8
        Luma. Pixel (i, j) centre at column i, row j (OpenCV convention).
    cb, cr : ndarray, shape (H/2, W/2), uint8
        Chroma, one sample per 2x2 luma block; chroma sample (i, j) is centred at luma
        pixel (2i + 0.5, 2j + 0.5) (MPEG-2/H.264 "left" siting is ignored: 0.5 px).
    """

    index: int
    t_s: float
    y: NDArray[np.uint8]
    cb: NDArray[np.uint8]
    cr: NDArray[np.uint8]


@dataclass(frozen=True)
class VideoInfo:
    """What the container says about the video stream (averages: never used for timing)."""

    path: str
    width: int
    height: int
    average_fps: float
    frame_count_hint: int
    codec: str
    has_audio: bool


def probe(path: str | os.PathLike) -> VideoInfo:
    """Read the container header of ``path``.

    Raises
    ------
    VideoError
        Missing or unreadable file, no video stream.
    """
    container = open_video(path, VideoError)
    try:
        s = container.streams.video[0]
        fps = float(s.average_rate) if s.average_rate else float("nan")
        return VideoInfo(
            str(path), int(s.codec_context.width), int(s.codec_context.height), fps,
            int(s.frames or 0), str(s.codec_context.name), bool(container.streams.audio),
        )
    finally:
        container.close()


def read_frames(path: str | os.PathLike, threads: bool = True) -> Iterator[Frame]:
    """Decode every frame of ``path`` once, in presentation order, as YUV 4:2:0 planes.

    Parameters
    ----------
    path : path-like
        The video.
    threads : bool
        Let FFmpeg decode with frame threads (same setting as the decode-only benchmark).

    Yields
    ------
    Frame

    Raises
    ------
    VideoError
        Unreadable file, no video stream, a frame without a timestamp, or a corrupt stream.
    """
    for index, t_s, frame in decoded_frames(path, error=VideoError, threads=threads):
        if frame.format.name != "yuv420p":
            frame = frame.reformat(format="yuv420p")
        planes = frame.to_ndarray()
        h, w = frame.height, frame.width
        y = planes[:h]
        cb = planes[h : h + h // 4].reshape(h // 2, w // 2)
        cr = planes[h + h // 4 : h + h // 2].reshape(h // 2, w // 2)
        yield Frame(index, t_s, y, cb, cr)
