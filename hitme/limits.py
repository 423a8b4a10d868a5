"""Physical and memory bounds of the user's options: one home for every stage's checks.

Each check is a pure function that returns the value it accepts and raises
:class:`hitme.errors.InputError` naming the option (or file) and the bound, with why the
bound holds: a count whose arrays would not fit in memory, a seed numpy refuses, a size in
metres that is a size in millimetres, an exposure longer than a frame, a focal length no lens
has for the image, a ball whose image the footage contradicts. The stages call them before any
work that the value would spoil (docs/formats.md, "Bounds of the options", lists them).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from hitme.errors import InputError

GIB = 1024**3

MAX_MEMORY_FRACTION = 0.5
"""A command may plan arrays of at most this fraction of the machine's physical memory."""

FALLBACK_MEMORY_BYTES = 8 * GIB
"""The cap's base where the physical memory cannot be read (not a POSIX ``sysconf``)."""

FIELD_OF_VIEW_DEG = (10.0, 170.0)
"""A camera's plausible horizontal field of view: a 10° telephoto to a 170° fisheye."""

BALL_DIAMETER_M = (0.02, 1.0)
"""Balls a person throws: a 2 cm marble-sized ball to a 1 m exercise ball."""

BALL_IMAGE_RATIO = (1 / 1.75, 1.75)
"""How far the ball's measured image radius may be from the one its diameter implies."""

MAX_STATE_POSITION_M = 1e3
"""A ball state's position bound, m (the webcam sees a thrown ball metres, not km, away)."""

MAX_STATE_SPEED_MPS = 343.0
"""A ball state's speed bound, m/s: no thrown ball is faster than sound."""


@dataclass(frozen=True)
class MetreBound:
    """The largest plausible value of a metre-valued option, and what it measures.

    Attributes
    ----------
    max_m : float
        Above this the value is refused: millimetres (or centimetres) typed as metres.
    what : str
        What the option measures, for the message ("a floor grid's side").
    min_m : float
        The smallest plausible value (only used to tell which unit was meant).
    """

    max_m: float
    what: str
    min_m: float = 0.0


GRID_SIDE = MetreBound(50.0, "a floor grid's side", 0.1)
TAG_SIDE = MetreBound(5.0, "a printed tag's side", 0.005)
CELL_SIDE = MetreBound(5.0, "a grid cell's side", 0.001)
CAMERA_HEIGHT = MetreBound(100.0, "an overhead camera's height", 0.5)
BALL_SIZE = MetreBound(BALL_DIAMETER_M[1], "a thrown ball's diameter", BALL_DIAMETER_M[0])
BALL_CENTRE = MetreBound(BALL_DIAMETER_M[1] / 2, "a thrown ball's centre height at contact")
POSITION_ERROR = MetreBound(1.0, "a bounce-point error")
APEX_HEIGHT = MetreBound(100.0, "a thrown ball's apex")


def memory_cap_bytes() -> int:
    """The most memory a command may plan to allocate, bytes: half the physical memory."""
    try:
        total = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        total = FALLBACK_MEMORY_BYTES
    return int(MAX_MEMORY_FRACTION * (total if total > 0 else FALLBACK_MEMORY_BYTES))


def check_allocation(count: float, bytes_each: int, option: str, what: str,
                     cap_bytes: int | None = None) -> int:
    """Refuse a count whose arrays cannot fit in memory, before they are allocated.

    Parameters
    ----------
    count : float
        How many items the command will hold at once (throws, samples, trajectories).
    bytes_each : int
        Peak bytes per item (measured; each stage documents its figure).
    option : str
        The option that sets the count (``--rate``), named in the message.
    what : str
        The items, plural ("truth samples").
    cap_bytes : int, optional
        The cap; :func:`memory_cap_bytes` when omitted.

    Returns
    -------
    int
        ``count`` as an int.

    Examples
    --------
    >>> check_allocation(1000, 24, "--throws", "throws", cap_bytes=10**6)
    1000
    >>> check_allocation(10**12, 24, "--throws", "throws", cap_bytes=10**9)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    hitme.errors.InputError: --throws: 1000000000000 throws need about 22352 GiB ... at most 41666666
    """
    cap = memory_cap_bytes() if cap_bytes is None else int(cap_bytes)
    need = float(count) * bytes_each
    if need > cap:
        raise InputError(f"{count:.0f} {what} need about {need / GIB:.0f} GiB ({bytes_each} "
                         f"bytes each), more than the {cap / GIB:.1f} GiB limit (half this "
                         f"machine's memory): at most {cap // bytes_each}", option)
    return int(count)


