"""Tiling the floor over printed pages: sheets or roll strips, and where their seams fall.

See :mod:`grid.render` for how the pages are printed and assembled. The floor (the play area
and every tag around it) is cut into windows, one per page; neighbouring windows share a strip
``overlap`` wide whose middle is the cut line. :func:`plan_pages` chooses the tiling,
:func:`split_tags` lists the tags a cut line crosses, :func:`page_of_tags` which page holds
each tag.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from grid.errors import LayoutError
from hitme.gridfile import QUIET_BITS, GridSpec, get_family

INCH_M = 0.0254
PAGE_SIZES_M = {"a4": (0.210, 0.297), "a3": (0.297, 0.420), "letter": (0.2159, 0.2794)}
LABEL_BAND_M = 0.016
"""Height of the band under each page's floor window holding its label and scale bar."""
SCALE_BAR_M = 0.10


@dataclass(frozen=True)
class Paper:
    """A sheet (``length_m`` None for a roll, cut to the floor's length)."""

    name: str
    width_m: float
    length_m: float | None


def parse_paper(text: str) -> Paper:
    """``a4``, ``a3``, ``letter`` or ``roll:WIDTH_M``.

    Raises
    ------
    ValueError
        For anything else.

    Examples
    --------
    >>> parse_paper("roll:0.914")
    Paper(name='roll:0.914', width_m=0.914, length_m=None)
    """
    key = text.strip().lower()
    if key in PAGE_SIZES_M:
        w, h = PAGE_SIZES_M[key]
        return Paper(key, w, h)
    if key.startswith("roll:"):
        try:
            width = float(key[5:])
        except ValueError:
            width = math.nan
        if math.isfinite(width) and width > 0:
            return Paper(key, width, None)
    raise ValueError(f"{text!r} is not a4, a3, letter or roll:WIDTH_M (e.g. roll:0.914)")


@dataclass(frozen=True)
class Page:
    """One printed page.

    Attributes
    ----------
    row, col : int
        1-based, row 1 at y = 0, column 1 at x = 0.
    rows, cols : int
        The tiling's size.
    paper_w_m, paper_h_m : float
        The sheet as printed (already turned to landscape if that needs fewer pages).
    window_m : tuple of float
        Floor window ``(x0, y0, width, height)``.
    origin_on_paper_m : tuple of float
        Where the window's corner ``(x0, y0)`` is on the sheet, from its bottom-left corner.
    overlap_m : float
    """

    row: int
    col: int
    rows: int
    cols: int
    paper_w_m: float
    paper_h_m: float
    window_m: tuple[float, float, float, float]
    origin_on_paper_m: tuple[float, float]
    overlap_m: float

    @property
    def label(self) -> str:
        return f"R{self.row}C{self.col}"

    def cut_lines_m(self) -> tuple[list[float], list[float]]:
        """Floor x of the vertical and y of the horizontal cut lines of this page: the middle
        of each strip shared with a neighbour. Trimmed there, the sheets butt together."""
        x0, y0, w, h = self.window_m
        o = self.overlap_m / 2
        xs = ([x0 + o] if self.col > 1 else []) + ([x0 + w - o] if self.col < self.cols else [])
        ys = ([y0 + o] if self.row > 1 else []) + ([y0 + h - o] if self.row < self.rows else [])
        return xs, ys

    def alignment_marks_m(self) -> NDArray[np.float64]:
        """Floor points of this page's alignment marks, shape (M, 2): both ends of each cut
        line (the same floor points are marks on the neighbour across that line)."""
        x0, y0, w, h = self.window_m
        o = self.overlap_m / 2
        cut_x, cut_y = self.cut_lines_m()
        corners = [(x, y) for x in (x0 + o, x0 + w - o) for y in (y0 + o, y0 + h - o)]
        marks = [(x, y) for x, y in corners if x in cut_x or y in cut_y]
        return np.array(marks, dtype=np.float64).reshape(-1, 2)


def _tag_boxes(spec: GridSpec) -> NDArray[np.float64]:
    """Each tag's black border's bounding box grown by 1 mm: ``(T, 2, 2)`` as [lo, hi] x [x, y]."""
    _, corners = spec.tag_corners_m()
    return np.stack([corners.min(axis=1) - 0.001, corners.max(axis=1) + 0.001], axis=1)


