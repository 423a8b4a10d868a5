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
from pathlib import Path

import av
import numpy as np
from numpy.typing import NDArray

from annotate.errors import VideoError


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


def _open(path: str | os.PathLike):
    p = Path(path)
    if not p.is_file():
        raise VideoError("no such video file", str(p))
    try:
        container = av.open(str(p))
    except (av.error.FFmpegError, OSError, UnicodeDecodeError) as exc:
        raise VideoError(f"cannot open as a video ({type(exc).__name__})", str(p)) from None
    if not container.streams.video:
        container.close()
        raise VideoError("has no video stream", str(p))
    return container


def probe(path: str | os.PathLike) -> VideoInfo:
    """Read the container header of ``path``.

    Raises
    ------
    VideoError
        Missing or unreadable file, no video stream.
    """
    container = _open(path)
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
    """Decode every frame of ``path`` once, in presentation order.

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
    container = _open(path)
    try:
        stream = container.streams.video[0]
        if threads:
            stream.thread_type = "AUTO"
        tb = stream.time_base
        index = 0
        try:
            for frame in container.decode(stream):
                pts = frame.pts if frame.pts is not None else frame.dts
                if pts is None:
                    raise VideoError(f"frame {index} has no timestamp", str(path))
                if frame.format.name != "yuv420p":
                    frame = frame.reformat(format="yuv420p")
                planes = frame.to_ndarray()
                h, w = frame.height, frame.width
                y = planes[:h]
                cb = planes[h : h + h // 4].reshape(h // 2, w // 2)
                cr = planes[h + h // 4 : h + h // 2].reshape(h // 2, w // 2)
                yield Frame(index, float(pts * tb), y, cb, cr)
                index += 1
        except av.error.FFmpegError as exc:
            raise VideoError(f"corrupt video stream at frame {index} ({exc})", str(path)) from None
    finally:
        container.close()


def decode_only(path: str | os.PathLike, threads: bool = True) -> int:
    """Decode every frame to numpy and do nothing else: the benchmark's floor. Returns the count."""
    n = 0
    for _ in read_frames(path, threads=threads):
        n += 1
    return n


@dataclass(frozen=True)
class TimingReport:
    """How the video's clock behaved.

    Attributes
    ----------
    n_frames : int
    duration_s : float
        Last minus first timestamp.
    nominal_dt_s : float
        Median frame interval.
    variable_frame_rate : bool
        Intervals (other than drops) spread by more than ``vfr_tolerance`` of the median.
    dropped : list of (int, int)
        ``(frame index after the gap, frames missing)`` where an interval exceeds 1.5 nominal.
    duplicated : list of int
        Frames whose timestamp does not advance, or whose picture repeats the previous one.
    """

    n_frames: int
    duration_s: float
    nominal_dt_s: float
    variable_frame_rate: bool
    dropped: list[tuple[int, int]]
    duplicated: list[int]

    def as_dict(self) -> dict:
        return {
            "frames": self.n_frames,
            "duration_s": self.duration_s,
            "nominal_fps": 1.0 / self.nominal_dt_s if self.nominal_dt_s > 0 else None,
            "variable_frame_rate": self.variable_frame_rate,
            "dropped": [{"frame": i, "missing": m} for i, m in self.dropped],
            "duplicated": self.duplicated,
        }


def timing_report(
    t_s: NDArray[np.float64], same_picture: NDArray[np.bool_] | None = None,
    vfr_tolerance: float = 0.05,
) -> TimingReport:
    """Summarise the timestamps ``t_s`` (N,) of a decoded video.

    Parameters
    ----------
    t_s : ndarray, shape (N,)
        Presentation times in decode order.
    same_picture : ndarray of bool, shape (N,), optional
        True where a frame's picture repeats the previous frame's.
    vfr_tolerance : float
        Relative spread of the intervals (10th to 90th percentile) that counts as VFR.

    Examples
    --------
    >>> t = np.array([0, 1, 2, 4, 5, 5, 6]) / 30
    >>> r = timing_report(t)
    >>> r.dropped, r.duplicated, round(1 / r.nominal_dt_s)
    ([(3, 1)], [5], 30)
    """
    t = np.asarray(t_s, dtype=np.float64)
    n = len(t)
    if n < 2:
        return TimingReport(n, 0.0, float("nan"), False, [], [])
    dt = np.diff(t)
    forward = dt > 1e-9
    nominal = float(np.median(dt[forward])) if forward.any() else float("nan")
    duplicated = [int(i) + 1 for i in np.flatnonzero(~forward)]
    if same_picture is not None:
        duplicated = sorted(set(duplicated) | {int(i) for i in np.flatnonzero(same_picture)})
    gaps = dt > 1.5 * nominal
    dropped = [(int(i) + 1, int(round(dt[i] / nominal)) - 1) for i in np.flatnonzero(gaps)]
    regular = dt[forward & ~gaps]
    vfr = False
    if len(regular) >= 3:
        lo, hi = np.percentile(regular, [10, 90])
        vfr = bool((hi - lo) / nominal > vfr_tolerance)
    return TimingReport(n, float(t[-1] - t[0]), nominal, vfr, dropped, duplicated)
