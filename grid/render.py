"""The printable floor: ``grid.pdf`` at true scale over tiled pages, and ``overview.png``.

Page tiling
-----------
The floor ``[0, L]^2`` is cut into windows, one per page, of the page's printable area: the
paper less ``margin`` on every side and a label band of :data:`LABEL_BAND_M` at the bottom.
Neighbouring windows share a strip ``overlap`` wide. Page (row r, column c), counted from 1 at
the origin, shows the floor window ``x0 = (c - 1) * (w - overlap)``, ``y0 = (r - 1) * (h -
overlap)``; the tiling may start a little before the grid (on blank paper) when that keeps
more tags off the seams. Assembling: check the scale bar, trim each sheet along its dashed cut
lines (the middles of the strips it shares with its neighbours: only the sides that have a
neighbour), and butt the sheets together so that the halves of the alignment marks on the cut
lines meet; tape from behind. Every page carries its row, column and floor coordinates, and a
10 cm scale bar to check that the printer did not rescale (print at 100 %, "actual size").
Tags that a cut line crosses anyway are reported (:func:`split_tags`).

The figure of a page is built by :func:`page_figure` in paper metres, so the PDF and any raster
of the same figure (tests use Agg) have the floor at exactly the scale of :func:`floor_to_page_px`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.collections import PatchCollection, PolyCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle
from numpy.typing import ArrayLike, NDArray

from grid.errors import LayoutError
from grid.floor import INK_RGB, LINE_GREY, bit_runs, floor_texture
from hitme.fileio import atomic_path, check_writable
from hitme.gridfile import QUIET_BITS, GridSpec, get_family, save_grid
from hitme.tags import tag_bits

INCH_M = 0.0254
PAGE_SIZES_M = {"a4": (0.210, 0.297), "a3": (0.297, 0.420), "letter": (0.2159, 0.2794)}
LABEL_BAND_M = 0.016
"""Height of the band under each page's floor window holding its label and scale bar."""
SCALE_BAR_M = 0.10
MARK_M = 0.006
"""Half-length of an alignment mark's arms."""
_INK = tuple(v / 255 for v in INK_RGB)
_MARK_COLOUR = (0.85, 0.1, 0.1)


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


def floor_to_page_px(page: Page, points_m: ArrayLike, dpi: float) -> NDArray[np.float64]:
    """Floor points ``(..., 2)`` to pixels (OpenCV convention) of the page rendered at ``dpi``.

    Examples
    --------
    >>> from hitme.gridlayout import layout_grid
    >>> page = plan_pages(layout_grid(1.0, 10, 0.08), parse_paper("a4"))[0]
    >>> x0, y0 = page.window_m[:2]   # the window's corner, 1 cm + 1.6 cm from the sheet's corner
    >>> floor_to_page_px(page, [x0, y0], 254).round(3).tolist()   # 0.1 mm pixels
    [99.5, 2709.5]
    """
    p = np.asarray(points_m, dtype=np.float64)
    x0, y0 = page.window_m[:2]
    ox, oy = page.origin_on_paper_m
    scale = dpi / INCH_M
    u = (ox + p[..., 0] - x0) * scale - 0.5
    v = (page.paper_h_m - oy - (p[..., 1] - y0)) * scale - 0.5
    return np.stack([u, v], axis=-1)


def _tag_polygons(spec: GridSpec, window: tuple[float, float, float, float]):
    """Black runs of every tag that meets the window, as floor polygons, and quiet zones."""
    x0, y0, w, h = window
    inks, quiets = [], []
    for tag in spec.tags:
        c = tag.corners_m
        if c[:, 0].max() < x0 - 0.05 or c[:, 0].min() > x0 + w + 0.05:
            continue
        if c[:, 1].max() < y0 - 0.05 or c[:, 1].min() > y0 + h + 0.05:
            continue
        bits = tag_bits(spec.family, tag.id)
        b = bits.shape[0]
        ex, ey = (c[1] - c[0]) / b, (c[3] - c[0]) / b  # one bit along the columns and rows

        def at(a, r, c=c, ex=ex, ey=ey):
            return c[0] + a * ex + r * ey

        q = QUIET_BITS
        quiets.append([at(-q, -q), at(b + q, -q), at(b + q, b + q), at(-q, b + q)])
        for r, a, e in bit_runs(bits):
            inks.append([at(a, r), at(e, r), at(e, r + 1), at(a, r + 1)])
    return inks, quiets


