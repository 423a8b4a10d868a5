"""Laying tags out on a floor grid: :func:`layout_grid` (what ``grid render`` prints).

A tag is anchored at every ``tag_every``-th grid vertex ``(i, j)``, with ``i`` and ``j``
multiples of ``tag_every`` in ``[0, cells]``. The tag is centred on its vertex, upright seen
from above, except near the grid's edge, where it is moved inwards just enough to lie, with a
white quiet zone of :data:`QUIET_BITS` bits around its black border, inside ``[0, L]^2``. The
robot's vertex, the origin, gets no tag unless ``origin_tag`` is true. Tags are numbered from 0
row by row, x fastest, from the row nearest the origin.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hitme.gridfile import (
    DEFAULT_LINE_WIDTH_M,
    QUIET_BITS,
    GridSpec,
    GridTag,
    TagFamily,
    check_grid,
    get_family,
)
from hitme.limits import GRID_SIDE, TAG_SIDE, check_metres


def upright_square(centre_m: ArrayLike, side_m: float) -> NDArray[np.float64]:
    """Corners TL, TR, BR, BL of an upright square tag seen from above (x right, y up).

    Examples
    --------
    >>> upright_square([1.0, 2.0], 0.2).tolist()
    [[0.9, 2.1], [1.1, 2.1], [1.1, 1.9], [0.9, 1.9]]
    """
    cx, cy = np.asarray(centre_m, dtype=np.float64)
    h = side_m / 2.0
    return np.array([[cx - h, cy + h], [cx + h, cy + h], [cx + h, cy - h], [cx - h, cy - h]])


def _check_layout_numbers(size_m: float, cells: int, tag_every: int, tag_size_m: float) -> None:
    """Reject a non-positive grid or tag size and a cell count or tag spacing that is not whole."""
    if not (math.isfinite(size_m) and size_m > 0):
        raise ValueError(f"grid size must be > 0 m, got {size_m}")
    if int(cells) != cells or cells < 1:
        raise ValueError(f"cells must be a whole number >= 1, got {cells}")
    if int(tag_every) != tag_every or tag_every < 1:
        raise ValueError(f"tag_every must be a whole number >= 1, got {tag_every}")
    if not (math.isfinite(tag_size_m) and tag_size_m > 0):
        raise ValueError(f"tag size must be > 0 m, got {tag_size_m}")


def _anchor_coordinates(
    size_m: float, cells: int, tag_size_m: float, tag_every: int, quiet_m: float
) -> NDArray[np.float64]:
    """The tag centres' coordinates along x, the same along y: every ``tag_every``-th vertex,
    clamped so that each tag with its quiet zone lies inside ``[0, L]``.

    Raises
    ------
    ValueError
        A tag with its quiet zone larger than the grid, or tags whose quiet zones overlap.
    """
    cell_m = size_m / cells
    footprint_m = tag_size_m + 2 * quiet_m
    if footprint_m > size_m:
        raise ValueError(
            f"a tag of {tag_size_m:g} m with its quiet zone ({footprint_m:g} m) is larger than "
            f"the {size_m:g} m grid"
        )
    half = tag_size_m / 2.0
    # The layout is a tensor grid: the same clamped coordinates along x and y, so the smallest
    # gap between two tags is the smallest step between those coordinates minus a tag side.
    coords = np.clip(np.arange(0, cells + 1, tag_every) * cell_m, quiet_m + half,
                     size_m - quiet_m - half)
    spacing = tag_every * cell_m
    gap = float(np.diff(coords).min()) - tag_size_m if len(coords) > 1 else math.inf
    if gap < 2 * quiet_m - 1e-12:
        raise ValueError(
            f"tags of {tag_size_m:g} m with {QUIET_BITS}-bit quiet zones ({footprint_m:g} m) do "
            f"not fit at a spacing of {tag_every} cell(s) x {cell_m:g} m = {spacing:g} m"
        )
    return coords


def _check_tag_count(n_coords: int, origin_tag: bool, fam: TagFamily) -> None:
    """Reject a layout of more tags than the family has ids, or of none."""
    count = n_coords**2 - (0 if origin_tag else 1)
    if count > fam.codes:
        raise ValueError(
            f"the layout needs {count} tags but {fam.name} has only {fam.codes} ids "
            f"(raise tag_every)"
        )
    if count < 1:
        raise ValueError("the layout places no tag (grid too small for tag_every)")


def _upright_tags(
    coords: NDArray[np.float64], tag_size_m: float, origin_tag: bool
) -> tuple[GridTag, ...]:
    """Tags at every ``(x, y)`` of ``coords`` x ``coords``, numbered row by row, x fastest,
    skipping the origin's unless ``origin_tag``."""
    tags: list[GridTag] = []
    for j, y in enumerate(coords):
        for i, x in enumerate(coords):
            if i == 0 and j == 0 and not origin_tag:
                continue
            tags.append(GridTag(len(tags), upright_square([x, y], tag_size_m)))
    return tuple(tags)


def layout_grid(
    size_m: float, cells: int, tag_size_m: float = 0.12, tag_every: int = 5,
    family: str = "tag36h11", origin_tag: bool = False,
) -> GridSpec:
    """Lay tags out on a square grid (see the module docstring for the rule).

    Parameters
    ----------
    size_m : float
        Grid side L, metres.
    cells : int
        Cells along each side.
    tag_size_m : float
        Side of each tag's black border, metres.
    tag_every : int
        A tag at every ``tag_every``-th vertex in x and y.
    family : str
        Tag family.
    origin_tag : bool
        Also put a tag at the robot's vertex (the origin).

    Raises
    ------
    ValueError
        Non-positive sizes, tags (with their quiet zones) that overlap or do not fit in the
        grid, or more tags than the family has ids. The message says which.

    Examples
    --------
    >>> spec = layout_grid(4.0, 40)
    >>> len(spec.tags), spec.cell_m
    (80, 0.1)
    >>> spec.tags[0].corners_m.round(3).tolist()   # vertex (5, 0), moved in from the edge
    [[0.44, 0.15], [0.56, 0.15], [0.56, 0.03], [0.44, 0.03]]
    """
    fam = get_family(family)
    _check_layout_numbers(size_m, cells, tag_every, tag_size_m)
    check_metres(size_m, "--size", GRID_SIDE)
    check_metres(tag_size_m, "--tag-size", TAG_SIDE)
    quiet_m = QUIET_BITS * tag_size_m / fam.border_bits
    coords = _anchor_coordinates(size_m, cells, tag_size_m, tag_every, quiet_m)
    _check_tag_count(len(coords), origin_tag, fam)
    extra = {
        "tag_size_m": float(tag_size_m),
        "tag_every": int(tag_every),
        "origin_tag": bool(origin_tag),
        "quiet_zone_m": float(quiet_m),
        "line_width_m": DEFAULT_LINE_WIDTH_M,
    }
    spec = GridSpec(fam.name, float(size_m), int(cells),
                    _upright_tags(coords, tag_size_m, origin_tag), extra)
    check_grid(spec)
    return spec
