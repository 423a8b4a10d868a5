"""``annotate``: measure bounce points and times from overhead footage of the tag grid.

``annotate bounces`` parses its arguments, makes one call to
:func:`annotate.pipeline.annotate_bounces` and writes what it returns; ``annotate review`` makes
one call to :func:`annotate.review.run_review` the same way. No maths here.
"""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from annotate.calibrate_cli import calibrate
from annotate.review_decisions import DEFAULT_CLICK_SIGMA_M
from hitme.ballistics import DEFAULT_BALL_DIAMETER_M
from hitme.cli import (
    POSITIVE,
    RenamedOption,
    echo_json,
    main_exit,
    progress_wrapper,
    readout_option,
    to_stdout,
    warn,
)
from hitme.fileio import write_csv_atomic
from hitme.outputs import Outputs

BALL_COLOUR = click.option("--ball-colour", default="#e6c828", show_default=True,
                           help="The ball's colour as #rrggbb (sRGB).")
# The names of annotate.ball.CHROMA_SITINGS, spelled out: importing the detector (OpenCV,
# the ball model) would cost every command ~70 ms of start-up (a test holds them equal).
CHROMA_SITING = click.option(
    "--chroma-siting", type=click.Choice(["center", "left"]), default="center",
    show_default=True,
    help="Where the video's 4:2:0 chroma samples lie: at the centre of each 2x2 luma block "
    "(swscale, the simulator) or co-sited with the even luma columns (MPEG-2, H.264's "
    "default: ffprobe's chroma_location=left). Wrong, every ball centre is half a pixel off "
    "in u.")


def ball_cbcr(ball_colour: str) -> tuple[float, float]:
    """The (Cb, Cr) of ``--ball-colour`` (#rrggbb); a bad or grey colour is refused."""
    from annotate.colour import cbcr_from_rgb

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
    return cbcr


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
@click.option("--ball-diameter", type=POSITIVE, default=DEFAULT_BALL_DIAMETER_M, show_default=True,
              help="Ball diameter D, m (paper §4.1).")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="bounces.csv to write ('-': stdout).")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@click.option("--debug", "debug_dir", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="Write overlay PNGs and the per-frame detections here.")
