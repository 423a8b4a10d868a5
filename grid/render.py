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

import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.collections import PatchCollection, PolyCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle
from numpy.typing import ArrayLike, NDArray

from grid.floor import INK_RGB, LINE_GREY, bit_runs, floor_texture
from grid.tiling import (  # noqa: F401 - re-exported: grid.render is where callers look
    INCH_M,
    LABEL_BAND_M,
    PAGE_SIZES_M,
    SCALE_BAR_M,
    Page,
    Paper,
    page_of_tags,
    parse_paper,
    plan_pages,
    split_tags,
)
from hitme.gridfile import QUIET_BITS, GridSpec, save_grid
from hitme.outputs import Outputs
from hitme.tags import tag_bits

MARK_M = 0.006
"""Half-length of an alignment mark's arms."""
_INK = tuple(v / 255 for v in INK_RGB)
_MARK_COLOUR = (0.85, 0.1, 0.1)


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
    names = ("grid.json", "grid.pdf", "overview.png")
    from matplotlib.backends.backend_pdf import PdfPages

    with Outputs(force=force) as outputs:  # all three or none; a new folder is removed again
        out = outputs.folder(outdir, "-o", names=names)
        paths = [out / name for name in names]
        with PdfPages(outputs.stage(paths[1]),
                      metadata={"Title": f"hitme floor grid {spec.size_m:g} m"}) as pdf:
            for page in (wrap_pages or iter)(pages):
                pdf.savefig(page_figure(spec, page))
        overview_figure(spec, pages).savefig(outputs.stage(paths[2]), format="png")
        save_grid(outputs.stage(paths[0]), spec)
    return RenderResult(paths[0], paths[1], paths[2], pages, tuple(split_tags(spec, pages)))

