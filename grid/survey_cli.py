"""``grid survey``: where the tags of a laid grid really lie, from overhead footage."""

from __future__ import annotations

import math
from pathlib import Path

import click
import numpy as np

from grid.survey import SurveyResult, parse_tape, survey_grid
from grid.survey_views import views_from_images, views_from_video
from grid.tiling import page_of_tags, parse_paper, plan_pages
from hitme.camerafile import load_camera
from hitme.cli import POSITIVE, PositiveInt, echo_json, warn
from hitme.fileio import check_figure_path
from hitme.gridfile import GridSpec, load_grid, save_grid
from hitme.outputs import Outputs
from hitme.video import is_video_path


def _strip_rows(groups: dict[int, str], result: SurveyResult) -> list[dict]:
    """Per strip (or sheet) of :func:`_print_groups`, in the order of the grid's tags: its
    tags' mean displacement and the largest."""
    rows = []
    for label in dict.fromkeys(groups.values()):
        sel = np.array([groups[int(i)] == label for i in result.ids], dtype=bool)
        if not sel.any():
            continue
        d = 1e3 * result.displacement_m[sel]
        rows.append({"strip": label, "tags": int(sel.sum()),
                     "mean_mm": d.mean(axis=0).tolist(),
                     "max_mm": float(np.linalg.norm(d, axis=1).max()),
                     "turn_deg": float(np.degrees(result.offsets[sel, 2]).mean())})
    return rows


def _check_sheet_options(paper: str, free_tags: bool) -> None:
    """Refuse a ``--paper`` that is no paper, and ``--sheet-sigma-mm`` given with
    ``--free-tags`` (it would be dropped without a word)."""
    try:
        parse_paper(paper)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--paper") from None
    source = click.get_current_context().get_parameter_source("sheet_sigma_mm")
    if free_tags and source is click.core.ParameterSource.COMMANDLINE:
        raise click.BadParameter("has no effect with --free-tags (every tag on its own)",
                                 param_hint="--sheet-sigma-mm")


def _print_groups(spec: GridSpec, paper: str) -> dict[int, str]:
    """Tag id to the strip or page of ``paper`` it is printed on."""
    pages = plan_pages(spec, parse_paper(paper))
    return {t.id: pages[o].label for t, o in zip(spec.tags, page_of_tags(spec, pages),
                                                 strict=True)}


SHEET_ALARM = 3.0
"""Tags held to their sheets that lie on average more than this many ``--sheet-sigma-mm``
from where their sheets put them were not printed or laid as ``--paper`` says: a warning.
Measured on the simulated hand-laid floors: 0.04-0.06 mm with the paper they were printed
on (0.1 mm allowed), 0.5-1.3 mm with a roll 0.61 m or 1.5 m wide instead."""


def _sheet_warnings(result: SurveyResult, paper: str, sheet_sigma_mm: float | None) -> list[str]:
    """The warning that the tags do not lie as strips or pages of ``paper`` would put them."""
    if sheet_sigma_mm is None or result.sheet_rms_m is None:
        return []
    rms_mm = 1e3 * result.sheet_rms_m
    if rms_mm <= SHEET_ALARM * sheet_sigma_mm:
        return []
    return [f"the tags lie {rms_mm:.2f} mm RMS from where their strips or pages of --paper "
            f"{paper} put them (--sheet-sigma-mm {sheet_sigma_mm:g}): was it printed on other "
            f"paper (--paper) or laid tag by tag (--free-tags)? Its positions and sigmas hold "
            f"only for the strips or pages of --paper"]


def _record(result: SurveyResult, grid_path, tapes, paper: str, sheet_sigma_mm: float | None,
            warnings: list[str]) -> dict:
    """The grid_laid.json's top-level ``survey`` record (docs/formats.md)."""
    return {"nominal_grid": str(grid_path), "views": result.n_views, "corners": result.n_corners,
            "rms_px": result.rms_px, "scale": result.scale, "sigma_scale": result.sigma_scale,
            "tapes": [[t.a, t.b, t.metres] for t in tapes],
            "gauge": "similarity, least squares to grid.json's tag centres",
            "paper": paper, "sheet_sigma_mm": sheet_sigma_mm,
            "sheet_rms_mm": None if result.sheet_rms_m is None else 1e3 * result.sheet_rms_m,
            "warnings": warnings}


