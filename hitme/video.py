"""Reading video with its real timestamps (docs/formats.md, "Conventions": clocks).

Every stage that reads footage goes through :func:`decoded_frames`: PyAV decodes each frame once
and its time is its presentation timestamp ``pts * time_base`` on the video's own clock, never
``index / fps`` (container frame rates are averages, wrong for variable-frame-rate phone
footage). Each stage asks for the array layout it needs (``track``: BGR for OpenCV,
``annotate``: the YUV planes as decoded) and :func:`read_frames` hands over one :class:`Frame`
per frame in that :class:`PixelFormat`; :func:`read_frame_times` reads the clock alone and
:func:`decode_only` is the benchmarks' floor. :func:`timing_report` says what the clock did.
Every problem reading a video is a :class:`hitme.errors.VideoError`.
"""

from __future__ import annotations

import enum
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
from numpy.typing import NDArray

from hitme.errors import VideoError

STILL_IMAGE_FORMATS = frozenset({"image2", "apng", "gif", "webp"})

VIDEO_SUFFIXES = frozenset({".mp4", ".mov", ".avi", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg"})
"""File names a command that takes "a video or images" reads as a video."""


def is_video_path(path: str | os.PathLike) -> bool:
    """Whether ``path`` names a video by its suffix (:data:`VIDEO_SUFFIXES`), not an image."""
    return Path(path).suffix.lower() in VIDEO_SUFFIXES
"""FFmpeg demuxers of pictures (besides every ``*_pipe`` one: png_pipe, jpeg_pipe ...)."""

TIME_BASE = Fraction(1, 90000)
"""The time base every video hitme writes uses (MPEG's 90 kHz clock): exact pts for any rate."""


def open_video(path: str | os.PathLike):
    """Open ``path`` with PyAV and check it has a video stream.

    Returns
    -------
    av.container.InputContainer
        The caller closes it.

    Raises
    ------
    VideoError
        Missing or unreadable file, no video stream, a still image (a PNG renamed .mp4).
    """
    p = Path(path)
    if not p.is_file():
        raise VideoError("no such video file", str(p))
    try:
        container = av.open(str(p))
    except (av.error.FFmpegError, OSError, UnicodeDecodeError, ValueError) as exc:
        raise VideoError(f"cannot open as a video ({type(exc).__name__})", str(p)) from None
    if not container.streams.video:
        container.close()
        raise VideoError("has no video stream", str(p))
    if container.format.name in STILL_IMAGE_FORMATS or container.format.name.endswith("_pipe"):
        # FFmpeg opens a picture as a one-frame "video"; no stage can use it, and a picture of
        # odd size fails deep in the 4:2:0 conversion: say what the file is instead.
        codec = container.streams.video[0].codec_context.name
        container.close()
        raise VideoError(f"is a still image ({codec}), not a video", str(p))
    return container


def frame_size(path: str | os.PathLike) -> tuple[int, int]:
    """``(width, height)`` of the video's frames from its header, nothing decoded.

    Raises
    ------
    VideoError
        As :func:`open_video`.
    """
    container = open_video(path)
    try:
        cc = container.streams.video[0].codec_context
        return int(cc.width), int(cc.height)
    finally:
        container.close()


def decoded_frames(
    path: str | os.PathLike, *, threads: bool = True
) -> Iterator[tuple[int, float, av.VideoFrame]]:
    """Decode every frame of ``path`` once, yielding ``(index, t_s, frame)``.

    ``t_s`` is the presentation time in seconds (``pts``, or ``dts`` where a container gives
    no ``pts``); ``index`` counts frames in decode order from 0.

    Raises
    ------
    VideoError
        Unreadable file, no video stream, a frame without a timestamp, a corrupt stream, or no
        decodable frame at all.
    """
    container = open_video(path)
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
                    raise VideoError(f"frame {index} has no timestamp", str(path))
                yield index, float(pts * tb), frame
                index += 1
        except av.error.FFmpegError as exc:
            raise VideoError(f"corrupt video stream at frame {index} ({exc})", str(path)) from None
        if index == 0:
            raise VideoError("has no decodable frame", str(path))
    finally:
        container.close()


class PixelFormat(enum.Enum):
    """The array layout a stage wants its frames in."""

    YUV420P = "yuv420p"
    """The planes as H.264 decodes them, no colour conversion (``annotate``: tags in the luma,
    the ball in the chroma)."""
    BGR24 = "bgr24"
    """OpenCV's channel order (``track``). Named explicitly: PyAV's default is RGB (§1.3)."""


@dataclass(frozen=True)
class Frame:
    """One decoded frame, in one :class:`PixelFormat`.

    Attributes
    ----------
    index : int
        Decode order, from 0.
    t_s : float
        Presentation time, seconds, on the video's own clock.
    pixels : ndarray of uint8
        ``YUV420P``: the planar array PyAV decodes to, shape ``(3H/2, W)`` (luma rows, then
        the two quarter-size chroma planes); ``BGR24``: shape ``(H, W, 3)``.
    pixel_format : PixelFormat

    Examples
    --------
    >>> planes = np.zeros((6, 4), np.uint8)  # a 4x4 frame
    >>> f = Frame(0, 0.0, planes, PixelFormat.YUV420P)
    >>> f.y.shape, f.cb.shape, f.cr.shape
    ((4, 4), (2, 2), (2, 2))
    >>> g = Frame.from_planes(1, 0.033, f.y + 1, f.cb + 2, f.cr + 3)
    >>> int(g.y[0, 0]), int(g.cb[0, 0]), int(g.cr[1, 1])
    (1, 2, 3)
    >>> f.image_bgr
    Traceback (most recent call last):
    ...
    ValueError: frame 0 is yuv420p, not bgr24
    """

    index: int
    t_s: float
    pixels: NDArray[np.uint8]
    pixel_format: PixelFormat

    @classmethod
    def from_planes(cls, index: int, t_s: float, y: NDArray[np.uint8], cb: NDArray[np.uint8],
                    cr: NDArray[np.uint8]) -> Frame:
        """A ``YUV420P`` frame from its three planes (a copy: for synthetic frames and tests).

        Raises
        ------
        ValueError
            Planes whose shapes are not ``(H, W)``, ``(H/2, W/2)``, ``(H/2, W/2)`` with H, W even.
        """
        h, w = np.shape(y)[:2] if np.ndim(y) == 2 else (-1, -1)
        if h % 2 or w % 2 or np.shape(cb) != (h // 2, w // 2) or np.shape(cr) != np.shape(cb):
            raise ValueError(f"need planes (H, W), (H/2, W/2), (H/2, W/2) with H, W even; got "
                             f"{np.shape(y)}, {np.shape(cb)}, {np.shape(cr)}")
        pixels = np.concatenate([np.asarray(y, np.uint8).ravel(), np.asarray(cb, np.uint8).ravel(),
                                 np.asarray(cr, np.uint8).ravel()]).reshape(h * 3 // 2, w)
        return cls(index, t_s, pixels, PixelFormat.YUV420P)

    def _need(self, fmt: PixelFormat) -> None:
        if self.pixel_format is not fmt:
            raise ValueError(f"frame {self.index} is {self.pixel_format.value}, not {fmt.value}")

    @property
    def height(self) -> int:
        """Image height, px."""
        if self.pixel_format is PixelFormat.YUV420P:
            return self.pixels.shape[0] * 2 // 3
        return self.pixels.shape[0]

    @property
    def y(self) -> NDArray[np.uint8]:
        """Luma, shape (H, W) (a view). Pixel (i, j) centre at column i, row j (OpenCV)."""
        self._need(PixelFormat.YUV420P)
        return self.pixels[: self.height]

    @property
    def cb(self) -> NDArray[np.uint8]:
        """Blue-difference chroma, shape (H/2, W/2) (a view), one sample per 2x2 luma block."""
        self._need(PixelFormat.YUV420P)
        h, w = self.height, self.pixels.shape[1]
        return self.pixels[h : h + h // 4].reshape(h // 2, w // 2)

    @property
    def cr(self) -> NDArray[np.uint8]:
        """Red-difference chroma, shape (H/2, W/2) (a view)."""
        self._need(PixelFormat.YUV420P)
        h, w = self.height, self.pixels.shape[1]
        return self.pixels[h + h // 4 : h + h // 2].reshape(h // 2, w // 2)

    @property
    def image_bgr(self) -> NDArray[np.uint8]:
        """The picture in OpenCV's channel order, shape (H, W, 3)."""
        self._need(PixelFormat.BGR24)
        return self.pixels


def read_frames(
    path: str | os.PathLike,
    pixel_format: PixelFormat,
    *,
    threads: bool = True,
    start: int = 0,
    stop: int | None = None,
    step: int = 1,
) -> Iterator[Frame]:
    """Decode the frames ``start:stop:step`` of ``path`` once, in decode order, as
    :class:`Frame` in ``pixel_format``, each with its real timestamp.

    Every frame is decoded (a video cannot skip frames cheaply); only the selected ones are
    converted to arrays.

    Parameters
    ----------
    path : path-like
    pixel_format : PixelFormat
    threads : bool
        Let FFmpeg decode with frame threads (the setting the benchmarks use).
    start, stop, step : int
        Which frames to hand over (``0 <= start <= stop``, ``step >= 1``).

    Raises
    ------
    VideoError
        Unreadable file, no video stream, a frame without a timestamp, or a corrupt stream.
    ValueError
        A bad ``start:stop:step``.
    """
    if start < 0 or step < 1 or (stop is not None and stop < start):
        raise ValueError("need 0 <= start <= stop and step >= 1")
    for index, t_s, frame in decoded_frames(path, threads=threads):
        if stop is not None and index >= stop:
            break
        if index < start or (index - start) % step:
            continue
        yield Frame(index, t_s, _to_array(frame, pixel_format), pixel_format)


def _to_array(frame: av.VideoFrame, pixel_format: PixelFormat) -> NDArray[np.uint8]:
    if pixel_format is PixelFormat.BGR24:
        return frame.to_ndarray(format="bgr24")
    if frame.format.name != "yuv420p":
        frame = frame.reformat(format="yuv420p")
    return frame.to_ndarray()


def read_frame_times(path: str | os.PathLike) -> NDArray[np.float64]:
    """The presentation time of every frame of ``path``, s, in decode order (no frame is
    converted to an array: a video's clock only).

    Raises
    ------
    VideoError
        Unreadable file, no video stream, a frame without a timestamp, or a corrupt stream.
    """
    return np.array([t for _, t, _ in decoded_frames(path)])


def decode_only(path: str | os.PathLike, pixel_format: PixelFormat = PixelFormat.YUV420P,
                threads: bool = True) -> int:
    """Decode every frame to a numpy array in ``pixel_format`` and discard it.

    The physical floor of any per-frame tool on this file; the benchmarks time it beside the
    tools (``annotate``'s with the planes as decoded, ``track``'s with the conversion to
    BGR the tracker needs). Returns the number of frames.
    """
    return sum(1 for _ in read_frames(path, pixel_format, threads=threads))


class VideoWriter:
    """Write BGR frames with explicit pts to an MP4 (H.264), optionally with mono audio.

    Use as a context manager; :meth:`write` takes a ``(H, W, 3)`` uint8 BGR frame and its pts.
    """

    def __init__(self, path: str | os.PathLike, width: int, height: int, fps: float, crf: int,
                 preset: str = "veryfast", audio: NDArray[np.float32] | None = None,
                 sample_rate: int = 48000) -> None:
        self._container = av.open(str(path), mode="w", format="mp4",
                                  options={"video_track_timescale": "90000"})
        codec = "libx264" if "libx264" in av.codecs_available else "mpeg4"
        stream = self._container.add_stream(codec, rate=Fraction(fps).limit_denominator(1001))
        stream.width, stream.height = width, height
        stream.pix_fmt = "yuv420p"
        stream.time_base = TIME_BASE
        stream.codec_context.time_base = TIME_BASE
        if codec == "libx264":
            stream.options = {"crf": str(crf), "preset": preset, "bf": "0"}
        else:  # an FFmpeg build without libx264: MPEG-4 part 2 at a matching quality
            stream.options = {"qscale": str(max(1, min(31, crf // 8)))}
        self._stream = stream
        self._audio = audio
        self._rate = sample_rate
        self._astream = None
        if audio is not None:
            self._astream = self._container.add_stream("aac", rate=sample_rate)
            self._astream.layout = "mono"

    def write(self, frame_bgr: NDArray[np.uint8], pts: int) -> None:
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(frame_bgr), format="bgr24")
        frame.pts = int(pts)
        frame.time_base = TIME_BASE
        for packet in self._stream.encode(frame):
            self._container.mux(packet)

    def _write_audio(self) -> None:
        samples = np.asarray(self._audio, dtype=np.float32)
        chunk = 1024
        for start in range(0, len(samples), chunk):
            block = samples[start:start + chunk]
            if len(block) < chunk:
                block = np.pad(block, (0, chunk - len(block)))
            frame = av.AudioFrame.from_ndarray(block.reshape(1, -1), format="fltp",
                                               layout="mono")
            frame.sample_rate = self._rate
            frame.pts = start
            frame.time_base = Fraction(1, self._rate)
            for packet in self._astream.encode(frame):
                self._container.mux(packet)
        for packet in self._astream.encode(None):
            self._container.mux(packet)

    def close(self) -> None:
        for packet in self._stream.encode(None):
            self._container.mux(packet)
        if self._astream is not None:
            self._write_audio()
        self._container.close()

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self._container.close()


def write_video(path: str | os.PathLike, frames_bgr: Sequence[NDArray[np.uint8]],
                t_s: Sequence[float], *, crf: int = 10, preset: str = "ultrafast") -> None:
    """Write BGR frames ``(H, W, 3)`` as H.264 with their exact timestamps ``t_s`` (seconds).

    A convenience over :class:`VideoWriter` for tests and small synthetic clips.
    """
    frames = list(frames_bgr)
    t = np.asarray(t_s, dtype=np.float64)
    if len(frames) == 0 or len(frames) != len(t):
        raise ValueError(f"need one timestamp per frame, got {len(frames)} frames and {len(t)} times")
    h, w = frames[0].shape[:2]
    fps = 1.0 / float(np.median(np.diff(t))) if len(t) > 1 else 30.0
    with VideoWriter(path, w, h, fps, crf, preset=preset) as out:
        for img, ts in zip(frames, t, strict=True):
            out.write(img, round(ts / TIME_BASE))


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
