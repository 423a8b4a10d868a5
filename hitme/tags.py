"""AprilTag images and detection: the project's one tag module.

Corner order and pixel convention (docs/formats.md)
---------------------------------------------
Every function here returns tag corners in the order top-left, top-right, bottom-right,
bottom-left of the tag as it appears upright in the official AprilTag image set, in OpenCV's
pixel convention (the centre of pixel ``(i, j)`` — column i, row j — is at ``(i, j)``; the outer
edge of the image runs from -0.5 to ``W - 0.5``).

- The AprilTag C library (pupil-apriltags) reports ``p0`` = bottom-left, then counter-clockwise
  as seen on screen, with coordinates shifted by +0.5 px (apriltag issue #121). The mapping is
  :func:`apriltag_to_design`: reverse the order, subtract 0.5.
- cv2.aruco's AprilTag dictionaries report the corners of the marker as
  ``generateImageMarker`` draws it, and that drawing is rotated with respect to the official
  image in a way that changed between OpenCV 4 and 5 (opencv PR #28823). Both the rotation of
  the drawing and the corner order of the aruco detector are measured once per process on a
  generated tag (:func:`official_quarter_turns`, :func:`aruco_corner_order`), never assumed.
  With OpenCV 5.1.0 the drawing needs two quarter turns for every family; the data bits then
  equal the AprilTag C library's own drawing (``apriltag_to_image``, checked in the tests).
- By default both back ends' corners are then replaced by edge-line fits
  (:func:`hitme.tag_refinement.refine_corners`), which are about 0.02 px accurate on blurred
  perspective tags.

Detector lifetime
-----------------
Two live pupil-apriltags detectors in one process corrupt the heap (pupil-labs/apriltags
PR #65), so the module keeps exactly one, created on first use and replaced (the old one freed
first) only when the family or the detector parameters change.

pupil-apriltags 1.0.4 also frees a detector's tag families *before* the C detector, whose
destructor then reads the freed families' decode tables (a use-after-free that aborts the
process with tag16h5). :func:`_release_detector` detaches the families from the C detector
first, and runs for the last detector at interpreter exit too.

References
----------
.. [1] E. Olson, "AprilTag: A robust and flexible visual fiducial system", *IEEE ICRA*, 2011.
.. [2] J. Wang and E. Olson, "AprilTag 2: Efficient and robust fiducial detection",
   *IEEE/RSJ IROS*, 2016.
.. [3] M. Krogius, A. Haggenmiller and E. Olson, "Flexible layouts for fiducial tags",
   *IEEE/RSJ IROS*, 2019 (AprilTag 3, the library pupil-apriltags binds).
"""

from __future__ import annotations

import atexit
import threading
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from hitme.gridfile import FAMILIES, get_family
from hitme.tag_refinement import refine_corners

BACKENDS = ("apriltag", "aruco")

DEFAULT_MIN_DECISION_MARGIN = 20.0
"""Detections of the apriltag back end with a smaller decision margin are dropped."""

DEFAULT_MIN_BORDER_PX = 2.0
"""Detections with a corner closer than this to the image's edge are dropped.

Independently of it, a detection whose white quiet zone (one bit wide) would not fit in the
image is dropped too: a tag touching the image's edge is fitted badly (with its border 1 px
from the edge the C library reports a corner 3.9 px from the edge, 5 px from the truth)."""

APRILTAG_PIXEL_OFFSET = 0.5
"""How far (px, in x and y) the AprilTag C library's corners sit from OpenCV's convention."""

_ARUCO_DICTIONARIES = {
    "tag36h11": cv2.aruco.DICT_APRILTAG_36h11,
    "tag25h9": cv2.aruco.DICT_APRILTAG_25h9,
    "tag16h5": cv2.aruco.DICT_APRILTAG_16h5,
}

# Measured lazily, once per process: quarter turns (np.rot90) from OpenCV's drawing to the
# official image, and the aruco detector's corner order in grid.json indices (docs/formats.md), per family.
_QUARTER_TURNS: dict[str, int] = {}
_ARUCO_ORDER: dict[str, NDArray[np.int64]] = {}

# The one pupil-apriltags detector of this process, and the parameters it was built with.
_DETECTOR = None
_DETECTOR_KEY: tuple | None = None
_DETECTOR_LOCK = threading.Lock()