def _tag_rows(result: SurveyResult) -> list[dict]:
    return [{"id": int(i), "dx_mm": 1e3 * d[0], "dy_mm": 1e3 * d[1],
             "mm": 1e3 * float(np.hypot(*d)), "sigma_mm": 1e3 * float(np.hypot(*s)),
             "turn_deg": math.degrees(t)}
            for i, d, s, t in zip(result.ids, result.displacement_m, result.sigma_m,
                                  result.offsets[:, 2], strict=True)]


def _table(tags: list[dict], strips: list[dict], threshold: float, result: SurveyResult) -> str:
    off = [t for t in tags if t["mm"] > threshold]
    lines = [f"{len(result.ids)} tags surveyed from {result.n_views} views "
             f"({result.n_corners} corners, residual {result.rms_px:.3f} px, scale "
             f"{result.scale:.5f} ± {result.sigma_scale:.5f})",
             f"{len(off)} tag(s) off by more than {threshold:g} mm:"]
    if off:
        lines.append("   tag    dx mm    dy mm     |d| mm   sigma mm   turn deg")
        lines += [f"  {t['id']:4d} {t['dx_mm']:+8.2f} {t['dy_mm']:+8.2f} {t['mm']:10.2f} "
                  f"{t['sigma_mm']:10.2f} {t['turn_deg']:+10.3f}"
                  for t in sorted(off, key=lambda t: -t["mm"])]
    bad = [s for s in strips if math.hypot(*s["mean_mm"]) > threshold]
    lines.append(f"{len(bad)} strip(s) or page(s) off by more than {threshold:g} mm on average:")
    lines += [f"  {s['strip']:>6}  {s['tags']:3d} tags  mean {s['mean_mm'][0]:+.2f}, "
              f"{s['mean_mm'][1]:+.2f} mm, largest {s['max_mm']:.2f} mm, turn "
              f"{s['turn_deg']:+.3f} deg" for s in bad]
    return "\n".join(lines)


def _plot(path: Path, fmt: str, spec: GridSpec, result: SurveyResult, magnify: float) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 7))
    ax = fig.add_subplot(1, 1, 1)
    ids, corners = spec.tag_corners_m()
    for c in corners:
        ax.fill(c[:, 0], c[:, 1], facecolor="none", edgecolor=(0.6, 0.6, 0.6), lw=0.6)
    centres = np.array([spec.tag(int(i)).centre_m for i in result.ids]).reshape(-1, 2)
    d = result.displacement_m * magnify
    ax.quiver(centres[:, 0], centres[:, 1], d[:, 0], d[:, 1], angles="xy", scale_units="xy",
              scale=1.0, color=(0.85, 0.2, 0.1), width=0.004)
    ax.plot([0, spec.size_m, spec.size_m, 0, 0], [0, 0, spec.size_m, spec.size_m, 0],
            color=(0.2, 0.2, 0.2), lw=0.8)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"grid as laid: displacement from grid.json, arrows x {magnify:g} "
                 f"(1 mm = {magnify:g} mm)", fontsize=9)
    fig.savefig(path, format=fmt, dpi=120)


@click.command("survey")
@click.argument("inputs", nargs=-1, required=True, metavar="VIDEO|IMAGES...",
                type=click.Path(dir_okay=False, path_type=Path))
@click.option("--grid", "grid_path", required=True,
              type=click.Path(dir_okay=False, path_type=Path), help="The nominal grid.json.")
@click.option("--camera", "camera_path", required=True,
              type=click.Path(dir_okay=False, path_type=Path),
              help="Calibrated camera file of the footage (intrinsics, distortion).")
@click.option("--tape", "tapes", multiple=True, metavar="ID_A,ID_B,METRES",
              help="A tape-measured distance between two tags' centres (repeatable); "
                   "fixes the layout's scale.")
@click.option("--tape-sigma", type=POSITIVE, default=0.001, show_default=True,
              help="Sigma of the tape measures, metres.")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="grid.json of the grid as laid (grid_laid.json).")