def check_seed(seed: int, option: str = "--seed") -> int:
    """A random seed: a whole number >= 0 (numpy's SeedSequence takes no negative one)."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise InputError(f"the seed must be a whole number >= 0, got {seed!r}", option)
    return int(seed)


def check_metres(value: float, option: str, bound: MetreBound) -> float:
    """Refuse a metre-valued size that is too large to be metres ("looks like millimetres").

    Examples
    --------
    >>> check_metres(4.0, "--size", GRID_SIDE)
    4.0
    >>> check_metres(4000, "--size", GRID_SIDE)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    hitme.errors.InputError: --size: 4000 m looks like millimetres (4 m?): ... at most 50 m
    """
    _check_finite(value, option)
    if value <= bound.max_m:
        return float(value)
    # A unit is suggested only for a value far out (10x the bound): 51 m is just too large.
    meant = [(unit, value * scale) for unit, scale in (("millimetres", 1e-3), ("centimetres", 1e-2))
             if value > 10 * bound.max_m and bound.min_m <= value * scale <= bound.max_m]
    looks = f"looks like {meant[0][0]} ({meant[0][1]:g} m?)" if meant else "is too large"
    raise InputError(f"{value:g} m {looks}: the option is in metres and {bound.what} is at "
                     f"most {bound.max_m:g} m", option)


def _check_finite(value: float, option: str) -> None:
    """NaN and inf are no size and no time (an option reaches here from click's types, but a
    value from a file or a library call may not have been through them)."""
    if not math.isfinite(value):
        raise InputError(f"{value!r} is not a finite number", option)


def check_grid_options(size_m: float, position_error_m: float | None = None) -> None:
    """``grid evaluate``/``validate``'s ``--size`` and ``--position-error`` as metres (options
    only: the design's own optimum may be any size)."""
    check_metres(size_m, "--size", GRID_SIDE)
    if position_error_m is not None:
        check_metres(position_error_m, "--position-error", POSITION_ERROR)


def check_exposure(exposure_s: float, frame_interval_s: float,
                   option: str = "--exposure") -> float:
    """An exposure no longer than a frame period (a sensor cannot expose one frame longer
    than the time between two frames); 2 % slack for an average over a variable rate."""
    _check_finite(exposure_s, option)
    if exposure_s > 1.02 * frame_interval_s:
        raise InputError(f"{exposure_s:g} s is longer than a frame ({frame_interval_s:.4g} s at "
                         f"{1 / frame_interval_s:.4g} fps): a frame cannot be exposed longer "
                         "than the time between frames", option)
    return float(exposure_s)


def focal_px_range(width_px: int) -> tuple[float, float]:
    """The focal lengths, px, of a :data:`FIELD_OF_VIEW_DEG` field of view across ``width_px``:
    ``f = (W/2) / tan(fov/2)``, the pinhole model's (paper eq. 2)."""
    narrow, wide = (math.radians(a) / 2 for a in FIELD_OF_VIEW_DEG)
    return 0.5 * width_px / math.tan(wide), 0.5 * width_px / math.tan(narrow)


def check_focal_px(focal_px: float, width_px: int, option: str = "--focal-px") -> float:
    """A focal length that gives the image a plausible field of view (:data:`FIELD_OF_VIEW_DEG`).

    Examples
    --------
    >>> check_focal_px(600.0, 640)
    600.0
    >>> [round(f) for f in focal_px_range(640)]
    [28, 3658]
    """
    lo, hi = focal_px_range(width_px)
    if not lo <= focal_px <= hi:
        fov = math.degrees(2 * math.atan(0.5 * width_px / focal_px)) if focal_px > 0 else 180.0
        raise InputError(f"{focal_px:g} px gives the {width_px} px wide image a {fov:.3g}° field "
                         f"of view; lenses give {FIELD_OF_VIEW_DEG[0]:g}-"
                         f"{FIELD_OF_VIEW_DEG[1]:g}°, i.e. {lo:.0f}-{hi:.0f} px", option)
    return float(focal_px)


