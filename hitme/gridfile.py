"""The floor grid and its tags: the ``grid.json`` contract (docs/formats.md).

``grid.json`` is ``{"family": "tag36h11", "size_m": L, "cells": n, "tags": [{"id": int,
"corners_m": [[x, y], [x, y], [x, y], [x, y]]}, ...]}``. ``corners_m`` are the floor coordinates
(frame G, metres) of the outer corners of each tag's black border, in the order top-left,
top-right, bottom-right, bottom-left of the tag as it appears upright in the official AprilTag
image set. Seen from above (z up, x to the right, y away from the viewer) that order runs
clockwise. The grid lines cover the play area ``[0, L]^2``; tags may lie anywhere on the floor
plane, inside it or around it. More top-level keys may be present; they are kept in
:attr:`GridSpec.extra`.

This module is pure data: it reads, validates and writes grids. Drawing tags is
:mod:`hitme.tags`; drawing the floor is :mod:`grid.floor`.

Laying a grid out is :mod:`hitme.gridlayout`.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hitme.errors import InputError
from hitme.fileio import write_text_atomic


@dataclass(frozen=True)
class TagFamily:
    """Geometry of one AprilTag family.

    Attributes
    ----------
    name : str
        The AprilTag name, e.g. ``"tag36h11"``.
    data_bits : int
        Bits across the data area (6 for tag36h11).
    codes : int
        Number of ids, ``0 .. codes - 1``.
    """

    name: str
    data_bits: int
    codes: int

    @property
    def border_bits(self) -> int:
        """Bits across the black border, outer edge to outer edge (data + 2)."""
        return self.data_bits + 2


FAMILIES: dict[str, TagFamily] = {
    "tag36h11": TagFamily("tag36h11", 6, 587),
    "tag25h9": TagFamily("tag25h9", 5, 35),
    "tag16h5": TagFamily("tag16h5", 4, 30),
}
"""The families both detection back ends know (pupil-apriltags and cv2.aruco)."""

QUIET_BITS = 2
"""White margin kept around every tag's black border, in bits of that tag."""

DEFAULT_LINE_WIDTH_M = 0.002
"""Width of the printed grid lines unless grid.json's ``line_width_m`` says otherwise."""

# Tolerances of the validation: a grid.json may come from a tape measure, not only from
# layout_grid, so squareness is checked to 1 %.
_SQUARE_RTOL = 0.01

MAX_GRID_SIZE_M = 50.0
"""The largest play area taken as metres: a larger ``size_m`` is a file in mm or cm."""

MAX_TAG_SIDE_M = 2.0
"""The largest tag taken as metres (a printed tag of 2 m is already a poster)."""

_UNITS = (("millimetres", 1000.0), ("centimetres", 100.0))


def get_family(name: str) -> TagFamily:
    """Look up a family by name.

    Raises
    ------
    ValueError
        For a family neither back end supports.

    Examples
    --------
    >>> get_family("tag36h11").border_bits
    8
    """
    try:
        return FAMILIES[name]
    except KeyError:
        known = ", ".join(FAMILIES)
        raise ValueError(f"unknown tag family {name!r} (known: {known})") from None


@dataclass(frozen=True)
class GridTag:
    """One tag on the floor.

    Attributes
    ----------
    id : int
        The tag's id in its family.
    corners_m : ndarray, shape (4, 2)
        Floor coordinates (frame G, metres) of the black border's outer corners, in the order
        top-left, top-right, bottom-right, bottom-left of the upright official tag image.
    extra : dict
        Any other keys of the tag's object in grid.json (a surveyed grid's displacement of
        the tag from its nominal place and its sigma, say), kept and written back unchanged.
    """

    id: int
    corners_m: NDArray[np.float64]
    extra: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        corners = np.array(self.corners_m, dtype=np.float64)
        if corners.shape != (4, 2):
            raise ValueError(f"corners_m must have shape (4, 2), got {corners.shape}")
        corners.setflags(write=False)
        object.__setattr__(self, "corners_m", corners)
        object.__setattr__(self, "id", int(self.id))

    @property
    def centre_m(self) -> NDArray[np.float64]:
        """The tag's centre on the floor, shape (2,)."""
        return self.corners_m.mean(axis=0)

    @property
    def size_m(self) -> float:
        """Mean side length of the black border, metres."""
        return float(np.mean(_side_lengths(self.corners_m)))