@click.option("--plot", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Arrows of each tag's displacement, magnified, over the layout (PNG/PDF).")
@click.option("--threshold-mm", type=POSITIVE, default=1.0, show_default=True,
              help="List tags and strips off by more than this.")
@click.option("--paper", default="roll:0.914", show_default=True,
              help="How the grid was printed: each strip or page's print scale (paper "
                   "stretch) is fitted, and the table groups tags by it.")
@click.option("--sheet-sigma-mm", type=POSITIVE, default=0.1, show_default=True,
              help="How far (sigma) a tag may lie from where its strip or page, laid as one "
                   "piece (shift, turn, stretch), puts it.")
@click.option("--free-tags", is_flag=True,
              help="Every tag on its own (tags cut out and laid one by one), not held to its "
                   "strip or page.")
@click.option("--every", type=POSITIVE, default=0.5, show_default=True,
              help="One view every so many seconds of the video.")
@click.option("--max-views", type=PositiveInt(1), default=30, show_default=True,
              help="At most this many views of a video, spread over it.")
@click.option("--magnify", type=POSITIVE, default=100.0, show_default=True,
              help="Arrow magnification of the plot.")
@click.option("--force", is_flag=True, help="Replace existing outputs.")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable summary on stdout.")
def survey(inputs, grid_path, camera_path, tapes, tape_sigma, output, plot, threshold_mm, paper,
           sheet_sigma_mm, free_tags, every, max_views, magnify, force, as_json) -> None:
    """Measure where every tag of a laid grid lies, from overhead footage or images.

    A bundle adjustment over the views (camera poses) and a planar offset and turn of every
    tag, with the calibrated camera and the tags' printed size, gauge-fixed to grid.json by
    least squares (no net shift or turn); writes a grid.json of the grid as laid, each tag
    with its displacement and sigma. Annotate with it instead of the nominal grid.json.

    \b
    Examples:
      grid survey overhead.mp4 --grid grid.json --camera cam.yaml -o grid_laid.json
      grid survey views/*.png --grid grid.json --camera cam.yaml --tape 0,47,3.8184 \\
          -o grid_laid.json --plot survey.png
    """
    try:
        parsed = tuple(parse_tape(t) for t in tapes)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--tape") from None
    _check_sheet_options(paper, free_tags)
    with Outputs(force=force, inputs={"VIDEO|IMAGES": inputs, "--grid": grid_path,
                                      "--camera": camera_path}) as outputs:
        outputs.file(output, "-o")
        if plot is not None:
            outputs.file(check_figure_path(plot, force), "--plot")
        spec = load_grid(grid_path)
        camera = load_camera(camera_path)
        video = len(inputs) == 1 and is_video_path(inputs[0])
        source = str(inputs[0]) if video else f"{len(inputs)} image(s)"
        if video:
            views, w, h = views_from_video(str(inputs[0]), spec, every, max_views)
        else:
            views, w, h = views_from_images([str(p) for p in inputs], spec)
        camera.check_image_size(w, h)
        groups = _print_groups(spec, paper)
        result = survey_grid(spec, camera, views, parsed, tape_sigma, source, str(grid_path),
                             print_groups=groups,
                             sheet_sigma_m=None if free_tags else 1e-3 * sheet_sigma_mm)
        laid, held = result.laid, None if free_tags else sheet_sigma_mm
        warnings = _sheet_warnings(result, paper, held)
        laid.extra["survey"] = _record(result, grid_path, parsed, paper, held, warnings)
        tags, strips = _tag_rows(result), _strip_rows(groups, result)
        if plot is not None:
            _plot(outputs.stage(plot), plot.suffix.lstrip(".") or "png", spec, result, magnify)
        save_grid(outputs.stage(output), laid)
    for w in warnings:
        warn("grid survey", w)
    if as_json:
        echo_json({"output": str(output), "views": result.n_views, "tags": len(result.ids),
                   "rms_px": result.rms_px, "scale": result.scale,
                   "sigma_scale": result.sigma_scale, "threshold_mm": threshold_mm,
                   "sheet_sigma_mm": held,
                   "sheet_rms_mm": laid.extra["survey"]["sheet_rms_mm"], "warnings": warnings,
                   "tags_off": [t for t in tags if t["mm"] > threshold_mm],
                   "strips": strips, "all_tags": tags})
        return
    click.echo(_table(tags, strips, threshold_mm, result) + f"\n  {output}"
               + (f"\n  {plot}" if plot is not None else ""))