def _tile_axis(
    extent: float, window: float, overlap: float, lo: NDArray, hi: NDArray
) -> tuple[float, int, NDArray[np.bool_]]:
    """Windows of length ``window`` overlapping by ``overlap`` that cover ``[0, extent]``.

    The first window starts at ``-delta``; ``delta`` is searched (0.5 mm steps) for the
    fewest windows, then for the most tag intervals ``[lo, hi]`` clear of every seam.

    Returns
    -------
    start : float
    count : int
    whole : ndarray of bool, shape (T,)
    """
    step = window - overlap
    deltas = np.array([0.0]) if window >= extent else np.arange(0.0, step, 0.0005)
    keys, masks = [], []
    for delta in deltas:
        count = 1 if window >= extent + delta else int(
            math.ceil((extent + delta - window) / step - 1e-9)) + 1
        starts = -delta + step * np.arange(count)
        whole = _clear_of_seams(lo, hi, starts, window, overlap)
        keys.append((count, -int(whole.sum())))
        masks.append(whole)
    best_key = min(keys)
    best = np.array([k == best_key for k in keys])
    # the middle of the longest run of equally good offsets: the most slack around the seams
    edges = np.flatnonzero(np.diff(np.concatenate([[0], best.astype(np.int8), [0]])))
    run_start, run_end = max(zip(edges[::2], edges[1::2], strict=True), key=lambda r: r[1] - r[0])
    k = int((run_start + run_end - 1) // 2)
    return -float(deltas[k]), best_key[0], masks[k]


def _clear_of_seams(lo, hi, starts, window: float, overlap: float) -> NDArray[np.bool_]:
    """Which intervals ``[lo, hi]`` no cut line crosses (the middles of the overlap strips)."""
    cuts = np.asarray(starts)[1:] + overlap / 2
    return ~((lo[:, None] < cuts[None, :]) & (hi[:, None] > cuts[None, :])).any(axis=1)


def _free_intervals(lo: NDArray, hi: NDArray, start: float, end: float) -> NDArray[np.float64]:
    """The parts of ``(start, end)`` no interval ``[lo, hi]`` covers, shape (F, 2)."""
    order = np.argsort(lo)
    free, x = [], start
    for a, b in zip(lo[order], hi[order], strict=True):
        if a > x:
            free.append((x, min(a, end)))
        x = max(x, b)
    if x < end:
        free.append((x, end))
    return np.array([f for f in free if f[1] > f[0]], dtype=np.float64).reshape(-1, 2)


def _best_cut(free: NDArray, a: float, b: float, span: tuple[float, float]) -> float | None:
    """The point of ``[a, b]`` in a free interval farthest from the tags beside it (the
    span's own ends are not tags), or None when ``[a, b]`` holds no free point."""
    best, best_clear = None, -np.inf
    for f0, f1 in free:
        x0, x1 = max(f0, a), min(f1, b)
        if x0 > x1:
            continue
        t0 = -np.inf if f0 <= span[0] else f0  # a tag's edge on the left, if any
        t1 = np.inf if f1 >= span[1] else f1
        centre = (t0 + t1) / 2 if np.isfinite(t0 + t1) else (x0 if np.isinf(t0) else x1)
        x = float(np.clip(centre, x0, x1))
        clear = min(x - t0, t1 - x)
        if clear > best_clear:
            best, best_clear = x, clear
    return best


def _last_free(free: NDArray, a: float, b: float) -> float | None:
    """The largest free point in ``(a, b]``, None if there is none."""
    ok = free[(free[:, 1] > a) & (free[:, 0] <= b)]
    return float(min(ok[-1, 1], b)) if len(ok) else None


def _first_free(free: NDArray, a: float, b: float) -> float | None:
    """The smallest free point in ``[a, b)``, None if there is none."""
    ok = free[(free[:, 1] >= a) & (free[:, 0] < b)]
    return float(max(ok[0, 0], a)) if len(ok) else None


def _roll_columns(lo: NDArray, hi: NDArray, start: float, end: float, window: float,
                  overlap: float) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """Strips of a roll, each at most ``window`` wide, with every seam between tag columns.

    A roll's strips need not be equally wide, so the cut lines (the middles of the shared
    strips ``overlap`` wide) go into the gaps between the tags' x intervals ``[lo, hi]``:
    the fewest strips (the farthest gap reached from the left bounds each cut above, the
    same count packed from the right bounds it below), each cut then as far from the tags
    beside it as those bounds allow.

    Returns
    -------
    (starts, widths) of the strips' floor windows, or None when a seam cannot avoid a tag.
    """
    free = _free_intervals(lo, hi, start, end)
    first, step = window - overlap / 2, window - overlap
    upper: list[float] = []
    c = start
    while end - c > (first if upper else window) + 1e-12:
        nxt = _last_free(free, c + 1e-9, c + (step if upper else first))
        if nxt is None:
            return None
        upper.append(c := nxt)
    lower: list[float] = []
    c = end
    for k in range(len(upper)):
        nxt = _first_free(free, c - (first if k == 0 else step), c - 1e-9)
        if nxt is None:
            return None
        lower.append(c := nxt)
    lower.reverse()
    cuts: list[float] = []
    for i in range(len(upper)):
        top = min(upper[i], (cuts[-1] + step) if cuts else start + first)
        cut = _best_cut(free, lower[i], top, (start, end))
        cuts.append(upper[i] if cut is None else cut)
    starts = np.r_[start, np.asarray(cuts) - overlap / 2]
    ends = np.r_[np.asarray(cuts) + overlap / 2, end]
    return starts, ends - starts


def _uniform_tiling(span: tuple[float, float], window: float, overlap: float, lo: NDArray,
                    hi: NDArray) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Equal windows over ``span`` (:func:`_tile_axis`): (starts, widths)."""
    start, count, _ = _tile_axis(span[1] - span[0], window, overlap, lo - span[0], hi - span[0])
    starts = span[0] + start + (window - overlap) * np.arange(count)
    return starts, np.full(count, window)


def _axis_tiling(span: tuple[float, float], window: float, overlap: float, lo: NDArray,
                 hi: NDArray, vary: bool, least: float):
    """(starts, widths, clear) of one axis: equal windows, or on a roll (``vary``) strips of
    varying width with the seams between tag columns when that splits fewer tags (and every
    strip stays at least ``least`` wide)."""
    starts, widths = _uniform_tiling(span, window, overlap, lo, hi)
    clear = _clear_of_seams(lo, hi, starts, window, overlap)
    if vary and not clear.all():
        roll = _roll_columns(lo, hi, span[0], span[1], window, overlap)
        if roll is not None and len(roll[0]) <= len(starts) and roll[1].min() >= least:
            starts, widths = roll
            clear = _clear_of_seams(lo, hi, starts, window, overlap)
    return starts, widths, clear


def plan_pages(
    spec: GridSpec, paper: Paper, margin_m: float = 0.01, overlap_m: float = 0.01
) -> tuple[Page, ...]:
    """Tile the floor (the play area and every tag around it) over pages.

    Sheets: portrait or landscape, and where the tiling starts (it may start a little before
    the grid, on blank paper), are chosen for the fewest pages, then to keep the most tags
    clear of the seams. A roll's strips may differ in width (up to the roll's printable
    width), so their seams are put between tag columns (:func:`_roll_columns`). Tags that a
    seam crosses anyway are listed by :func:`split_tags`.

    Raises
    ------
    LayoutError
        When a page's floor window cannot hold one tag with its quiet zone, or is no larger
        than the overlap.
    """
    if margin_m < 0 or overlap_m < 0:
        raise LayoutError("margin and overlap must be >= 0")
    fam = get_family(spec.family)
    tag_m = max((t.size_m for t in spec.tags), default=0.0)
    footprint = tag_m * (1 + 2 * QUIET_BITS / fam.border_bits)
    boxes = _tag_boxes(spec)
    lo = np.minimum(0.0, boxes[:, 0].min(axis=0)) if len(boxes) else np.zeros(2)
    hi = np.maximum(spec.size_m, boxes[:, 1].max(axis=0)) if len(boxes) else np.full(2,
                                                                                   spec.size_m)
    if paper.length_m is None:
        sheets = [(paper.width_m, hi[1] - lo[1] + 2 * margin_m + LABEL_BAND_M)]
    else:
        sheets = [(paper.width_m, paper.length_m), (paper.length_m, paper.width_m)]
    least = max(footprint, SCALE_BAR_M)
    options = []
    for pw, ph in sheets:
        w, h = pw - 2 * margin_m, ph - 2 * margin_m - LABEL_BAND_M
        if min(w, h) < least - 1e-9 or min(w, h) <= overlap_m:
            continue
        xs = _axis_tiling((lo[0], hi[0]), w, overlap_m, boxes[:, 0, 0], boxes[:, 1, 0],
                          paper.length_m is None, least)
        ys = _axis_tiling((lo[1], hi[1]), h, overlap_m, boxes[:, 0, 1], boxes[:, 1, 1],
                          False, least)
        whole = int((xs[2] & ys[2]).sum())
        options.append(((len(xs[0]) * len(ys[0]), -whole, len(xs[0])), (pw, ph, xs, ys)))
    if not options:
        raise LayoutError(
            f"{paper.name} pages with {margin_m:g} m margins (floor window "
            f"{sheets[0][0] - 2 * margin_m:.3g} m wide) are smaller than one tag with its quiet "
            f"zone ({footprint:.3g} m) or the {SCALE_BAR_M * 100:g} cm scale bar, or no larger "
            f"than the {overlap_m:g} m overlap"
        )
    pw, ph, (x0s, ws, _), (y0s, hs, _) = min(options, key=lambda o: o[0])[1]
    rows, cols = len(y0s), len(x0s)
    return tuple(
        Page(r + 1, c + 1, rows, cols, pw, ph,
             (float(x0s[c]), float(y0s[r]), float(ws[c]), float(hs[r])),
             (margin_m, margin_m + LABEL_BAND_M), overlap_m)
        for r in range(rows) for c in range(cols)
    )


def split_tags(spec: GridSpec, pages: tuple[Page, ...]) -> list[int]:
    """Ids of the tags that a cut line (the seam between two trimmed sheets) crosses."""
    boxes = _tag_boxes(spec)
    cuts_x = np.array(sorted({x for p in pages for x in p.cut_lines_m()[0]}))
    cuts_y = np.array(sorted({y for p in pages for y in p.cut_lines_m()[1]}))

    def crossed(lo, hi, cuts):
        return ((lo[:, None] < cuts[None, :]) & (hi[:, None] > cuts[None, :])).any(axis=1)

    split = crossed(boxes[:, 0, 0], boxes[:, 1, 0], cuts_x) | crossed(
        boxes[:, 0, 1], boxes[:, 1, 1], cuts_y)
    return [t.id for t, bad in zip(spec.tags, split, strict=True) if bad]


def _strip_regions(pages: tuple[Page, ...]) -> list[tuple[float, float, float, float]]:
    """Each page's part of the floor between its cut lines (unbounded at the outer edges)."""
    regions = []
    for p in pages:
        x0, y0, w, h = p.window_m
        o = p.overlap_m / 2
        regions.append((x0 + o if p.col > 1 else -np.inf, x0 + w - o if p.col < p.cols else np.inf,
                        y0 + o if p.row > 1 else -np.inf, y0 + h - o if p.row < p.rows else np.inf))
    return regions


def page_of_tags(spec: GridSpec, pages: tuple[Page, ...]) -> NDArray[np.int64]:
    """Index (into ``pages``) of the page whose part of the floor between its cut lines holds
    each tag's centre: the sheet or strip a tag is printed on (a tag a seam crosses goes with
    one side)."""
    centres = np.array([t.centre_m for t in spec.tags]).reshape(-1, 2)
    regions = np.array(_strip_regions(pages))
    inside = ((centres[:, None, 0] >= regions[None, :, 0])
              & (centres[:, None, 0] < regions[None, :, 1])
              & (centres[:, None, 1] >= regions[None, :, 2])
              & (centres[:, None, 1] < regions[None, :, 3]))
    return np.argmax(inside, axis=1)