@dataclass(frozen=True)
class TagDetections:
    """Tags found in one image.

    Attributes
    ----------
    ids : ndarray, shape (N,)
    corners_px : ndarray, shape (N, 4, 2)
        Corners TL, TR, BR, BL of the black border (the grid.json order), OpenCV pixel convention.
    decision_margin : ndarray, shape (N,)
        AprilTag's decision margin; NaN for the aruco back end, which has none.
    hamming : ndarray, shape (N,)
        Bits corrected; 0 for every detection that passes the default filter.
    """

    ids: NDArray[np.int64]
    corners_px: NDArray[np.float64]
    decision_margin: NDArray[np.float64]
    hamming: NDArray[np.int64]

    def __len__(self) -> int:
        return len(self.ids)

    @classmethod
    def empty(cls) -> TagDetections:
        return cls(
            np.zeros(0, np.int64), np.zeros((0, 4, 2)), np.zeros(0), np.zeros(0, np.int64)
        )

    def select(self, keep: NDArray[np.bool_]) -> TagDetections:
        """A new set with only the detections where ``keep`` is true."""
        return TagDetections(
            self.ids[keep], self.corners_px[keep], self.decision_margin[keep], self.hamming[keep]
        )


def apriltag_to_design(corners_c: ArrayLike) -> NDArray[np.float64]:
    """Map AprilTag C-library corners (p0 bottom-left, counter-clockwise on screen, +0.5 px) to
    grid.json order (docs/formats.md) (TL, TR, BR, BL) in OpenCV's pixel convention.

    Parameters
    ----------
    corners_c : array_like, shape (..., 4, 2)

    Examples
    --------
    >>> apriltag_to_design([[0.5, 10.5], [10.5, 10.5], [10.5, 0.5], [0.5, 0.5]]).tolist()
    [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]]
    """
    c = np.asarray(corners_c, dtype=np.float64)
    if c.shape[-2:] != (4, 2):
        raise ValueError(f"corners must have shape (..., 4, 2), got {c.shape}")
    return c[..., ::-1, :] - APRILTAG_PIXEL_OFFSET


def _aruco_dictionary(family: str):
    get_family(family)
    return cv2.aruco.getPredefinedDictionary(_ARUCO_DICTIONARIES[family])


def _check_id(family: str, tag_id: int) -> None:
    codes = get_family(family).codes
    if not 0 <= int(tag_id) < codes:
        raise ValueError(f"tag id {tag_id} is outside {family}'s ids 0..{codes - 1}")


def _opencv_bits(family: str, tag_id: int) -> NDArray[np.bool_]:
    """The marker as ``generateImageMarker`` draws it, one pixel per bit, True = black."""
    fam = get_family(family)
    img = cv2.aruco.generateImageMarker(
        _aruco_dictionary(family), int(tag_id), fam.border_bits, borderBits=1
    )
    return img < 128


def _pad(bits_black: NDArray[np.bool_], px_per_bit: int, quiet_bits: int) -> NDArray[np.uint8]:
    img = np.where(bits_black, 0, 255).astype(np.uint8)
    img = np.pad(img, quiet_bits, constant_values=255)
    return np.kron(img, np.ones((px_per_bit, px_per_bit), np.uint8))


def official_quarter_turns(family: str) -> int:
    """Quarter turns ``k`` such that ``np.rot90(opencv_drawing, k)`` is the official tag image.

    Measured on first use in this process by detecting OpenCV's drawing of tag 0 with the
    AprilTag C library, whose ``p0`` is the official image's bottom-left corner.

    Raises
    ------
    RuntimeError
        When no rotation puts ``p0`` at the bottom-left (the installed libraries disagree on
        the family's codes, e.g. a mirrored drawing).
    """
    get_family(family)
    if family not in _QUARTER_TURNS:
        drawn = _pad(_opencv_bits(family, 0), 12, 2)
        found = []
        for k in range(4):
            img = np.ascontiguousarray(np.rot90(drawn, k))
            detections = _detect_apriltag_raw(img, family, 1.0, 0.0, False, 0.25)
            mid = (img.shape[1] - 1) / 2.0, (img.shape[0] - 1) / 2.0
            for tag_id, corners, _, _ in detections:
                p0 = corners[0]
                if tag_id == 0 and p0[0] < mid[0] and p0[1] > mid[1]:
                    found.append(k)
        if len(found) != 1:
            raise RuntimeError(
                f"cannot tell how OpenCV {cv2.__version__} draws {family}: the AprilTag "
                f"library put p0 at the bottom-left for quarter turns {found}"
            )
        _QUARTER_TURNS[family] = found[0]
    return _QUARTER_TURNS[family]


