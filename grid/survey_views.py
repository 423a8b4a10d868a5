"""The tags seen in each view of ``grid survey``: frames of a video or still images."""

from __future__ import annotations

import math

import cv2

from grid.errors import GridError
from grid.survey import SurveyViews
from hitme.gridfile import GridSpec


def views_from_video(path: str, spec: GridSpec, every_s: float = 0.5,
                     max_views: int = 30) -> tuple[SurveyViews, int, int]:
    """The tags of one frame every ``every_s`` seconds (at most ``max_views``).

    Returns the views and the frames' width and height.

    Raises
    ------
    VideoError
        An unreadable video.
    """
    from hitme.tags import detect_tags
    from hitme.video import PixelFormat, read_frames

    grid_ids = spec.tag_corners_m()[0]
    views = SurveyViews([], [], [])
    size = (0, 0)
    next_t = -math.inf
    for frame in read_frames(path, PixelFormat.YUV420P):
        if frame.t_s < next_t:
            continue
        next_t = frame.t_s + every_s
        y = frame.y
        size = (y.shape[1], y.shape[0])
        det = detect_tags(y, spec.family, expected_ids=grid_ids)
        views.ids.append(det.ids)
        views.corners_px.append(det.corners_px)
        views.names.append(f"t = {frame.t_s:.2f} s")
        if len(views.ids) >= max_views:
            break
    if not views.ids:
        raise GridError("has no frame that could be decoded", path)
    return views, *size


def views_from_images(paths: list[str], spec: GridSpec) -> tuple[SurveyViews, int, int]:
    """The tags of each image (all of one size).

    Raises
    ------
    GridError
        An image that cannot be read, or images of different sizes.
    """
    from hitme.tags import detect_tags

    grid_ids = spec.tag_corners_m()[0]
    views = SurveyViews([], [], [])
    size = None
    for p in paths:
        gray = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        if gray is None:
            raise GridError("not a readable image", str(p))
        if size is not None and gray.shape != size:
            raise GridError(f"is {gray.shape[1]}x{gray.shape[0]} px, the first image "
                            f"{size[1]}x{size[0]}: every view must come from one camera", str(p))
        size = gray.shape
        det = detect_tags(gray, spec.family, expected_ids=grid_ids)
        views.ids.append(det.ids)
        views.corners_px.append(det.corners_px)
        views.names.append(str(p))
    return views, size[1], size[0]
