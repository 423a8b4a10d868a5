"""``annotate``: measure bounce points and times from overhead footage of the tag grid.

The command parses its arguments, makes one call to :func:`annotate.pipeline.annotate_bounces`
and writes what it returns; no maths here.
"""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from hitme.cli import POSITIVE, echo_json, main_exit, warn
from hitme.fileio import check_writable, write_csv_atomic


@click.group()
def cli() -> None:
    """Annotate overhead footage of the experiment grid."""


@cli.command("bounces")
@click.argument("video", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--grid", "grid_path", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="grid.json of the floor in the video.")
@click.option("--camera", "camera_path", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="Camera file (OpenCV YAML) with the intrinsics; without it "
              "they are calibrated from the tags.")
@click.option("--ball-diameter", type=POSITIVE, default=0.17, show_default=True,
              help="Ball diameter D, m (paper §4.1: 0.17).")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="bounces.csv to write.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@click.option("--debug", "debug_dir", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="Write overlay PNGs and the per-frame detections here.")
@click.option("--force", is_flag=True, help="Replace an existing output file.")
@click.option("--merge", is_flag=True, help="Merge into an existing output file: keep its "
              "source=manual rows, replace its automatic ones.")
@click.option("--exposure", type=POSITIVE, default=None,
              help="Exposure time, s (default: measured from the motion blur).")
@click.option("--keyframe-every", type=POSITIVE, default=2.0, show_default=True,
              help="Re-detect the tags every this many seconds.")
@click.option("--max-drift", type=POSITIVE, default=1.5, show_default=True,
              help="Tag drift between keyframes, px, that means the camera moved.")
@click.option("--no-drag", is_flag=True, help="Drag-free flights (eq. 10 exactly).")
@click.option("--ball-colour", default="#e6c828", show_default=True,
              help="The ball's colour as #rrggbb (sRGB).")
@click.option("--audio", type=click.Choice(["estimate-offset", "trust-sync", "off"]),
              default="estimate-offset", show_default=True,
              help="Refine bounce times by the impact sounds of the video's audio track, if any.")
def bounces_cmd(video, grid_path, camera_path, ball_diameter, output, as_json, debug_dir, force,
                merge, exposure, keyframe_every, max_drift, no_drag, ball_colour, audio) -> None:
    """Find every bounce of the ball in VIDEO: time, floor point and their error bars.

    \b
    Example:
      annotate bounces overhead.mp4 --grid grid.json --camera overhead_camera.yaml -o bounces.csv
    """
    from annotate.ball import cbcr_from_rgb
    from annotate.pipeline import AnnotateConfig, annotate_bounces, merge_with_existing

    text = ball_colour.lstrip("#")
    try:
        rgb = tuple(int(text[i:i + 2], 16) for i in (0, 2, 4)) if len(text) == 6 else None
    except ValueError:
        rgb = None
    if rgb is None:
        raise click.BadParameter(f"{ball_colour!r} is not a #rrggbb colour", param_hint="--ball-colour")
    cbcr = cbcr_from_rgb(*rgb)
    if np.hypot(cbcr[0] - 128, cbcr[1] - 128) < 10:
        raise click.BadParameter("a grey ball cannot be told from the floor by its colour",
                                 param_hint="--ball-colour")

    if force and merge:
        raise click.UsageError("--force and --merge exclude each other")
    check_writable(output, force=force or merge)
    if debug_dir is not None and debug_dir.exists() and any(debug_dir.iterdir()) and not force:
        raise click.UsageError(f"--debug folder {debug_dir} is not empty (pass --force)")
    cfg = AnnotateConfig(video=video, grid=grid_path, camera=camera_path, diameter_m=ball_diameter,
                         keyframe_every_s=keyframe_every, max_drift_px=max_drift,
                         exposure_s=exposure, fit_drag=not no_drag, audio=audio,
                         ball_cbcr=cbcr)
    result = annotate_bounces(cfg)
    table = merge_with_existing(result.bounces, output) if merge else result.columns
    write_csv_atomic(output, table)
    if debug_dir is not None:
        from annotate.debug import write_debug

        write_debug(debug_dir, result)
    for w in result.warnings:
        warn("annotate", w)
    if as_json:
        echo_json(result.summary)
        return
    rect = result.summary["rectification"]
    bounces = result.summary["bounces"]
    click.echo(f"{len(bounces)} bounce(s) in {len(result.fits)} throw(s) -> {output}")
    click.echo(f"camera: {rect['method']}, {rect['tags']} tags, residual {rect['rms_px']:.2f} px "
               f"/ {rect['rms_mm']:.2f} mm, leave-one-tag-out "
               f"{rect['leave_one_tag_out_rms_mm'] or float('nan'):.2f} mm")
    for r in bounces:
        click.echo(f"  throw {r['throw']} bounce {r['bounce']}: t = {r['t_s']:.4f} s "
                   f"(± {1e3 * r['sigma_t_s']:.1f} ms), x = {r['x_m']:.4f} m, "
                   f"y = {r['y_m']:.4f} m (± {1e3 * r['sigma_x_m']:.1f}, "
                   f"{1e3 * r['sigma_y_m']:.1f} mm)")


def main() -> None:
    main_exit(cli, "annotate")