@dataclass(frozen=True)
class GridSpec:
    """A floor grid of ``cells`` x ``cells`` square cells over ``[0, size_m]^2``, with tags
    anywhere on the floor plane (inside that play area or around it).

    Attributes
    ----------
    family : str
        Tag family of every tag.
    size_m : float
        Side L of the square grid, metres.
    cells : int
        Number of cells n along each side (cell side L / n).
    tags : tuple of GridTag
        The tags, in file order.
    extra : dict
        Any other top-level keys of grid.json, kept and written back unchanged.
    """

    family: str
    size_m: float
    cells: int
    tags: tuple[GridTag, ...]
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "tags", tuple(self.tags))
        object.__setattr__(self, "size_m", float(self.size_m))
        object.__setattr__(self, "cells", int(self.cells))

    @property
    def cell_m(self) -> float:
        """Side of one cell, L / n, metres."""
        return self.size_m / self.cells

    @property
    def line_width_m(self) -> float:
        """Width of the printed grid lines, metres."""
        return float(self.extra.get("line_width_m", DEFAULT_LINE_WIDTH_M))

    def tag_corners_m(self) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """All tags as arrays.

        Returns
        -------
        ids : ndarray, shape (T,)
        corners : ndarray, shape (T, 4, 2)
            Floor coordinates in the order TL, TR, BR, BL (docs/formats.md).

        Examples
        --------
        >>> from hitme.gridlayout import layout_grid
        >>> spec = layout_grid(4.0, 40)
        >>> ids, corners = spec.tag_corners_m()
        >>> ids.shape, corners.shape
        ((80,), (80, 4, 2))
        """
        ids = np.array([t.id for t in self.tags], dtype=np.int64)
        corners = np.array([t.corners_m for t in self.tags], dtype=np.float64).reshape(-1, 4, 2)
        return ids, corners

    def tag(self, tag_id: int) -> GridTag:
        """The tag with this id.

        Raises
        ------
        KeyError
            When the grid has no such tag.
        """
        for t in self.tags:
            if t.id == tag_id:
                return t
        raise KeyError(tag_id)

    def to_json(self) -> dict[str, Any]:
        """The grid.json document (contract keys first, then ``extra``)."""
        doc: dict[str, Any] = {
            "family": self.family,
            "size_m": self.size_m,
            "cells": self.cells,
            "tags": [
                {"id": t.id, "corners_m": [[float(x), float(y)] for x, y in t.corners_m],
                 **{k: v for k, v in t.extra.items() if k not in ("id", "corners_m")}}
                for t in self.tags
            ],
        }
        for key, value in self.extra.items():
            if key not in doc:
                doc[key] = value
        return doc


