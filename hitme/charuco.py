"""The ChArUco calibration board: its specification, its points, and finding it in an image.

A ChArUco board is a chessboard whose white squares hold ArUco markers, so that every inner
corner is identified even when the board is partly out of the image or partly hidden. It is
named on the command line as ``charuco:COLSxROWS:SQUARE_M:MARKER_M[:DICT]``: squares across
and down, the side of a square and of a marker in metres, and the ArUco dictionary
(:data:`DICTIONARIES`, default ``5x5_100``). ``grid board`` prints one at true scale,
``annotate calibrate --board`` calibrates from it and ``simulate calibration`` films it.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import click
import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

DICTIONARIES = {
    "4x4_50": cv2.aruco.DICT_4X4_50, "4x4_100": cv2.aruco.DICT_4X4_100,
    "4x4_250": cv2.aruco.DICT_4X4_250, "5x5_100": cv2.aruco.DICT_5X5_100,
    "5x5_250": cv2.aruco.DICT_5X5_250, "6x6_250": cv2.aruco.DICT_6X6_250,
    "7x7_250": cv2.aruco.DICT_7X7_250,
}
DEFAULT_DICTIONARY = "5x5_100"
MIN_CORNERS = 8
"""A view with fewer identified corners is not used (too few to constrain its pose)."""


@dataclass(frozen=True)
class CharucoBoard:
    """A ChArUco board (OpenCV's layout, not the legacy one).

    Attributes
    ----------
    cols, rows : int
        Squares across and down.
    square_m, marker_m : float
        Side of a square and of a marker, metres (``marker_m < square_m``).
    dictionary : str
        A key of :data:`DICTIONARIES`.
    """

    cols: int
    rows: int
    square_m: float
    marker_m: float
    dictionary: str = DEFAULT_DICTIONARY

    def __post_init__(self) -> None:
        if self.cols < 3 or self.rows < 3:
            raise ValueError(f"a ChArUco board needs at least 3x3 squares, got "
                             f"{self.cols}x{self.rows}")
        if not 0 < self.marker_m < self.square_m:
            raise ValueError(f"the marker ({self.marker_m:g} m) must be smaller than the square "
                             f"({self.square_m:g} m) and positive")
        if self.square_m > 1.0:
            raise ValueError(f"a square of {self.square_m:g} m: sizes are in metres "
                             "(e.g. 0.04 for 40 mm)")
        if self.dictionary not in DICTIONARIES:
            raise ValueError(f"unknown ArUco dictionary {self.dictionary!r} (known: "
                             f"{', '.join(DICTIONARIES)})")
        capacity = int(self.dictionary.split("_")[1])
        if self.cols * self.rows // 2 > capacity:
            raise ValueError(f"a {self.cols}x{self.rows} board needs "
                             f"{self.cols * self.rows // 2} markers; {self.dictionary} has "
                             f"{capacity}")

    @property
    def text(self) -> str:
        return (f"charuco:{self.cols}x{self.rows}:{self.square_m:g}:{self.marker_m:g}:"
                f"{self.dictionary}")

    @property
    def size_m(self) -> tuple[float, float]:
        return self.cols * self.square_m, self.rows * self.square_m

    @cached_property
    def cv_board(self) -> cv2.aruco.CharucoBoard:
        d = cv2.aruco.getPredefinedDictionary(DICTIONARIES[self.dictionary])
        return cv2.aruco.CharucoBoard((self.cols, self.rows), self.square_m, self.marker_m, d)

    def corners_m(self) -> NDArray[np.float64]:
        """Every inner corner on the board's plane (x right, y down from the top-left square's
        outer corner, z = 0), metres, in OpenCV's corner-id order."""
        return np.asarray(self.cv_board.getChessboardCorners(), np.float64).reshape(-1, 3)

    def image(self, px_per_square: int) -> NDArray[np.uint8]:
        """The board as a grey image, ``px_per_square`` pixels a square, no margin."""
        size = (self.cols * px_per_square, self.rows * px_per_square)
        return self.cv_board.generateImage(size, marginSize=0, borderBits=1)


def parse_board(text: str) -> CharucoBoard:
    """``charuco:COLSxROWS:SQUARE_M:MARKER_M[:DICT]`` as a board.

    Raises
    ------
    ValueError
        Not of that form, or an impossible board (one line saying why).

    Examples
    --------
    >>> parse_board("charuco:7x5:0.04:0.03").text
    'charuco:7x5:0.04:0.03:5x5_100'
    """
    parts = str(text).strip().split(":")
    if parts[0].lower() != "charuco" or len(parts) not in (4, 5):
        raise ValueError(f"{text!r} is not charuco:COLSxROWS:SQUARE_M:MARKER_M[:DICT], e.g. "
                         "charuco:7x5:0.04:0.03")
    try:
        cols, rows = (int(v) for v in parts[1].lower().split("x"))
        square, marker = float(parts[2]), float(parts[3])
    except ValueError:
        raise ValueError(f"{text!r}: COLSxROWS must be integers and the sizes numbers "
                         "(metres)") from None
    return CharucoBoard(cols, rows, square, marker, *(parts[4:] or [DEFAULT_DICTIONARY]))


def detect_charuco(gray: ArrayLike, board: CharucoBoard) -> tuple[NDArray[np.int64],
                                                                  NDArray[np.float64]]:
    """The board's inner corners identified in a grey image (sub-pixel).

    Returns
    -------
    ids : ndarray of int, shape (N,)
        Corner ids (rows of :meth:`CharucoBoard.corners_m`); empty when fewer than
        :data:`MIN_CORNERS` were found.
    corners_px : ndarray, shape (N, 2)
    """
    g = np.ascontiguousarray(np.asarray(gray, np.uint8))
    detector = cv2.aruco.CharucoDetector(board.cv_board)
    corners, ids, _, _ = detector.detectBoard(g)
    if ids is None or len(ids) < MIN_CORNERS:
        return np.zeros(0, np.int64), np.zeros((0, 2))
    return ids.ravel().astype(np.int64), corners.reshape(-1, 2).astype(np.float64)


class BoardParam(click.ParamType):
    """A click option's value ``charuco:COLSxROWS:SQUARE_M:MARKER_M[:DICT]``."""

    name = "board"

    def convert(self, value, param, ctx):
        if isinstance(value, CharucoBoard):
            return value
        try:
            return parse_board(str(value))
        except ValueError as exc:
            self.fail(str(exc), param, ctx)
