"""``annotate calibrate``: the overhead camera's file from footage of a board (a command of
the ``annotate`` script)."""

from __future__ import annotations

from dataclasses import replace

import click

from hitme.calibration import MODELS
from hitme.charuco import BoardParam
from hitme.cli import PositiveInt, echo_json, readout_option, to_stdout, warn

NO_READOUT_WARNING = (
    "the camera file states no rolling-shutter readout, so annotate bounces will estimate it "
    "from the footage and widen the bounce times' sigma by what it cannot pin down; give "
    "--readout 0 for a global shutter, or the camera's readout in seconds")


@click.command("calibrate")
@click.argument("inputs", nargs=-1, required=True, metavar="VIDEO|IMAGES...",
                type=click.Path(dir_okay=False))
@click.option("--board", type=BoardParam(), default=None,
              help="A ChArUco board: charuco:COLSxROWS:SQUARE_M:MARKER_M[:DICT].")
@click.option("--grid", "grid_path", type=click.Path(dir_okay=False), default=None,
              help="The tag grid's grid.json (its pages held at many angles).")
@click.option("--model", type=click.Choice(list(MODELS)), default="pinhole5", show_default=True,
              help="Pinhole lens with 5, 8 or 14 distortion coefficients, or OpenCV's fisheye "
                   "lens (k1..k4, for lenses wider than ~120 deg).")
@click.option("--every", type=PositiveInt(1), default=1, show_default=True,
              help="Search every N-th frame of a video.")
@click.option("--max-views", type=PositiveInt(3), default=40, show_default=True,
              help="Keep at most this many well-spread views.")
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True,
              help="The camera file to write ('-': stdout).")
@click.option("--readout", type=float, default=None, callback=readout_option,
              help="The camera's rolling-shutter readout, s (0: a global shutter), written to "
                   "the file as rolling_shutter_readout_s; a board does not measure it.")
@click.option("--force", is_flag=True, help="Replace an existing output file.")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable summary on stdout.")
def calibrate(inputs, board, grid_path, model, every, max_views, readout, output, force,
              as_json) -> None:
    """Calibrate a camera from a video or images of a board held at many angles.

    Prints every parameter with its σ, every view's reprojection error and the views dropped
    as outliers; refuses views that all face the camera the same way (the focal length is
    then undetermined). See docs/calibration.md.

    \b
    Examples:
      annotate calibrate board.mp4 --board charuco:7x5:0.04:0.03 --every 3 --readout 0 -o overhead.yaml
      annotate calibrate page*.png --grid grid.json --model pinhole8 -o overhead.yaml
      annotate calibrate board.mp4 --board charuco:9x6:0.04:0.03 --model fisheye -o fish.yaml
    """
    from annotate.calibrate import calibrate_footage, charuco_finder, grid_finder
    from hitme.calibration import calibration_lines, calibration_notes
    from hitme.camerafile import save_camera
    from hitme.outputs import Outputs

    if (board is None) == (grid_path is None):
        raise click.UsageError("give exactly one of --board and --grid")
    if readout is not None:
        readout_option(None, None, readout, _frame_interval_s(inputs))
    piped = to_stdout(output, as_json)
    with Outputs(force=force, inputs={"INPUTS": inputs, "--grid": grid_path}) as outputs:
        dest = output if piped else outputs.file(output, "-o")
        find = charuco_finder(board) if board is not None else grid_finder(grid_path)
        res = calibrate_footage(inputs, find, model, every, max_views)
        cal = res.calibration
        if readout is not None:
            cal = replace(cal, camera=replace(cal.camera, rolling_shutter_readout_s=readout))
        if not piped:
            save_camera(outputs.stage(dest), cal.camera, calibration_notes(cal))
    if piped:  # after every file is published: standard output holds the camera file
        save_camera("-", cal.camera, calibration_notes(cal))
    for line in (*cal.warnings, *(() if readout is not None else (NO_READOUT_WARNING,))):
        warn("annotate calibrate", line)
    if as_json:
        echo_json({**cal.to_dict(res.labels), "searched": res.searched, "found": res.found,
                   "camera_file": str(dest)})
        return
    click.echo(f"board found in {res.found} of {res.searched} frames, {len(res.labels)} "
               f"well-spread views used", err=piped)
    click.echo("\n".join(calibration_lines(cal, res.labels)), err=piped)
    click.echo(f"  {dest}", err=piped)


def _frame_interval_s(inputs) -> float:
    """The video's frame interval (its nominal rate, read from the container without
    decoding), the longest readout it can have; 1 s for images."""
    from hitme.video import is_video_path, open_video

    if len(inputs) == 1 and is_video_path(inputs[0]):
        with open_video(inputs[0]) as container:
            rate = container.streams.video[0].average_rate
        if rate:
            return 1.0 / float(rate)
    return 1.0
