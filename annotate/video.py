"""Decode the overhead video once, frame by frame, with the container's real timestamps.

Frame rate is never assumed: each frame's time is its presentation timestamp
(``frame.pts * time_base``, PyAV), so variable-frame-rate phone footage, dropped frames and
duplicated frames are timed correctly. :func:`timing_report` summarises what the clock did.

Frames are handed over as :class:`hitme.video.Frame` in YUV 4:2:0 planes, which is what H.264
decodes to: the luma plane for tag detection and the two half-resolution chroma planes for the
ball, with no colour conversion at all (the ball detector works in chroma, see
:mod:`annotate.ball`), where chroma sample (i, j) lies at luma (2i + 0.5, 2j + 0.5), or at
(2i, 2j + 0.5) for MPEG-2 / H.264 "left" siting (``annotate.ball.CHROMA_SITINGS``,
``--chroma-siting``). A video that cannot be read raises
:class:`hitme.errors.VideoError`.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING

from hitme.errors import VideoError
from hitme.video import PixelFormat, open_video
from hitme.video import read_frames as read_video_frames

if TYPE_CHECKING:
    from hitme.video import Frame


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
        Missing or unreadable file, no video stream, a still image, an odd frame size.
    """
    container = open_video(path)
    try:
        s = container.streams.video[0]
        fps = float(s.average_rate) if s.average_rate else float("nan")
        width, height = int(s.codec_context.width), int(s.codec_context.height)
        if width % 2 or height % 2:
            raise VideoError(f"frames are {width}x{height}: annotate reads 4:2:0 frames, whose "
                             "width and height must be even", str(path))
        return VideoInfo(
            str(path), width, height, fps,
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

    Returns
    -------
    iterator of hitme.video.Frame
        In :attr:`hitme.video.PixelFormat.YUV420P` (``frame.y``, ``frame.cb``, ``frame.cr``).

    Raises
    ------
    VideoError
        Unreadable file, no video stream, a frame without a timestamp, or a corrupt stream.
    """
    return read_video_frames(path, PixelFormat.YUV420P, threads=threads)