@click.option("--save-camera", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also write the camera the bounces were measured with (intrinsics and "
              "pose; for annotate review --camera).")
@click.option("--force", is_flag=True, help="Replace an existing output file.")
@click.option("--merge", is_flag=True, help="Merge into an existing output file: keep its "
              "source=manual rows, replace its automatic ones.")
@click.option("--exposure-s", "exposure", cls=RenamedOption, old="--exposure", type=POSITIVE,
              default=None,
              help="Exposure time, s (default: measured from the motion blur).")
@click.option("--keyframe-every-s", "keyframe_every", cls=RenamedOption, old="--keyframe-every",
              type=POSITIVE, default=2.0, show_default=True,
              help="Re-detect the tags every this many seconds.")
@click.option("--max-drift-px", "max_drift", cls=RenamedOption, old="--max-drift", type=POSITIVE,
              default=1.5, show_default=True,
              help="Tag drift between keyframes, px, that means the camera moved.")
@click.option("--no-drag", is_flag=True, help="Drag-free flights (eq. 10 exactly).")
@BALL_COLOUR
@click.option("--readout", type=float, default=None, callback=readout_option,
              help="Rolling shutter readout, s: row v of a frame is exposed readout * v / H "
              "after its PTS (0: global shutter; default: the camera file's "
              "rolling_shutter_readout_s, else estimated from the footage).")
@click.option("--audio", type=click.Choice(["estimate-offset", "trust-sync", "off"]),
              default="estimate-offset", show_default=True,
              help="Refine bounce times by the impact sounds of the video's audio track, if any.")
@CHROMA_SITING
def bounces_cmd(video, grid_path, camera_path, ball_diameter, output, as_json, debug_dir,
                save_camera, force, merge, exposure, keyframe_every, max_drift, no_drag,
                ball_colour, readout, audio, chroma_siting) -> None:
    """Find every bounce of the ball in VIDEO: time, floor point and their error bars.

    \b
    Example:
      annotate bounces overhead.mp4 --grid grid.json --camera overhead_camera.yaml -o bounces.csv
    """
    from annotate.pipeline import AnnotateConfig, annotate_bounces

    cbcr = ball_cbcr(ball_colour)

    if force and merge:
        raise click.UsageError("--force and --merge exclude each other")
    piped = to_stdout(output, as_json)
    if piped and merge:
        raise click.UsageError("--merge needs -o to name the file to merge into, not -")
    with Outputs(force=force, inputs={"VIDEO": video, "--grid": grid_path,
                                      "--camera": camera_path}) as outputs:
        if debug_dir is not None:
            from annotate.debug import DEBUG_FILES

            outputs.folder(debug_dir, "--debug", names=DEBUG_FILES, empty=True)
        if not piped:
            outputs.file(output, "-o", replace=merge)
        if save_camera is not None:
            outputs.file(save_camera, "--save-camera")
        if merge and output.exists():
            from annotate.review import read_rejections
            from hitme.tables import load_bounces

            load_bounces(output, complete=True)  # before the video: a bad file fails now
            read_rejections(output)
        cfg = AnnotateConfig(video=video, grid=grid_path, camera=camera_path,
                             ball_diameter_m=ball_diameter, keyframe_every_s=keyframe_every,
                             max_drift_px=max_drift, exposure_s=exposure, fit_drag=not no_drag,
                             audio=audio, ball_cbcr=cbcr, readout_s=readout,
                             chroma_siting=chroma_siting)
        result = annotate_bounces(cfg, progress=progress_wrapper("frames", "frame"))
        if merge:
            from annotate.review import merge_automatic, rejections_path

            text, dropped = merge_automatic(result.bounces, output)
            if dropped:
                result.warnings.append(f"{dropped} automatic bounce(s) left out: rejected in "
                                       f"{rejections_path(output)}")
            outputs.write_bytes(output, text.encode("utf-8"))
        elif not piped:
            write_csv_atomic(outputs.stage(output), result.columns)
        if save_camera is not None:
            from hitme.camerafile import save_camera as write_camera

            write_camera(outputs.stage(save_camera), result.rectification.camera)
        if debug_dir is not None:
            from annotate.debug import write_debug

            write_debug(outputs, debug_dir, result)
    for w in result.warnings:
        warn("annotate", w)
    if piped:  # after every file is published: standard output holds the table
        write_csv_atomic("-", result.columns)
        return
    if as_json:
        echo_json(result.summary)
        return
    rect = result.summary["rectification"]
    bounces = result.summary["bounces"]
    click.echo(f"{len(bounces)} bounce(s) in {len(result.fits)} throw(s) -> {output}")
    click.echo(f"camera: {rect['method']}, {rect['tags']} tags, residual {rect['rms_px']:.2f} px "
               f"/ {rect['rms_mm']:.2f} mm, leave-one-tag-out "
               f"{rect['leave_one_tag_out_rms_mm'] or float('nan'):.2f} mm")
    ro, fl = result.summary["readout"], result.summary["flicker"]
    click.echo(f"readout: {1e3 * ro['readout_s']:.2f} ± {1e3 * ro['sigma_s']:.2f} ms "
               f"({ro['source']})")
    if fl["frequency_hz"] or fl["exposure_steps"]:
        light = (f"{fl['frequency_hz']:.0f} Hz flicker, depth {100 * fl['depth']:.1f} %"
                 + (f", bands every {fl['band_period_rows']:.1f} rows" if fl["bands"] else "")
                 if fl["frequency_hz"] else "no flicker")
        click.echo(f"light: {light}; {len(fl['exposure_steps'])} exposure step(s)")
    for r in bounces:
        click.echo(f"  throw {r['throw']} bounce {r['bounce']}: t = {r['t_s']:.4f} s "
                   f"(± {1e3 * r['sigma_t_s']:.1f} ms), x = {r['x_m']:.4f} m, "
                   f"y = {r['y_m']:.4f} m (± {1e3 * r['sigma_x_m']:.1f}, "
                   f"{1e3 * r['sigma_y_m']:.1f} mm)")


@cli.command("review")
@click.argument("bounces_path", metavar="BOUNCES", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--video", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="The overhead video the bounces were measured in (for the views, and the "
              "frame of a corrected time).")
@click.option("--grid", "grid_path", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="grid.json of the floor in the video.")
@click.option("--camera", "camera_path", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="Camera file with the intrinsics (best: the one annotate "
              "bounces --save-camera wrote).")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Reviewed bounces.csv to write (its rejections go beside it, in "
              "<name>.rejected.csv).")
@click.option("--sheet", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write a review sheet (PDF, one page per bounce) instead of opening a "
              "window.")
@click.option("--decisions", "decisions_path", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="Apply a decisions CSV (throw,bounce,action,t_s,x_m,y_m) "
              "instead of opening a window.")
@click.option("--save-decisions", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Window only: also write its decisions as a decisions CSV (written even "
              "when the window is closed without writing the table).")
@click.option("--only-flagged", is_flag=True,
              help="Window, page (--serve) or sheet: only the flagged bounces (low confidence or large "
              "error bars).")
@click.option("--ball-diameter", type=POSITIVE, default=DEFAULT_BALL_DIAMETER_M, show_default=True,
              help="Ball diameter D, m (the one annotate bounces used).")
@click.option("--click-sigma-m", "click_sigma", cls=RenamedOption, old="--click-sigma",
              type=POSITIVE, default=DEFAULT_CLICK_SIGMA_M, show_default=True,
              help="Error bar of a floor point placed by a person, m (per axis).")
@click.option("--serve", is_flag=True, help="Review in a web browser: serve the review as a "
              "local page (its URL, with a secret token, is printed); every decision is "
              "written to <output>.decisions.csv as it is made, and a review started again "
              "resumes from it.")
@click.option("--port", type=click.IntRange(0, 65535), default=8765, show_default=True,
              help="--serve: the port (0: any free one).")
@click.option("--host", default="127.0.0.1", show_default=True,
              help="--serve: the address to bind (loopback only, unless --allow-remote).")
@click.option("--allow-remote", is_flag=True, help="--serve: allow a --host other machines "
              "can reach (the token still guards the page; prefer ssh -L).")
@click.option("--force", is_flag=True, help="Replace existing output files.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@BALL_COLOUR
@CHROMA_SITING
def review_cmd(bounces_path, video, grid_path, camera_path, output, sheet, decisions_path,
               save_decisions, only_flagged, ball_diameter, click_sigma, serve, port, host,
               allow_remote, force, as_json, ball_colour, chroma_siting) -> None:
    """Review the bounces of BOUNCES by eye: keep, reject, move or add them.

    The second, semi-automatic half of the annotation. Four ways: a window (the default;
    needs a display), a page in a web browser (--serve), a PDF review sheet (--sheet), or a
    decisions CSV applied to the table (--decisions). Changed and added bounces become
    source=manual and rejections are kept in <output>.rejected.csv: annotate bounces --merge
    keeps both.

    \b
    Examples:
      annotate review bounces.csv --video overhead.mp4 --grid grid.json -o reviewed.csv
      annotate review bounces.csv --video overhead.mp4 --grid grid.json -o reviewed.csv --serve
      annotate review bounces.csv --video overhead.mp4 --grid grid.json --sheet review.pdf
      annotate review bounces.csv --decisions decisions.csv --video overhead.mp4 -o reviewed.csv
    """
    from annotate.ball import BallConfig
    from annotate.review import ReviewConfig, ReviewMode, rejections_path
    from annotate.review_server import ServeOptions
    from annotate.review_state import log_path

    mode = ReviewMode.SERVE if serve else ReviewMode.SHEET if sheet is not None else \
        ReviewMode.DECISIONS if decisions_path is not None else ReviewMode.WINDOW
    if sheet is not None and decisions_path is not None:
        raise click.UsageError("--sheet and --decisions exclude each other")
    not_here = {
        ReviewMode.SHEET: [("-o", output), ("--save-decisions", save_decisions)],
        ReviewMode.DECISIONS: [("--grid", grid_path), ("--camera", camera_path),
                               ("--only-flagged", only_flagged or None),
                               ("--save-decisions", save_decisions)],
        ReviewMode.WINDOW: [],
        ReviewMode.SERVE: [("--sheet", sheet), ("--decisions", decisions_path),
                           ("--save-decisions", save_decisions)],
    }[mode]
    for name, value in not_here:
        if value is not None:
            raise click.UsageError(f"{name} does not apply with --{mode.value}")
    if not serve and (port != 8765 or host != "127.0.0.1" or allow_remote):
        raise click.UsageError("--port, --host and --allow-remote apply only with --serve")
    ctx = click.get_current_context()
    given = [name for name, key in (("--ball-colour", "ball_colour"),
                                    ("--chroma-siting", "chroma_siting"))
             if ctx.get_parameter_source(key) is click.core.ParameterSource.COMMANDLINE]
    if not serve and given:
        # Only the served page detects the ball (its track: where an added bounce lies).
        verb = "apply" if len(given) > 1 else "applies"
        raise click.UsageError(f"{' and '.join(given)} {verb} only with --serve")
    if mode is not ReviewMode.DECISIONS and (video is None or grid_path is None):
        raise click.UsageError("the window, --serve and --sheet need --video and --grid")
    if mode is not ReviewMode.SHEET and output is None:
        raise click.UsageError("missing -o (the reviewed bounces.csv)")
    if sheet is not None and sheet.suffix.lower() != ".pdf":
        raise click.BadParameter(f"{sheet} must end in .pdf", param_hint="--sheet")
    ball = BallConfig(ball_cbcr=ball_cbcr(ball_colour), chroma_siting=chroma_siting)
    serve_options = None
    if serve:
        try:
            serve_options = ServeOptions(host, port, allow_remote)
        except ValueError as exc:
            raise click.UsageError(str(exc)) from None
    rejections_out = rejections_path(output) if output is not None else None
    log = log_path(output) if serve else None
    with Outputs(force=force, inputs={"BOUNCES": bounces_path, "--video": video,
                                      "--grid": grid_path, "--camera": camera_path,
                                      "--decisions": decisions_path}) as outputs:
        for option, p in (("-o", output), ("-o (its rejections)", rejections_out),
                          ("--sheet", sheet), ("--save-decisions", save_decisions)):
            if p is not None:
                outputs.file(p, option)
        if log is not None:
            outputs.claim(log, "--serve (its decisions log)")
        _review(outputs, ReviewConfig(
            bounces_path, mode, video=video, grid=grid_path, camera=camera_path,
            decisions=decisions_path, only_flagged=only_flagged, ball_diameter_m=ball_diameter,
            click_sigma_m=click_sigma, serve=serve_options, log=log,
            progress=progress_wrapper("frames", "frame"), ball=ball),
            output, rejections_out, sheet, save_decisions, host, as_json)


def _review(outputs: Outputs, config, output: Path | None, rejections_out: Path | None,
            sheet: Path | None, save_decisions: Path | None, host: str, as_json: bool) -> None:
    """Run the review and stage what it gives (``annotate review``'s second half)."""
    from annotate.review import ReviewMode, run_review

    mode, log = config.mode, config.log
    if mode is ReviewMode.WINDOW:
        _check_display()
    if mode is ReviewMode.SERVE and not is_loopback_host(host):
        warn("annotate", f"serving on {host}: other machines can reach the review page "
             "(the token in its URL still guards it)")
    result = run_review(config, on_warning=lambda w: warn("annotate", w),
                        on_ready=_announce(log, as_json))
    if result.nothing_to_review:
        click.echo("no bounce is flagged for review: nothing to do")
        return
    if mode is ReviewMode.SHEET:
        from annotate.review_sheet import write_sheet

        write_sheet(outputs.stage(sheet), result.data)
        outputs.commit()
        summary = {"sheet": str(sheet), **result.summary}
        if as_json:
            echo_json(summary)
        else:
            click.echo(f"review sheet of {summary['reviewed']} bounce(s) "
                       f"({summary['flagged']} flagged) -> {sheet}")
        return
    if mode is ReviewMode.SERVE and result.reviewed is None:
        warn("annotate", f"review stopped before finishing: its {len(result.decisions)} "
             f"decision(s) are in {log}; run the same command again to resume")
        return
    if mode is ReviewMode.WINDOW:
        decisions = result.decisions
        if save_decisions is not None and decisions:
            from annotate.review_decisions import decisions_table

            write_csv_atomic(outputs.stage(save_decisions), decisions_table(decisions))
        if result.reviewed is None:
            outputs.commit()
            kept = f"; its decisions are in {save_decisions}" if save_decisions and decisions \
                else f"; {len(decisions)} decision(s) discarded" if decisions else ""
            warn("annotate", f"review closed without writing (press w to write){kept}")
            return
    from hitme.tables import save_bounces

    save_bounces(outputs.stage(output), result.reviewed)
    if len(result.rejected) or rejections_out.exists():
        # A rejections file left by an earlier review of this output (replaced with --force)
        # must not outlive it: it is rewritten, empty if need be.
        write_csv_atomic(outputs.stage(rejections_out), result.rejected)
    outputs.commit()
    if result.lonely_throws:
        warn("annotate", f"throw(s) {', '.join(map(str, result.lonely_throws))} have a single "
             "bounce: no flight, estimate will not use them")
    summary = {**result.summary, "output": str(output),
               "rejections": str(rejections_out) if len(result.rejected) else None}
    if as_json:
        echo_json(summary)
    else:
        click.echo(f"{summary['bounces_out']} bounce(s) -> {output} ({summary['reject']} "
                   f"rejected, {summary['move']} moved, {summary['add']} added)")


def is_loopback_host(host: str) -> bool:
    from annotate.review_server import is_loopback

    return is_loopback(host)


def _announce(log: Path | None, to_stderr: bool):
    """``--serve``: print the page's URL (and what was resumed) as soon as it is known (on
    stderr with ``--json``, whose stdout is one document)."""
    def on_ready(url: str, resumed: int) -> None:
        if resumed:
            click.echo(f"resuming the review: {resumed} decision(s) from {log}", err=to_stderr)
        click.echo(f"review page (open it in a browser; Ctrl+C stops, nothing is lost): {url}",
                   err=to_stderr)
        click.echo(f"every decision is written to {log} as it is made", err=to_stderr)
        import sys

        (sys.stderr if to_stderr else sys.stdout).flush()

    return on_ready


def _check_display() -> None:
    """Refuse the window before any work when matplotlib has no interactive backend."""
    import matplotlib

    backend = matplotlib.get_backend().lower()
    if backend in {"agg", "pdf", "ps", "svg", "cairo", "template"} or backend.startswith(
            "module://matplotlib_inline"):
        raise click.UsageError(f"no interactive display (matplotlib backend {backend}): write "
                               "a review sheet with --sheet and apply corrections with "
                               "--decisions")


cli.add_command(calibrate)


def main() -> None:
    main_exit(cli, "annotate")