def _line_rects(spec: GridSpec, window) -> list[Rectangle]:
    x0, y0, w, h = window
    lw = spec.line_width_m
    size = spec.size_m
    rects = []
    for k in range(spec.cells + 1):
        c = min(max(k * spec.cell_m, lw / 2), size - lw / 2)
        if x0 - lw <= c <= x0 + w + lw:
            rects.append(Rectangle((c - lw / 2, 0.0), lw, size))
        if y0 - lw <= c <= y0 + h + lw:
            rects.append(Rectangle((0.0, c - lw / 2), size, lw))
    return rects


def page_figure(spec: GridSpec, page: Page) -> Figure:
    """The page as a matplotlib figure at true scale (no pyplot, no global state)."""
    fig = Figure(figsize=(page.paper_w_m / INCH_M, page.paper_h_m / INCH_M))
    x0, y0, w, h = page.window_m
    ox, oy = page.origin_on_paper_m
    W, H = page.paper_w_m, page.paper_h_m  # noqa: N806 (paper width and height)
    ax = fig.add_axes((ox / W, oy / H, w / W, h / H))
    ax.set_xlim(x0, x0 + w)
    ax.set_ylim(y0, y0 + h)
    ax.set_axis_off()
    lines = PatchCollection(_line_rects(spec, page.window_m), facecolor=(LINE_GREY,) * 3,
                            edgecolor="none", linewidth=0, snap=False, zorder=1)
    ax.add_collection(lines)
    inks, quiets = _tag_polygons(spec, page.window_m)
    ax.add_collection(PolyCollection(quiets, facecolors="white", edgecolors="none",
                                     linewidths=0, snap=False, zorder=2))
    ax.add_collection(PolyCollection(inks, facecolors=[_INK], edgecolors="none",
                                     linewidths=0, snap=False, zorder=3))
    # cut lines, in the middle of the strips shared with the neighbours
    cut_x, cut_y = page.cut_lines_m()
    for cx in cut_x:
        ax.plot([cx, cx], [y0, y0 + h], color=(0.5, 0.5, 0.5), lw=0.4, ls=(0, (4, 4)), zorder=4)
    for cy in cut_y:
        ax.plot([x0, x0 + w], [cy, cy], color=(0.5, 0.5, 0.5), lw=0.4, ls=(0, (4, 4)), zorder=4)
    for mx, my in page.alignment_marks_m():
        ax.plot([mx - MARK_M, mx + MARK_M], [my, my], color=_MARK_COLOUR, lw=0.5, zorder=5)
        ax.plot([mx, mx], [my - MARK_M, my + MARK_M], color=_MARK_COLOUR, lw=0.5, zorder=5)
        ax.add_patch(Circle((mx, my), MARK_M / 2, fill=False, edgecolor=_MARK_COLOUR,
                            linewidth=0.5, zorder=5))
    # the label band: text and a 10 cm scale bar drawn in paper metres
    band = fig.add_axes((ox / W, (oy - LABEL_BAND_M) / H, w / W, LABEL_BAND_M / H))
    band.set_xlim(0, w)
    band.set_ylim(0, LABEL_BAND_M)
    band.set_axis_off()
    bar = SCALE_BAR_M
    ticks = np.arange(0, bar + 1e-9, 0.01)
    band.add_patch(Rectangle((0, 0.003), bar, 0.0015, facecolor="black", edgecolor="none"))
    band.vlines(ticks, 0.003, [0.007 if i % 5 == 0 else 0.0055 for i in range(len(ticks))],
                colors="black", linewidth=0.4)
    band.text(0, 0.0085, f"{bar * 100:g} cm: measure it (print at 100 %, actual size)",
              fontsize=5, va="bottom")
    band.text(w, 0.0085,
              f"page {page.label} (row {page.row}/{page.rows}, column {page.col}/{page.cols})",
              fontsize=7, ha="right", va="bottom", weight="bold")
    band.text(w, 0.001,
              f"floor x {x0:.3f}..{x0 + w:.3f} m, y {y0:.3f}..{y0 + h:.3f} m  |  "
              f"{spec.family}, {spec.size_m:g} m, {spec.cells} cells",
              fontsize=5, ha="right", va="bottom")
    return fig