def tag_bits(family: str, tag_id: int) -> NDArray[np.bool_]:
    """The tag's cells in the official orientation, True = black, black border included.

    Returns
    -------
    ndarray of bool, shape (B, B)
        ``B`` is the family's border width in bits (8 for tag36h11); row 0 is the top.

    Examples
    --------
    >>> bits = tag_bits("tag36h11", 0)
    >>> bits.shape, bool(bits[0].all() and bits[:, 0].all())
    ((8, 8), True)
    """
    _check_id(family, tag_id)
    return np.rot90(_opencv_bits(family, tag_id), official_quarter_turns(family)).copy()


def tag_image(
    family: str, tag_id: int, border_px_per_bit: int = 1, quiet_bits: int = 0
) -> NDArray[np.uint8]:
    """The tag as an image in the official AprilTag orientation.

    Parameters
    ----------
    family : str
        ``"tag36h11"``, ``"tag25h9"`` or ``"tag16h5"``.
    tag_id : int
    border_px_per_bit : int
        Pixels per bit cell (the black border is one cell wide).
    quiet_bits : int
        Width of the white margin added around the black border, in bits.

    Returns
    -------
    ndarray of uint8, shape (S, S)
        0 black, 255 white, ``S = (B + 2 * quiet_bits) * border_px_per_bit``. The black
        border's outer corners are at ``q - 0.5`` and ``q + B * border_px_per_bit - 0.5``
        (OpenCV pixel convention) with ``q = quiet_bits * border_px_per_bit``.

    Examples
    --------
    >>> tag_image("tag36h11", 0, border_px_per_bit=10, quiet_bits=1).shape
    (100, 100)
    """
    if int(border_px_per_bit) < 1 or int(quiet_bits) < 0:
        raise ValueError("border_px_per_bit must be >= 1 and quiet_bits >= 0")
    return _pad(tag_bits(family, tag_id), int(border_px_per_bit), int(quiet_bits))


def aruco_corner_order(family: str) -> NDArray[np.int64]:
    """Indices ``order`` such that ``aruco_corners[order]`` is in the grid.json order (docs/formats.md).

    Measured on first use in this process by detecting :func:`tag_image` (official
    orientation, so its corners are known exactly) with cv2.aruco.
    """
    get_family(family)
    if family not in _ARUCO_ORDER:
        px, quiet = 12, 2
        img = tag_image(family, 0, px, quiet)
        q = quiet * px - 0.5
        e = q + get_family(family).border_bits * px
        truth = np.array([[q, q], [e, q], [e, e], [q, e]])
        raw = _detect_aruco_raw(img, family)
        if len(raw) != 1:
            raise RuntimeError(f"cv2.aruco does not find its own {family} tag 0")
        corners = raw[0][1]
        # order[d] = the aruco corner nearest grid.json corner d
        dist = np.linalg.norm(truth[:, None, :] - corners[None, :, :], axis=2)
        order = dist.argmin(axis=1)
        if sorted(order.tolist()) != [0, 1, 2, 3] or dist.min(axis=1).max() > 2.0:
            raise RuntimeError(f"cv2.aruco's {family} corners do not match the drawn tag")
        _ARUCO_ORDER[family] = order
    return _ARUCO_ORDER[family]


def _release_detector() -> None:
    """Free the process's detector safely (families detached first, see the module notes)."""
    global _DETECTOR, _DETECTOR_KEY
    detector, _DETECTOR, _DETECTOR_KEY = _DETECTOR, None, None
    if detector is not None and detector.tag_detector_ptr is not None:
        detector.libc.apriltag_detector_clear_families.restype = None
        detector.libc.apriltag_detector_clear_families(detector.tag_detector_ptr)
    del detector


