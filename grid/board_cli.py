"""``grid board``: the printable ChArUco calibration board (a command of the ``grid`` script)."""

from __future__ import annotations

import click

from grid.board import write_board_pdf
from hitme.charuco import BoardParam
from hitme.cli import echo_json


@click.command("board")
@click.option("--board", "board", type=BoardParam(), required=True,
              help="charuco:COLSxROWS:SQUARE_M:MARKER_M[:DICT], e.g. charuco:7x5:0.04:0.03.")
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True,
              help="The PDF to write.")
@click.option("--force", is_flag=True, help="Replace an existing output file.")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable summary on stdout.")
def board(board, output, force, as_json) -> None:
    """Write a ChArUco calibration board as a one-page PDF at true scale.

    Print it at 100 % (actual size), check the 10 cm bar with a ruler, glue it flat on a
    rigid board, then film it for `annotate calibrate` (docs/calibration.md).

    \b
    Example:
      grid board --board charuco:7x5:0.04:0.03 -o board.pdf
    """
    path = write_board_pdf(board, output, force)
    w, h = board.size_m
    summary = {"pdf": str(path), "board": board.text, "width_m": w, "height_m": h,
               "corners": len(board.corners_m())}
    if as_json:
        echo_json(summary)
    else:
        click.echo(f"{board.text}: {w * 100:g} x {h * 100:g} cm, {summary['corners']} corners\n"
                   f"  {path}")
