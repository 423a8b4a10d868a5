"""``grid check``: validate a grid.json (hand-measured or rendered) and summarise its layout."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from hitme.cli import echo_json
from hitme.gridfile import GridSpec, load_grid


def layout_summary(spec: GridSpec) -> dict:
    """What a person checks of a grid: tags, their sizes, and where they lie."""
    ids, corners = spec.tag_corners_m()
    size = spec.size_m
    lo = corners.min(axis=1) if len(ids) else np.zeros((0, 2))
    hi = corners.max(axis=1) if len(ids) else np.zeros((0, 2))
    inside = ((lo >= 0) & (hi <= size)).all(axis=1)
    sides = np.array([t.size_m for t in spec.tags])
    return {
        "family": spec.family, "size_m": size, "cells": spec.cells, "tags": int(len(ids)),
        "tags_inside_play_area": int(inside.sum()),
        "tags_outside_play_area": [int(i) for i in ids[~inside]],
        "tag_side_m": [float(sides.min()), float(sides.max())] if len(sides) else None,
        "tags_extent_m": [lo.min(axis=0).tolist(), hi.max(axis=0).tolist()] if len(ids)
        else None,
    }


@click.command("check")
@click.argument("grid_path", metavar="GRID_JSON", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Machine-readable summary on stdout.")
def check(grid_path: Path, as_json: bool) -> None:
    """Validate a grid.json and summarise it (tags may lie outside the play area [0, L]^2).

    Refuses, with one line naming the file: overlapping tags, tags that are not squares,
    mirrored corner order, ids outside the family or repeated, and a grid in millimetres or
    centimetres.

    \b
    Example:
      grid check floor/grid.json
    """
    s = layout_summary(load_grid(grid_path))
    if as_json:
        echo_json(s)
        return
    lines = [f"{grid_path}: {s['tags']} {s['family']} tags, play area {s['size_m']:g} m x "
             f"{s['cells']} cells"]
    if s["tags"]:
        (x0, y0), (x1, y1) = s["tags_extent_m"]
        lines.append(f"  tag sides {s['tag_side_m'][0]:.4g}..{s['tag_side_m'][1]:.4g} m, tags "
                     f"span x {x0:.3f}..{x1:.3f} m, y {y0:.3f}..{y1:.3f} m")
        lines.append(f"  {s['tags_inside_play_area']} inside the play area, "
                     f"{len(s['tags_outside_play_area'])} outside or across its edge")
    click.echo("\n".join(lines))