def overview_figure(spec: GridSpec, pages: tuple[Page, ...], width_px: int = 1400) -> Figure:
    """The whole floor with page boundaries and tag ids (a seam crosses the orange ones)."""
    dpi = 100
    fig = Figure(figsize=(width_px / dpi, width_px / dpi), dpi=dpi)
    ax = fig.add_axes((0.04, 0.04, 0.92, 0.92))
    size = spec.size_m
    x_hi = max(size, *(p.window_m[0] + p.window_m[2] for p in pages))
    y_hi = max(size, *(p.window_m[1] + p.window_m[3] for p in pages))
    # the texture at the axes' own resolution, shown pixel for pixel
    texture, _ = floor_texture(spec, 0.92 * width_px / max(x_hi, y_hi))
    ax.imshow(texture, extent=(0, size, 0, size), interpolation="nearest")
    for page in pages:
        x0, y0, w, h = page.window_m
        ax.add_patch(Rectangle((x0, y0), w, h, fill=False, edgecolor=(0.1, 0.3, 0.9),
                               linewidth=0.8))
        ax.text(x0 + 0.01 * size, y0 + 0.01 * size, page.label, color=(0.1, 0.3, 0.9),
                fontsize=6)
    split = set(split_tags(spec, pages))
    for tag in spec.tags:
        cx, cy = tag.centre_m
        colour = (1.0, 0.5, 0.0) if tag.id in split else (0.9, 0.1, 0.1)
        ax.text(cx, cy, str(tag.id), color=colour, fontsize=7, ha="center",
                va="center", weight="bold",
                bbox={"facecolor": "white", "alpha": 0.7, "edgecolor": "none", "pad": 0.5})
    ax.plot([0], [0], marker="o", color=(0.9, 0.1, 0.1))
    ax.annotate("origin (robot)", (0, 0), xytext=(4, 4), textcoords="offset points",
                fontsize=7, color=(0.9, 0.1, 0.1))
    ax.set_xlim(min(0.0, *(p.window_m[0] for p in pages)), x_hi)
    ax.set_ylim(min(0.0, *(p.window_m[1] for p in pages)), y_hi)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{spec.size_m:g} m grid, {spec.cells} cells, {len(spec.tags)} {spec.family} "
                 f"tags, {len(pages)} pages, {len(split)} tags on a seam (orange)", fontsize=9)
    return fig


@dataclass(frozen=True)
class RenderResult:
    """What :func:`render_grid` wrote."""

    grid_json: Path
    pdf: Path
    overview: Path
    pages: tuple[Page, ...]
    split_tag_ids: tuple[int, ...]

    def summary(self) -> dict:
        first = self.pages[0]
        return {
            "grid_json": str(self.grid_json),
            "pdf": str(self.pdf),
            "overview": str(self.overview),
            "pages": len(self.pages),
            "rows": first.rows,
            "cols": first.cols,
            "paper_m": [first.paper_w_m, first.paper_h_m],
            "window_m": list(first.window_m[2:]),
            "split_tags": list(self.split_tag_ids),
        }


def render_grid(
    spec: GridSpec,
    outdir: str | os.PathLike,
    paper: Paper,
    margin_m: float = 0.01,
    overlap_m: float = 0.01,
    force: bool = False,
    wrap_pages: Callable[[Iterable[Page]], Iterable[Page]] | None = None,
) -> RenderResult:
    """Write ``grid.json``, ``grid.pdf`` and ``overview.png`` into ``outdir``.

    Everything is checked (layout, existing files) before anything is written; each file is
    written atomically.

    Raises
    ------
    LayoutError
        The page cannot hold a tag.
    OverwriteError
        An output exists and ``force`` is false.

    ``wrap_pages`` wraps the page loop (the command line passes a progress bar).
    """
    pages = plan_pages(spec, paper, margin_m, overlap_m)
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [check_writable(out / name, force) for name in ("grid.json", "grid.pdf",
                                                           "overview.png")]
    from matplotlib.backends.backend_pdf import PdfPages

    with atomic_path(paths[1]) as tmp:
        with PdfPages(tmp, metadata={"Title": f"hitme floor grid {spec.size_m:g} m"}) as pdf:
            for page in (wrap_pages or iter)(pages):
                pdf.savefig(page_figure(spec, page))
    with atomic_path(paths[2]) as tmp:
        overview_figure(spec, pages).savefig(tmp, format="png")
    save_grid(paths[0], spec)
    return RenderResult(paths[0], paths[1], paths[2], pages, tuple(split_tags(spec, pages)))

