"""Reading video with its real timestamps (DESIGN.md, "Video I/O").

Every stage that reads footage goes through :func:`decoded_frames`: PyAV decodes each frame once
and its time is its presentation timestamp ``pts * time_base`` on the video's own clock, never
``index / fps`` (container frame rates are averages, wrong for variable-frame-rate phone
footage). Stages convert the decoded frame to the array layout they need (``track``: BGR for
OpenCV, ``annotate``: the YUV planes as decoded). :func:`timing_report` says what the clock did.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import av
import numpy as np
from numpy.typing import NDArray

from hitme.errors import HitmeError, VideoError


def open_video(path: str | os.PathLike, error: type[HitmeError] = VideoError):
    """Open ``path`` with PyAV and check it has a video stream.

    Parameters
    ----------
    path : path-like
    error : type
        The exception to raise (a stage passes its own ``VideoError``).

    Returns
    -------
    av.container.InputContainer
        The caller closes it.
    """
    p = Path(path)
    if not p.is_file():
        raise error("no such video file", str(p))
    try:
        container = av.open(str(p))
    except (av.error.FFmpegError, OSError, UnicodeDecodeError, ValueError) as exc:
        raise error(f"cannot open as a video ({type(exc).__name__})", str(p)) from None
    if not container.streams.video:
        container.close()
        raise error("has no video stream", str(p))
    return container


def decoded_frames(
    path: str | os.PathLike, *, error: type[HitmeError] = VideoError, threads: bool = True
) -> Iterator[tuple[int, float, av.VideoFrame]]:
    """Decode every frame of ``path`` once, yielding ``(index, t_s, frame)``.

    ``t_s`` is the presentation time in seconds (``pts``, or ``dts`` where a container gives
    no ``pts``); ``index`` counts frames in decode order from 0.

    Raises
    ------
    error
        Unreadable file, no video stream, a frame without a timestamp, a corrupt stream, or no
        decodable frame at all.
    """
    container = open_video(path, error)
    try:
        stream = container.streams.video[0]
        if threads:
            stream.thread_type = "AUTO"
        tb = stream.time_base
        index = 0
        try:
            for frame in container.decode(stream):
                pts = frame.pts if frame.pts is not None else frame.dts
                if pts is None or tb is None:
                    raise error(f"frame {index} has no timestamp", str(path))
                yield index, float(pts * tb), frame
                index += 1
        except av.error.FFmpegError as exc:
            raise error(f"corrupt video stream at frame {index} ({exc})", str(path)) from None
        if index == 0:
            raise error("has no decodable frame", str(path))
    finally:
        container.close()


def decode_only(path: str | os.PathLike, threads: bool = True) -> int:
    """Decode every frame to a numpy array in its own pixel format and discard it.

    The physical floor of any per-frame tool on this file; the benchmarks time it beside the
    tools. Returns the number of frames.
    """
    n = 0
    for _, _, frame in decoded_frames(path, threads=threads):
        frame.to_ndarray()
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
