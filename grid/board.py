"""The printable ChArUco calibration board: one PDF page at true scale.

The board is drawn as an image of one pixel per marker bit (nearest-neighbour, so the PDF
viewer and the printer keep every edge sharp) placed at its size in metres, with a 10 cm
scale bar to check the print with a ruler and the board's specification to type on the
command line (``annotate calibrate --board ...``).
"""

from __future__ import annotations

import os
from pathlib import Path

from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from grid.render import INCH_M, SCALE_BAR_M
from hitme.charuco import CharucoBoard
from hitme.outputs import Outputs

BOARD_MARGIN_M = 0.015
LABEL_M = 0.02


def _px_per_square(board: CharucoBoard) -> int:
    """Pixels a square such that a marker bit is a whole number of pixels (OpenCV draws each
    marker with its bits plus a one-bit border)."""
    bits = board.cv_board.getDictionary().markerSize + 2
    return int(max(1, round(board.square_m / board.marker_m * bits)) * 8)


def board_figure(board: CharucoBoard) -> Figure:
    """The board on a page of its size plus margins, as a figure at true scale."""
    w, h = board.size_m
    pw, ph = w + 2 * BOARD_MARGIN_M, h + 2 * BOARD_MARGIN_M + LABEL_M
    fig = Figure(figsize=(pw / INCH_M, ph / INCH_M))
    ax = fig.add_axes((BOARD_MARGIN_M / pw, (BOARD_MARGIN_M + LABEL_M) / ph, w / pw, h / ph))
    ax.imshow(board.image(_px_per_square(board)), cmap="gray", vmin=0, vmax=255,
              interpolation="nearest", extent=(0, w, h, 0))
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)
    ax.set_axis_off()
    band = fig.add_axes((BOARD_MARGIN_M / pw, BOARD_MARGIN_M / ph, w / pw, LABEL_M / ph))
    band.set_xlim(0, w)
    band.set_ylim(0, LABEL_M)
    band.set_axis_off()
    bar = min(SCALE_BAR_M, w)
    band.add_patch(Rectangle((0, 0.004), bar, 0.0015, facecolor="black", edgecolor="none"))
    band.text(0, 0.008, f"{bar * 100:g} cm: measure it (print at 100 %, actual size)",
              fontsize=5, va="bottom")
    band.text(w, 0.008, f"--board {board.text}", fontsize=6, ha="right", va="bottom",
              family="monospace")
    band.text(w, 0.001, f"square {board.square_m * 1000:g} mm, marker {board.marker_m * 1000:g} "
              "mm: glue it flat on a rigid board", fontsize=5, ha="right", va="bottom")
    return fig


def write_board_pdf(board: CharucoBoard, path: str | os.PathLike, force: bool = False) -> Path:
    """Write the board's PDF (refusing to overwrite unless ``force``), all or nothing
    (:class:`hitme.outputs.Outputs`)."""
    with Outputs(force=force) as outputs:
        dest = outputs.file(path, "-o")
        board_figure(board).savefig(outputs.stage(dest), format="pdf",
                                    metadata={"Title": board.text})
    return dest
