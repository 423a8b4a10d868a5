"""The overhead camera's calibration from footage of a board held at many angles.

The board is a ChArUco board (:mod:`hitme.charuco`) or the tag grid's own printed pages
(``grid.json``: every view's tags must lie on one flat sheet, as printed, e.g. one page
glued on a rigid board). A video is decoded once; every ``every``-th frame is searched, and
of the frames where the board is found at most ``max_views`` far apart in where the board
sits in the image and which way it faces are kept (:func:`select_views`), so that a
30-second video of a board waved in front of the camera gives a well-spread set of views
rather than hundreds of near-copies. The calibration itself is
:func:`hitme.calibration.calibrate_views`.
"""

# K for the camera matrix, as in hitme/camera.py.
# ruff: noqa: N806

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from hitme.calibration import Calibration, calibrate_views, select_spread_views
from hitme.charuco import CharucoBoard, detect_charuco
from hitme.errors import CalibrationError, InputError
from hitme.video import is_video_path

DEFAULT_MAX_VIEWS = 40

Finder = Callable[[NDArray[np.uint8]], tuple[NDArray[np.float64], NDArray[np.float64]] | None]
"""A board's finder: grey image -> (board points (N, 3) m, image points (N, 2) px) or None."""


@dataclass(frozen=True)
class FootageCalibration:
    """A calibration from footage, and which frames gave its views.

    Attributes
    ----------
    calibration : Calibration
        ``view_ids`` index :attr:`labels`.
    labels : tuple of str
        Each view given to the calibration: ``frame N`` of a video, or an image's path.
    searched : int
        Frames or images searched.
    found : int
        Of those, where the board was found.
    """

    calibration: Calibration
    labels: tuple[str, ...]
    searched: int
    found: int


def charuco_finder(board: CharucoBoard) -> Finder:
    """The finder of a ChArUco board's inner corners."""
    corners = board.corners_m()

    def find(gray):
        ids, px = detect_charuco(gray, board)
        return (corners[ids], px) if len(ids) else None
    return find


def grid_finder(grid_path: str | os.PathLike, min_tags: int = 2) -> Finder:
    """The finder of the tag grid's tags (their corners at their grid.json positions)."""
    from hitme.gridfile import load_grid
    from hitme.tags import detect_tags

    spec = load_grid(grid_path)
    ids, corners_m = spec.tag_corners_m()
    lookup = {int(i): c for i, c in zip(ids, corners_m, strict=True)}

    def find(gray):
        found = detect_tags(gray, spec.family, expected_ids=ids)
        if len(found) < min_tags:
            return None
        xy = np.concatenate([lookup[int(i)] for i in found.ids])
        return np.column_stack([xy, np.zeros(len(xy))]), found.corners_px.reshape(-1, 2)
    return find


def gray_frames(paths: Sequence[str | os.PathLike], every: int = 1
                ) -> Iterator[tuple[str, NDArray[np.uint8]]]:
    """``(label, grey image)`` of one video (every ``every``-th frame, decoded once) or of
    image files."""
    if len(paths) == 1 and is_video_path(paths[0]):
        from hitme.video import PixelFormat, read_frames

        for f in read_frames(paths[0], PixelFormat.YUV420P, step=every):
            yield f"frame {f.index}", np.ascontiguousarray(f.y)
        return
    for p in paths:
        if is_video_path(p):
            raise InputError("give one video, or images only", str(p))
        img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise InputError("not a readable image", str(p))
        yield str(p), img


def _view_feature(obj, img, size_wh) -> NDArray[np.float64]:
    """Where the board sits (its mean point over the image size) and which way it faces
    (its normal from a pose with a guessed camera: the direction barely depends on the
    guess), the space :func:`select_views` spreads the views in."""
    w, h = size_wh
    K = np.array([[max(w, h), 0, (w - 1) / 2], [0, max(w, h), (h - 1) / 2], [0, 0, 1.0]])
    ok, rvec, _ = cv2.solvePnP(obj.astype(np.float64), img.astype(np.float64), K, None,
                               flags=cv2.SOLVEPNP_IPPE)
    normal = cv2.Rodrigues(rvec)[0][:, 2] if ok else np.zeros(3)
    centre = img.mean(axis=0) / np.array([w, h])
    return np.concatenate([centre, normal[:2]])


def select_views(views: Sequence[tuple[NDArray, NDArray]], size_wh: tuple[int, int],
                 max_views: int) -> NDArray[np.int64]:
    """At most ``max_views`` of ``views`` spread over the image and over the board's tilts."""
    feats = np.array([_view_feature(o, i, size_wh) for o, i in views])
    return select_spread_views(feats, max_views)


def calibrate_footage(paths: Sequence[str | os.PathLike], find: Finder, model: str = "pinhole5",
                      every: int = 1, max_views: int = DEFAULT_MAX_VIEWS) -> FootageCalibration:
    """Calibrate the camera that filmed ``paths`` (one video or images) of a board.

    Raises
    ------
    CalibrationError, DegenerateViewsError
        Too few views with the board, all of them nearly parallel
        (:func:`hitme.calibration.calibrate_views`); images of different sizes.
    """
    views, labels, size, searched = [], [], None, 0
    for label, gray in gray_frames(paths, every):
        searched += 1
        shape = (gray.shape[1], gray.shape[0])
        if size is not None and shape != size:
            raise InputError(f"is {shape[0]}x{shape[1]}, the first image {size[0]}x{size[1]}: "
                             "one camera, one image size", label)
        size = shape
        hit = find(gray)
        if hit is not None:
            views.append(hit)
            labels.append(label)
    source = str(paths[0]) if len(paths) == 1 else f"{len(paths)} images"
    if len(views) < 3:
        raise CalibrationError(f"the board was found in {len(views)} of {searched} frames; "
                               "need at least 3, held at different angles", source)
    keep = select_views(views, size, max_views)
    cal = calibrate_views([views[i][0] for i in keep], [views[i][1] for i in keep], size,
                          model, source)
    return FootageCalibration(cal, tuple(labels[i] for i in keep), searched, len(views))
