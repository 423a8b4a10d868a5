"""Frame times and the H.264 writer.

Frame times. Camera frames are nominally ``k / fps`` on the camera's own clock; with
``jitter_s`` each is moved by a Gaussian draw (clipped to a quarter of the interval, so the
order never changes) and with ``drop_probability`` some are never delivered. Every time is
quantised to the container's time base (1/90000 s) before anything is rendered, so the pts in
the video, the times in ``frames_<camera>.csv`` and the truth all agree exactly.

Writer. PyAV (FFmpeg's bindings) encodes H.264 with libx264, yuv420p, with each frame's own pts
— a variable frame rate the way a phone records it — and can mux an AAC audio track.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from fractions import Fraction

import av
import numpy as np
from numpy.typing import NDArray

from simulate.config import CameraConfig

TIME_BASE = Fraction(1, 90000)


@dataclass(frozen=True)
class FrameTimes:
    """The frames a camera delivers.

    Attributes
    ----------
    pts : ndarray of int64, shape (N,)
        Presentation timestamps in :data:`TIME_BASE` units, strictly increasing.
    nominal_index : ndarray of int64, shape (N,)
        Index ``k`` of each delivered frame in the nominal ``k / fps`` sequence.
    clock_offset_s : float
        The camera clock reads ``t_true + clock_offset_s``.
    """

    pts: NDArray[np.int64]
    nominal_index: NDArray[np.int64]
    clock_offset_s: float

    @property
    def t_camera_s(self) -> NDArray[np.float64]:
        return self.pts * float(TIME_BASE)

    @property
    def t_true_s(self) -> NDArray[np.float64]:
        return self.t_camera_s - self.clock_offset_s


def frame_times(cam: CameraConfig, duration_s: float, rng: np.random.Generator) -> FrameTimes:
    """The delivered frames of ``duration_s`` of truth-clock time (see the module docstring).

    Examples
    --------
    >>> ft = frame_times(CameraConfig(fps=30.0), 0.1, np.random.default_rng(0))
    >>> ft.pts.tolist()
    [0, 3000, 6000, 9000]
    """
    dt = 1.0 / cam.fps
    n = int(np.floor((duration_s + cam.clock_offset_s) / dt + 1e-9)) + 1
    k = np.arange(n)
    t = k * dt
    if cam.jitter_s > 0:
        t = t + np.clip(rng.normal(0.0, cam.jitter_s, n), -0.25 * dt, 0.25 * dt)
        t[0] = 0.0
    keep = np.ones(n, dtype=bool)
    if cam.drop_probability > 0:
        keep = rng.random(n) >= cam.drop_probability
        keep[0] = True
    pts = np.rint(t / float(TIME_BASE)).astype(np.int64)
    # The jitter is clipped to a quarter frame, so the quantised times still increase.
    return FrameTimes(pts[keep], k[keep], cam.clock_offset_s)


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


def read_pts(path: str | os.PathLike) -> NDArray[np.float64]:
    """Decoded frame timestamps of the first video stream, seconds (for tests and checks)."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        return np.array([float(f.pts * f.time_base) for f in container.decode(stream)])
