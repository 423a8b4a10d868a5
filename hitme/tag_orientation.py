"""Which way each detected tag faces, against the corner order grid.json gives it.

A tag's decoded bits fix which of its image corners is the top-left of the upright official
image (:mod:`hitme.tags` returns that corner first). grid.json lists the same four corners on
the floor from the top-left, clockwise seen from above. A file whose lists start one corner
late (still clockwise, so every other check passes) pairs each image corner with its
neighbour on the floor; the pose solver then keeps one corner per tag and the whole floor
comes out shifted by one tag side at a residual of hundredths of a pixel (issue 16 item 8).

The check needs no camera: around each tag, the centres of its nearest tags (centres do not
depend on the corner order) fix a local floor-to-image affine map, which carries the file's
corners into the image; the cyclic shift of the file's list that lands on the detected
corners is the tag's misorder.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hitme.errors import InputError

_NEIGHBOURS = 5
"""Tags (itself included) whose centres fix the local affine map around a tag."""


def _local_linear_maps(floor_c: NDArray, image_c: NDArray) -> NDArray[np.float64] | None:
    """(T, 2, 2) linear parts of the floor-to-image affine maps fitted, for each tag, to the
    centres of its nearest tags; None when the centres cannot fix one (fewer than 3, or all
    on a line)."""
    n = len(floor_c)
    if n < 3:
        return None
    k = min(_NEIGHBOURS, n)
    d = np.linalg.norm(floor_c[:, None] - floor_c[None], axis=2)
    near = np.argsort(d, axis=1)[:, :k]
    maps = np.empty((n, 2, 2))
    for i, idx in enumerate(near):
        a = np.c_[floor_c[idx], np.ones(k)]
        if np.linalg.matrix_rank(a) < 3:
            a = np.c_[floor_c, np.ones(n)]
            idx = np.arange(n)
            if np.linalg.matrix_rank(a) < 3:
                return None
        sol, *_ = np.linalg.lstsq(a, image_c[idx], rcond=None)
        maps[i] = sol[:2].T
    return maps


def corners_late(grid_corners_m: ArrayLike, image_corners_px: ArrayLike) -> NDArray[np.int64]:
    """For each tag, by how many corners grid.json's list starts late (0 when it agrees).

    Parameters
    ----------
    grid_corners_m : array_like, shape (T, 4, 2)
        The tags' corners from grid.json (TL, TR, BR, BL on the floor).
    image_corners_px : array_like, shape (T, 4, 2)
        The same tags as detected (TL, TR, BR, BL of the upright tag, :mod:`hitme.tags`).

    Returns
    -------
    ndarray of int, shape (T,)
        ``k`` in 0..3: the file's first corner is the tag's corner ``k`` counted clockwise
        from its top-left (1: one late, 3: one early, 2: a half turn). All zeros when fewer
        than 3 tags (or tags on one line) leave the local maps undetermined.

    Examples
    --------
    >>> sq = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], float)
    >>> floor = np.array([sq + [3 * i, 3 * j] for i in range(2) for j in range(2)])
    >>> image = floor * [10, -10] + [100, 200]          # straight down, y flipped
    >>> corners_late(np.roll(floor, -1, axis=1), image).tolist()
    [1, 1, 1, 1]
    """
    floor = np.asarray(grid_corners_m, dtype=np.float64)
    image = np.asarray(image_corners_px, dtype=np.float64)
    maps = _local_linear_maps(floor.mean(axis=1), image.mean(axis=1))
    if maps is None:
        return np.zeros(len(floor), dtype=np.int64)
    rel = floor - floor.mean(axis=1, keepdims=True)
    mapped = np.einsum("tij,tcj->tci", maps, rel) + image.mean(axis=1, keepdims=True)
    # error of each hypothesis "the file starts k corners late": file[c] is the tag's c + k
    errs = np.stack([np.linalg.norm(np.roll(mapped, k, axis=1) - image, axis=2).sum(axis=1)
                     for k in range(4)], axis=1)
    return np.argmin(errs, axis=1).astype(np.int64)


_SHIFT_WORDS = {1: "start one corner late", 2: "start two corners late (a half turn)",
                3: "start one corner early"}


def check_tag_orientation(ids: ArrayLike, grid_corners_m: ArrayLike,
                          image_corners_px: ArrayLike, source: str | None) -> None:
    """Refuse a grid.json whose corner order disagrees with the detected tags' own.

    Raises
    ------
    InputError
        One line naming ``source`` (the grid file), the misordered tags and by how much.
    """
    ids = np.asarray(ids, dtype=np.int64).ravel()
    late = corners_late(grid_corners_m, image_corners_px)
    bad = np.flatnonzero(late != 0)
    if len(bad) == 0:
        return
    worst = int(np.bincount(late[bad]).argmax())
    named = ", ".join(str(int(i)) for i in ids[bad][:8])
    more = f" and {len(bad) - 8} more" if len(bad) > 8 else ""
    raise InputError(
        f"the corners_m of tag(s) {named}{more} ({len(bad)} of {len(ids)} seen) "
        f"{_SHIFT_WORDS[worst]} against the tags' own orientation in the footage: list each "
        f"tag's corners from the top-left of the upright tag, clockwise seen from above",
        source)