def check_ball_diameter(diameter_m: float, option: str = "--ball-diameter") -> float:
    """A diameter of a ball a person throws (:data:`BALL_DIAMETER_M`)."""
    lo, hi = BALL_DIAMETER_M
    if not lo <= diameter_m <= hi:
        if diameter_m > hi:
            check_metres(diameter_m, option, BALL_SIZE)
        raise InputError(f"{diameter_m:g} m is not the diameter of a thrown ball: it is "
                         f"{lo:g}-{hi:g} m", option)
    return float(diameter_m)


def check_ball_image(diameter_m: float, radius_px: ArrayLike, focal_px: float,
                     camera_height_m: float, option: str = "--ball-diameter") -> float:
    """The ball's diameter against its image in the footage (pinhole, paper eq. 2).

    A ball of diameter D resting on the floor, seen from a camera ``h`` above it, images with
    radius ``r0 = f (D/2) / (h - D/2)``; in flight it is nearer and larger. The smaller
    measured radii (the 10th percentile: the ball near the floor) must be within
    :data:`BALL_IMAGE_RATIO` of ``r0``, and the ball must fit under the camera. The radii
    counted are those within a factor 2 of their median: heavily compressed footage can hold a
    stray blob of the ball's colour for a second (a skipped H.264 block keeps a smear of it:
    14 % of one CRF 30 session's detections, 3 px across), which is no image of the ball; the
    ball's own detections must be the majority.

    Parameters
    ----------
    diameter_m : float
    radius_px : array_like, shape (N,)
        The ball's measured image radii.
    focal_px, camera_height_m : float
        The camera's focal length and its centre's height above the floor.
    option : str

    Returns
    -------
    float
        ``diameter_m``.
    """
    r = np.asarray(radius_px, dtype=float)
    r = r[np.isfinite(r) & (r > 0)]
    if diameter_m >= camera_height_m:
        raise InputError(f"a {diameter_m:g} m ball does not fit under the camera, "
                         f"{camera_height_m:.2f} m above the floor", option)
    if len(r) == 0:
        return float(diameter_m)
    r0 = focal_px * 0.5 * diameter_m / (camera_height_m - 0.5 * diameter_m)
    mid = float(np.median(r))
    ball = r[(r >= 0.5 * mid) & (r <= 2.0 * mid)]
    seen = float(np.percentile(ball if len(ball) else r, 10))
    lo, hi = BALL_IMAGE_RATIO
    if not lo <= seen / r0 <= hi:
        implied = 2 * seen * camera_height_m / (focal_px + seen)
        raise InputError(f"a {diameter_m:g} m ball images {2 * r0:.1f} px across on the floor "
                         f"seen from {camera_height_m:.2f} m at f = {focal_px:.0f} px, but the "
                         f"ball in the footage is {2 * seen:.1f} px across (a {implied:.2f} m "
                         "ball)", option)
    return float(diameter_m)


def check_ball_state(position_m: ArrayLike, velocity_mps: ArrayLike,
                     options: tuple[str, str] = ("--position", "--velocity")) -> None:
    """A ball state within a thrown ball's reach: |p| <= :data:`MAX_STATE_POSITION_M` and
    |v| below the speed of sound (larger values overflow the decision's squares)."""
    p = np.asarray(position_m, dtype=float)
    v = np.asarray(velocity_mps, dtype=float)
    for x, unit, option in ((p, "m", options[0]), (v, "m/s", options[1])):
        if not np.all(np.isfinite(x)):
            raise InputError(f"{x.tolist()} {unit} is not finite", option)
    if np.any(np.abs(p) > MAX_STATE_POSITION_M):
        raise InputError(f"position {p.tolist()} m is beyond a thrown ball's reach (each "
                         f"coordinate at most {MAX_STATE_POSITION_M:g} m)", options[0])
    if np.any(np.abs(v) > MAX_STATE_SPEED_MPS):
        raise InputError(f"velocity {v.tolist()} m/s is faster than any thrown ball (each "
                         f"component at most {MAX_STATE_SPEED_MPS:g} m/s)", options[1])