def _side_lengths(corners: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.linalg.norm(np.roll(corners, -1, axis=-2) - corners, axis=-1)


def _signed_area(corners: NDArray[np.float64]) -> NDArray[np.float64]:
    x, y = corners[..., 0], corners[..., 1]
    return 0.5 * (x * np.roll(y, -1, axis=-1) - np.roll(x, -1, axis=-1) * y).sum(axis=-1)


def _convex_overlap(a: NDArray[np.float64], b: NDArray[np.float64]) -> bool:
    """True when two convex quads share interior (separating axis theorem)."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([-edges[:, 1], edges[:, 0]], axis=1)
        for n in normals:
            pa, pb = a @ n, b @ n
            slack = 1e-9 * max(1.0, float(np.abs(pa).max()), float(np.abs(pb).max()))
            if pa.max() <= pb.min() + slack or pb.max() <= pa.min() + slack:
                return False
    return True


def _check_header(spec: GridSpec, source: str | None) -> TagFamily:
    """The grid's family, after checking it, the size and the cell count."""
    if spec.family not in FAMILIES:
        raise InputError(
            f"unknown tag family {spec.family!r} (known: {', '.join(FAMILIES)})", source
        )
    if not (math.isfinite(spec.size_m) and spec.size_m > 0):
        raise InputError(f"size_m must be a number > 0, got {spec.size_m}", source)
    if spec.cells < 1:
        raise InputError(f"cells must be a whole number >= 1, got {spec.cells}", source)
    if spec.size_m > MAX_GRID_SIZE_M:
        unit, factor = _likely_unit(spec.size_m)
        raise InputError(
            f"size_m {spec.size_m:g} looks like {unit} (a {spec.size_m / factor:g} m grid); "
            f"grid.json is in metres (at most {MAX_GRID_SIZE_M:g} m)", source)
    return FAMILIES[spec.family]


def _likely_unit(value_m: float, typical_m: float = 3.0) -> tuple[str, float]:
    """The unit (name, factor to metres) that turns ``value_m`` nearest to ``typical_m``."""
    return min(_UNITS, key=lambda u: abs(math.log(value_m / u[1] / typical_m)))


def _check_tag_shape(tag: GridTag, size: float, source: str | None) -> None:
    """Reject a tag far from the play area, in other units, not square, or mirrored.

    Tags may lie anywhere on the floor plane (a border of tags around ``[0, L]^2`` keeps the
    ball off them), but not more than ``L`` beyond the play area: that is a typo or a unit.
    """
    c = tag.corners_m
    if not np.isfinite(c).all():
        raise InputError(f"tag {tag.id}: corners_m has a non-finite value", source)
    sides = _side_lengths(c)
    side = sides.mean()
    if side > min(MAX_TAG_SIDE_M, size):
        unit, factor = _likely_unit(side, 0.1)
        raise InputError(
            f"tag {tag.id}: sides of {side:.4g} m (larger than the {size:g} m grid or "
            f"{MAX_TAG_SIDE_M:g} m) look like {unit} ({side / factor:.4g} m); corners_m is "
            f"in metres", source)
    beyond = np.maximum(-c, c - size).max(axis=1)
    if beyond.max() > size:
        x, y = c[int(np.argmax(beyond))]
        raise InputError(
            f"tag {tag.id}: corner ({x:g}, {y:g}) m lies {beyond.max():.3g} m outside the play "
            f"area [0, {size:g}] x [0, {size:g}] m, farther than the grid's own size "
            f"(a typo, or not metres?)", source)
    diagonals = np.linalg.norm(c[2:] - c[:2], axis=1)
    if (
        side <= 0
        or np.ptp(sides) > _SQUARE_RTOL * side
        or np.abs(diagonals - math.sqrt(2) * side).max() > _SQUARE_RTOL * side
    ):
        raise InputError(
            f"tag {tag.id} is not a square (sides {', '.join(f'{s:.4g}' for s in sides)} m, "
            f"diagonals {', '.join(f'{d:.4g}' for d in diagonals)} m)",
            source,
        )
    if _signed_area(c) > 0:
        raise InputError(
            f"tag {tag.id}: corners run counter-clockwise seen from above; grid.json wants "
            f"top-left, top-right, bottom-right, bottom-left (clockwise), or the tag is "
            f"mirrored",
            source,
        )


def _check_no_overlap(spec: GridSpec, source: str | None) -> None:
    """Reject two tags that share interior (bounding boxes first, then the exact test)."""
    if len(spec.tags) <= 1:
        return
    _, corners = spec.tag_corners_m()
    lo, hi = corners.min(axis=1), corners.max(axis=1)
    boxes = (lo[:, None, :] < hi[None, :, :]) & (lo[None, :, :] < hi[:, None, :])
    candidates = np.argwhere(np.triu(boxes.all(axis=2), k=1))
    for a, b in candidates:
        if _convex_overlap(corners[a], corners[b]):
            raise InputError(f"tags {spec.tags[a].id} and {spec.tags[b].id} overlap", source)


def check_grid(spec: GridSpec, source: str | None = None) -> None:
    """Validate a grid: the checks :func:`load_grid` runs, for grids built in code.

    Raises
    ------
    InputError
        Unknown family, bad size or cell count, a size or tags in millimetres or centimetres,
        an id out of the family's range, a duplicate id, a tag farther than ``L`` from the
        play area ``[0, L]^2`` (tags may lie outside it), a tag that is not a square seen from
        above in the documented corner order, or two overlapping tags. One line, naming
        ``source``.
    """
    fam = _check_header(spec, source)
    seen: dict[int, int] = {}
    # Tag by tag, ids then shape, so that the first bad tag in file order is the one reported.
    for k, tag in enumerate(spec.tags):
        if not 0 <= tag.id < fam.codes:
            raise InputError(
                f"tag #{k}: id {tag.id} is outside {fam.name}'s ids 0..{fam.codes - 1}", source
            )
        if tag.id in seen:
            raise InputError(
                f"duplicate tag id {tag.id} (tags #{seen[tag.id]} and #{k})", source
            )
        seen[tag.id] = k
        _check_tag_shape(tag, spec.size_m, source)
    _check_no_overlap(spec, source)


def _number(value: Any, what: str, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(f"{what} must be a number, got {value!r}", source)
    return float(value)


def parse_grid(doc: Any, source: str | None = None) -> GridSpec:
    """Build and validate a :class:`GridSpec` from a decoded grid.json document.

    Raises
    ------
    InputError
        Missing or mistyped keys, and everything :func:`check_grid` rejects.
    """
    src = source or "grid.json"
    if not isinstance(doc, dict):
        raise InputError("grid.json must hold a JSON object", src)
    missing = [k for k in ("family", "size_m", "cells", "tags") if k not in doc]
    if missing:
        raise InputError(f"missing key(s) {', '.join(missing)}", src)
    if not isinstance(doc["family"], str):
        raise InputError(f"family must be a string, got {doc['family']!r}", src)
    size_m = _number(doc["size_m"], "size_m", src)
    cells = doc["cells"]
    if isinstance(cells, bool) or not isinstance(cells, int):
        raise InputError(f"cells must be a whole number, got {cells!r}", src)
    if not isinstance(doc["tags"], list):
        raise InputError("tags must be a list", src)
    tags = []
    for k, item in enumerate(doc["tags"]):
        if not isinstance(item, dict) or "id" not in item or "corners_m" not in item:
            raise InputError(f"tag #{k} must be an object with id and corners_m", src)
        tag_id = item["id"]
        if isinstance(tag_id, bool) or not isinstance(tag_id, int):
            raise InputError(f"tag #{k}: id must be a whole number, got {tag_id!r}", src)
        corners = item["corners_m"]
        if not (
            isinstance(corners, list)
            and len(corners) == 4
            and all(isinstance(p, list) and len(p) == 2 for p in corners)
        ):
            raise InputError(f"tag {tag_id}: corners_m must be four [x, y] pairs", src)
        xy = [[_number(v, f"tag {tag_id} corners_m", src) for v in p] for p in corners]
        tags.append(GridTag(tag_id, np.array(xy),
                            {k: v for k, v in item.items() if k not in ("id", "corners_m")}))
    extra = {k: v for k, v in doc.items() if k not in ("family", "size_m", "cells", "tags")}
    spec = GridSpec(doc["family"], size_m, cells, tuple(tags), extra)
    check_grid(spec, src)
    return spec


def load_grid(path: str | os.PathLike) -> GridSpec:
    """Read and validate ``grid.json``.

    Raises
    ------
    InputError
        Unreadable file, invalid JSON, or a grid :func:`parse_grid` rejects; one line that
        names the file.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("no such file", str(p)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read it ({type(exc).__name__})", str(p)) from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON ({exc.msg} at line {exc.lineno})", str(p)) from None
    return parse_grid(doc, str(p))


def save_grid(path: str | os.PathLike, spec: GridSpec) -> None:
    """Validate ``spec`` and write it to ``path`` atomically (replaces an existing file).

    A command passes the staged path of its :class:`hitme.outputs.Outputs` (which refuses to
    overwrite without ``--force``).
    """
    check_grid(spec, str(path))
    write_text_atomic(path, json.dumps(spec.to_json(), indent=2) + "\n")
