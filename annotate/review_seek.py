"""The review page's on-demand decoder: any frame of the video, from the keyframe before it.

Frames the frame store (:mod:`annotate.review_frames`) cannot answer — past its caps, or a
whole frame for a view off the stored rectangle — are decoded on demand. Reaching a frame far
from a decoder on long-GOP H.264 decodes every frame from the keyframe before it, so
:func:`keyframe_indices` reads where the keyframes are from the packets (nothing decoded) and
:class:`SeekingDecoder` decodes on when a frame is a little ahead of it and otherwise seeks to
the keyframe at or before the frame.
"""

from __future__ import annotations

import os
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from hitme.errors import VideoError
from hitme.video import Frame, PixelFormat, open_video


def _index_of(times: NDArray[np.float64], t_s: float) -> int | None:
    """The index of a decoded frame's time in ``times`` (None: not one of them)."""
    k = int(np.clip(np.searchsorted(times, t_s), 0, len(times) - 1))
    for j in (k - 1, k):
        if 0 <= j < len(times) and abs(times[j] - t_s) < 1e-6:
            return j
    return None



def keyframe_indices(path: str | os.PathLike, times: NDArray[np.float64]) -> NDArray[np.int64]:
    """The frame indices of the keyframes of ``path``, from its packets (nothing decoded).

    Raises
    ------
    VideoError
    """
    import av

    container = open_video(path)
    try:
        stream = container.streams.video[0]
        tb, out = stream.time_base, []
        for packet in container.demux(stream):
            ts = packet.pts if packet.pts is not None else packet.dts
            if packet.is_keyframe and ts is not None:
                k = _index_of(times, float(ts * tb))
                if k is not None:
                    out.append(k)
    except av.error.FFmpegError as exc:
        raise VideoError(f"cannot read the video's packets ({exc})", str(path)) from None
    finally:
        container.close()
    return np.unique(np.asarray(out + [0], dtype=np.int64))


class SeekingDecoder:
    """One open decoder that reaches any frame: it decodes on to a frame at most
    ``max_forward`` ahead of its position and otherwise seeks to the keyframe at or before
    the frame (``keyframes``: :func:`keyframe_indices`); of the frames decoded on the way, the
    last ``keep_before`` are made into arrays. Not thread-safe (the cache locks it).
    """

    def __init__(self, path: str | os.PathLike, times: NDArray[np.float64],
                 keyframes: NDArray[np.int64], max_forward: int = 60,
                 keep_before: int = 32) -> None:
        self.path = str(path)
        self.keep_before = keep_before
        self.times = times
        self.keyframes = keyframes
        self.max_forward = max_forward
        self.pos = -1  # the last frame decoded (-1: none since the seek)
        self.decoded = 0
        self._container = None
        self._frames = None
        self._tb = None

    def frame_at(self, index: int, on_way: Callable[[Frame], None]) -> Frame:
        """Frame ``index``; ``on_way`` sees every frame decoded to reach it (it included).

        Raises
        ------
        VideoError
        """
        if self._frames is not None and self.pos < index <= self.pos + self.max_forward:
            got = self._decode_to(index, on_way)
            if got is not None:
                return got
        j = int(np.searchsorted(self.keyframes, index, side="right")) - 1
        # Normally the keyframe's own; if a seek lands after the frame, earlier ones.
        for kf in (int(self.keyframes[j]), int(self.keyframes[max(j - 1, 0)]), 0):
            self._open_at(kf)
            got = self._decode_to(index, on_way)
            if got is not None:
                return got
        raise VideoError(f"frame {index} could not be decoded", self.path)

    def next_frame(self) -> Frame | None:
        """The frame after the position (None: no open decoder, or the end of the video)."""
        if self._frames is None:
            return None
        f = self._next()
        return f if isinstance(f, Frame) else None

    def _open_at(self, keyframe: int) -> None:
        self.close()
        container = open_video(self.path)
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        self._tb = stream.time_base
        if keyframe > 0:
            container.seek(int(round(self.times[keyframe] / self._tb)), stream=stream,
                           backward=True)
        self._container = container
        self._frames = container.decode(stream)

    def _decode_to(self, index: int, on_way: Callable[[Frame], None]) -> Frame | None:
        """Decode on to ``index`` (None: the decoder starts or ended past it); only the last
        :attr:`keep_before` frames before it are made into arrays and handed to ``on_way``."""
        while True:
            start = self.pos
            f = self._next(convert_from=index - self.keep_before)
            if f is None or (start < 0 and self.pos > index):
                return None
            if isinstance(f, Frame):
                on_way(f)
            if self.pos >= index:
                return f if self.pos == index else None

    def _next(self, convert_from: int = 0) -> Frame | bool | None:
        """The next frame as a :class:`Frame` (True instead if it is before
        ``convert_from``: decoded, not converted); None at the end of the video."""
        import av

        from hitme.video import _to_array

        try:
            for raw in self._frames:
                ts = raw.pts if raw.pts is not None else raw.dts
                k = None if ts is None else _index_of(self.times, float(ts * self._tb))
                if k is None:
                    continue
                self.pos = k
                self.decoded += 1
                if k < convert_from:
                    return True
                return Frame(k, float(self.times[k]), _to_array(raw, PixelFormat.YUV420P),
                             PixelFormat.YUV420P)
        except av.error.FFmpegError as exc:
            self.close()
            raise VideoError(f"cannot decode near frame {self.pos + 1} ({exc})",
                             self.path) from None
        self.close()  # the end of the video
        return None

    def close(self) -> None:
        if self._container is not None:
            self._container.close()
        self._container, self._frames, self.pos = None, None, -1


__all__ = ["SeekingDecoder", "keyframe_indices"]