def _apriltag_detector(family: str, key: tuple):
    """The process's one pupil-apriltags detector, rebuilt only when ``key`` changes."""
    global _DETECTOR, _DETECTOR_KEY
    if _DETECTOR is None or _DETECTOR_KEY != key:
        from pupil_apriltags import Detector

        _release_detector()  # free the old C detector before making a new one
        atexit.unregister(_release_detector)
        atexit.register(_release_detector)  # once, and only when a detector exists
        quad_decimate, quad_sigma, refine_edges, decode_sharpening = key[1:]
        _DETECTOR = Detector(
            families=family,
            nthreads=1,
            quad_decimate=quad_decimate,
            quad_sigma=quad_sigma,
            refine_edges=int(refine_edges),
            decode_sharpening=decode_sharpening,
        )
        _DETECTOR_KEY = key
    return _DETECTOR


def _detect_apriltag_raw(
    gray: NDArray[np.uint8],
    family: str,
    quad_decimate: float,
    quad_sigma: float,
    refine_edges: bool,
    decode_sharpening: float,
) -> list[tuple[int, NDArray[np.float64], float, int]]:
    """pupil-apriltags detections in the C library's own order and pixel convention."""
    key = (family, float(quad_decimate), float(quad_sigma), bool(refine_edges),
           float(decode_sharpening))
    with _DETECTOR_LOCK:
        detector = _apriltag_detector(family, key)
        found = detector.detect(np.ascontiguousarray(gray))
        return [
            (int(d.tag_id), np.asarray(d.corners, np.float64), float(d.decision_margin),
             int(d.hamming))
            for d in found
        ]


def _detect_aruco_raw(
    gray: NDArray[np.uint8], family: str
) -> list[tuple[int, NDArray[np.float64]]]:
    """cv2.aruco detections, exact codes only, corners in aruco's own order."""
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.errorCorrectionRate = 0.0  # accept exact codes only: hamming 0
    params.minDistanceToBorder = 0  # the border filter is ours
    detector = cv2.aruco.ArucoDetector(_aruco_dictionary(family), params)
    corners, ids, _ = detector.detectMarkers(gray)
    if ids is None:
        return []
    return [
        (int(i), np.asarray(c, np.float64).reshape(4, 2))
        for i, c in zip(ids.ravel(), corners, strict=True)
    ]


CORNER_REFINES = ("lines", "none")


def _check_detect_options(img: NDArray, family: str, backend: str, corner_refine: str) -> None:
    """Reject a non-uint8 or non-2-D image and unknown family, back end or corner refinement."""
    if img.ndim != 2 or img.dtype != np.uint8:
        raise ValueError(f"gray must be a uint8 array of shape (H, W), got {img.dtype} {img.shape}")
    get_family(family)
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r} (known: {', '.join(BACKENDS)})")
    if corner_refine not in CORNER_REFINES:
        raise ValueError(
            f"unknown corner_refine {corner_refine!r} (known: {', '.join(CORNER_REFINES)})"
        )


def _apriltag_detections(
    img: NDArray[np.uint8],
    family: str,
    quad_decimate: float,
    quad_sigma: float,
    refine_edges: bool,
    decode_sharpening: float,
) -> TagDetections:
    """Every pupil-apriltags detection, corners in the grid.json order (unfiltered)."""
    raw = _detect_apriltag_raw(
        img, family, quad_decimate, quad_sigma, refine_edges, decode_sharpening
    )
    if not raw:
        return TagDetections.empty()
    return TagDetections(
        np.array([r[0] for r in raw], np.int64),
        apriltag_to_design(np.array([r[1] for r in raw])),
        np.array([r[2] for r in raw], np.float64),
        np.array([r[3] for r in raw], np.int64),
    )


def _aruco_detections(img: NDArray[np.uint8], family: str) -> TagDetections:
    """Every cv2.aruco detection, corners in the grid.json order; no decision margin (NaN)."""
    raw = _detect_aruco_raw(img, family)
    if not raw:
        return TagDetections.empty()
    order = aruco_corner_order(family)
    return TagDetections(
        np.array([r[0] for r in raw], np.int64),
        np.array([r[1][order] for r in raw]),
        np.full(len(raw), np.nan),
        np.zeros(len(raw), np.int64),
    )


def _well_decoded(
    found: TagDetections,
    max_hamming: int,
    min_decision_margin: float,
    expected_ids: ArrayLike | None,
) -> NDArray[np.bool_]:
    """Detections with few corrected bits, enough decision margin and an expected id."""
    keep = found.hamming <= max_hamming
    keep &= ~(found.decision_margin < min_decision_margin)  # NaN (aruco) passes
    if expected_ids is not None:
        keep &= np.isin(found.ids, np.asarray(expected_ids, dtype=np.int64))
    return keep


