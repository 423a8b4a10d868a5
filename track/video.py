"""Reading frames with their real timestamps (docs/formats.md, "Conventions": clocks).

Frames come from PyAV as :class:`hitme.video.Frame` in OpenCV-ordered **BGR** (``frame.image_bgr``,
``uint8``, shape ``(H, W, 3)``); the timestamp of each frame is its presentation time
``pts * time_base`` in seconds on the video's own clock, never ``index / fps`` (which is wrong
for variable frame rate footage). The paper lost time to the BGR/RGB confusion (§1.3): PyAV's
default array format is RGB, so the format is always named explicitly
(:attr:`hitme.video.PixelFormat.BGR24`). A video that cannot be read raises
:class:`hitme.errors.VideoError`.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from typing import TYPE_CHECKING

from hitme.video import PixelFormat
from hitme.video import read_frames as read_video_frames

if TYPE_CHECKING:
    from hitme.video import Frame


def read_frames(
    path: str | os.PathLike, *, start: int = 0, stop: int | None = None, step: int = 1
) -> Iterator[Frame]:
    """Decode the frames ``start:stop:step`` of a video as BGR arrays with real timestamps.

    Raises
    ------
    VideoError
        When the file cannot be opened, has no video stream, or fails to decode.
    ValueError
        A bad ``start:stop:step``.
    """
    return read_video_frames(path, PixelFormat.BGR24, start=start, stop=stop, step=step)
