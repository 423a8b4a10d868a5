"""Reading frames with their real timestamps (DESIGN.md, "Video I/O").

Frames come from PyAV and are handed over as OpenCV-ordered **BGR** ``uint8`` arrays of shape
``(H, W, 3)``; the timestamp of each frame is its presentation time ``pts * time_base`` in
seconds on the video's own clock, never ``index / fps`` (which is wrong for variable frame
rate footage). The paper lost time to the BGR/RGB confusion (§1.3): PyAV's default array format
is RGB, so the format is always named explicitly here.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hitme.video import decoded_frames
from track.errors import VideoError


@dataclass(frozen=True)
class Frame:
    """One decoded frame.

    Attributes
    ----------
    index : int
        0-based position in decode order.
    t_s : float
        Presentation timestamp, seconds.
    image_bgr : ndarray, shape (H, W, 3), uint8
    """

    index: int
    t_s: float
    image_bgr: NDArray[np.uint8]


def read_frames(
    path: str | os.PathLike, *, start: int = 0, stop: int | None = None, step: int = 1
) -> Iterator[Frame]:
    """Decode the frames ``start:stop:step`` of a video as BGR arrays with real timestamps.

    Raises
    ------
    VideoError
        When the file cannot be opened, has no video stream, or fails to decode.
    """
    if start < 0 or step < 1 or (stop is not None and stop < start):
        raise ValueError("need 0 <= start <= stop and step >= 1")
    for index, t_s, frame in decoded_frames(path, error=VideoError):
        if stop is not None and index >= stop:
            break
        if index < start or (index - start) % step:
            continue
        # Named explicitly: PyAV's default array format is RGB, OpenCV's is BGR (§1.3).
        yield Frame(index, t_s, frame.to_ndarray(format="bgr24"))


def decode_only(path: str | os.PathLike) -> int:
    """Decode every frame to a BGR array and discard it; return the count.

    The physical floor of any per-frame tool on this file (used by ``benchmarks/``); unlike
    :func:`hitme.video.decode_only` it includes the conversion to BGR the tracker needs.
    """
    return sum(1 for _ in read_frames(path))