def _inside_image(
    corners_px: NDArray[np.float64], shape: tuple[int, int], family: str, min_border_px: float
) -> NDArray[np.bool_]:
    """Tags ``(N, 4, 2)`` whose corners keep ``min_border_px`` and one bit from the image's edge.

    The bit is the white quiet zone, which must be in the image for a good fit (see
    :data:`DEFAULT_MIN_BORDER_PX`).
    """
    h, w = shape
    c = corners_px
    side = np.linalg.norm(np.roll(c, -1, axis=1) - c, axis=2).mean(axis=1)
    margin = np.maximum(min_border_px, side / get_family(family).border_bits)[:, None]
    return (
        (c[..., 0] >= margin - 0.5)
        & (c[..., 0] <= w - 0.5 - margin)
        & (c[..., 1] >= margin - 0.5)
        & (c[..., 1] <= h - 0.5 - margin)
    ).all(axis=1)


def detect_tags(
    gray: ArrayLike, family: str = "tag36h11", expected_ids: ArrayLike | None = None,
    backend: str = "apriltag", *, min_decision_margin: float = DEFAULT_MIN_DECISION_MARGIN,
    max_hamming: int = 0, min_border_px: float = DEFAULT_MIN_BORDER_PX,
    quad_decimate: float = 1.0, quad_sigma: float = 0.0, refine_edges: bool = False,
    decode_sharpening: float = 0.25, corner_refine: str = "lines",
) -> TagDetections:
    """Find tags in a grey image.

    Parameters
    ----------
    gray : array_like of uint8, shape (H, W)
    family : str
    expected_ids : array_like of int, optional
        Keep only these ids (for a grid: the ids of its grid.json).
    backend : {"apriltag", "aruco"}
        pupil-apriltags (the AprilTag 3 C library) or cv2.aruco with sub-pixel refinement.
    min_decision_margin : float
        Drop apriltag detections with a smaller decision margin (aruco has none).
    max_hamming : int
        Drop detections that needed more corrected bits (0: exact codes only).
    min_border_px : float
        Drop detections with a corner closer than this, or than one bit, to the image's edge.
    quad_decimate, quad_sigma, refine_edges, decode_sharpening
        pupil-apriltags' parameters (defaults: the C library's regression reference settings;
        what ``refine_edges`` does to the corners: :mod:`hitme.tag_refinement`).
    corner_refine : {"lines", "none"}
        ``"lines"`` (default) replaces each back end's corners by the edge-line intersections
        of :func:`hitme.tag_refinement.refine_corners` (median error 0.02 px for both back
        ends, against 0.06 to 0.34 px); ``"none"`` keeps the back end's own corners.

    Returns
    -------
    TagDetections
        Sorted by id, corners in the grid.json order (docs/formats.md) and OpenCV's pixel convention.

    Examples
    --------
    >>> img = tag_image("tag36h11", 7, border_px_per_bit=10, quiet_bits=2)
    >>> found = detect_tags(img)
    >>> found.ids.tolist(), found.corners_px[0].round(1).tolist()
    ([7], [[19.5, 19.5], [99.5, 19.5], [99.5, 99.5], [19.5, 99.5]])
    """
    img = np.asarray(gray)
    _check_detect_options(img, family, backend, corner_refine)
    if backend == "apriltag":
        found = _apriltag_detections(
            img, family, quad_decimate, quad_sigma, refine_edges, decode_sharpening
        )
    else:
        found = _aruco_detections(img, family)
    if not len(found):
        return found
    found = found.select(_well_decoded(found, max_hamming, min_decision_margin, expected_ids))
    if corner_refine == "lines" and len(found):
        refined = refine_corners(img, found.corners_px, family)
        found = TagDetections(found.ids, refined, found.decision_margin, found.hamming)
    found = found.select(_inside_image(found.corners_px, img.shape, family, min_border_px))
    # An id found twice (a tag seen twice) comes in a reproducible order: by corner 0's x.
    return found.select(np.lexsort((found.corners_px[:, 0, 0], found.ids)))


__all__ = [
    "BACKENDS",
    "FAMILIES",
    "TagDetections",
    "apriltag_to_design",
    "aruco_corner_order",
    "detect_tags",
    "official_quarter_turns",
    "tag_bits",
    "tag_image",
]
