"""``track``: the paper's monocular ball tracker (§1) — thin command-line edge.

Every command parses its options, builds a config, makes one library call and writes what it
returns. Errors the user can fix are one line on stderr and exit 2 (:func:`hitme.cli.run`).
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import click
import cv2
import numpy as np

from hitme.ballistics import DEFAULT_BALL_DIAMETER_M
from hitme.cli import (
    FINITE,
    POSITIVE,
    PositiveInt,
    RenamedOption,
    echo_json,
    main_exit,
    progress_wrapper,
    to_stdout,
    warn,
)
from hitme.fileio import write_csv_atomic
from hitme.outputs import Outputs
from track.errors import CalibrationError, TrackError
from track.pinhole import PositionModel

DEFAULT_HISTOGRAM = Path(str(resources.files("track") / "data" / "yellow_ball.npz"))
"""The colour model shipped with the package (trained on simulated footage; track/data/README.md)."""
"""The histogram shipped with the project: the yellow 17 cm ball (``docs/track.md``)."""


def _read_image(path: str, flags: int = cv2.IMREAD_COLOR) -> np.ndarray:
    # Checked first: cv2.imread prints its own warning line for a missing file.
    if not Path(path).is_file():
        raise TrackError("no such image file", path)
    img = cv2.imdecode(np.fromfile(path, dtype=np.uint8), flags)
    if img is None:
        raise TrackError("not a readable image", path)
    return img


@click.group()
def cli() -> None:
    """The paper's monocular ball tracker: calibrate, train the colour model, track.

    \b
    Example:
      track train-histogram ball*.png --masks mask*.png -o ball.npz
      track run webcam.mp4 --camera webcam_camera.yaml --histogram ball.npz -o run.csv
    """


# --------------------------------------------------------------------------- calibrate


@cli.group()
def calibrate() -> None:
    """Focal length or the full camera model (§1.2.1, eqs. 4-8).

    \b
    Example:
      track calibrate ball ball_at_1m.png --depth-m 1.0 -o camera.yaml
      track calibrate chessboard board*.png --pattern 9x6 --square-m 0.025 -o camera.yaml
    """


def _camera_outputs(output: str | None, force: bool, inputs: dict,
                    as_json: bool = False) -> Outputs:
    """The outputs of a calibration: the camera file ``-o``, when given (``-``: stdout)."""
    outputs = Outputs(force=force, inputs=inputs)
    if output is not None and not to_stdout(output, as_json):
        outputs.file(output, "-o")
    return outputs


def _write_camera(outputs: Outputs, out: str | None, camera,
                  notes: dict | None = None) -> None:
    from hitme.camerafile import save_camera

    if out is not None and out != "-":
        save_camera(outputs.stage(out), camera, notes)
    outputs.commit()
    if out == "-":  # after every file is published: standard output holds the camera file
        save_camera("-", camera, notes)


_model_option = click.option(
    "--model", type=click.Choice(["pinhole5", "pinhole8", "pinhole14", "fisheye"]),
    default="pinhole5", show_default=True,
    help="Pinhole with 5, 8 or 14 distortion coefficients, or the fisheye lens "
         "(hitme.calibration.MODELS).")


@calibrate.command("ball")
@click.argument("images", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--depth-m", "depth_m", cls=RenamedOption, old="--depth", type=POSITIVE, required=True,
              help="Distance of the ball's centre along the optical axis, metres.")
@click.option("--histogram", type=click.Path(dir_okay=False), default=str(DEFAULT_HISTOGRAM),
              show_default=True,
              help="The ball's colour model (.npz from `track train-histogram`; default: the "
                   "yellow ball shipped with hitme).")
@click.option("--ball-diameter", "ball_diameter_m", type=POSITIVE, default=DEFAULT_BALL_DIAMETER_M,
              show_default=True, help="Ball diameter D, m.")
@click.option("-o", "--output", type=click.Path(dir_okay=False),
              help="Write a distortion-free camera file with this focal length ('-': stdout).")
@click.option("--force", is_flag=True, help="Replace an existing output file.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def calibrate_ball(images, depth_m, histogram, ball_diameter_m, output, force, as_json) -> None:
    """Focal length in pixels from the ball at a known depth (eq. 3, §1.2.1).

    \b
    Example:
      track calibrate ball at_1m_a.png at_1m_b.png --depth-m 1.0 -o camera.yaml
    """
    from track.calibrate import focal_from_ball, pinhole_camera
    from track.detect import detect_ball
    from track.histogram import load_histogram

    with _camera_outputs(output, force, {"IMAGES": images, "--histogram": histogram},
                         as_json) as outputs:
        hist = load_histogram(histogram)
        radii, size = [], None
        for path in images:
            img = _read_image(path)
            size = (img.shape[1], img.shape[0])
            c = detect_ball(img, hist)
            if c is None:
                raise CalibrationError("no ball found", path)
            radii.append(c.r_px)
        f = float(np.median(focal_from_ball(np.array(radii), depth_m, ball_diameter_m)))
        _write_camera(outputs, output, pinhole_camera(f, *size))
    result = {"focal_px": f, "radii_px": radii, "depth_m": depth_m, "ball_diameter_m": ball_diameter_m,
              "camera_file": output}
    if as_json:
        echo_json(result)
    else:
        click.echo(f"focal length: {f:.2f} px (from {len(radii)} image(s))", err=output == "-")


def _parse_pattern(text: str) -> tuple[int, int]:
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"{text!r} is not COLSxROWS, e.g. 9x6") from None
    if cols < 2 or rows < 2:
        raise click.BadParameter("need at least 2x2 inner corners")
    return cols, rows


def _report_calibration(cal, output, as_json) -> None:
    from hitme.calibration import calibration_lines

    for line in cal.warnings:
        warn("track", line)
    if as_json:
        echo_json({**cal.to_dict(), "camera_file": output})
    else:
        click.echo("\n".join(calibration_lines(cal)), err=output == "-")


@calibrate.command("chessboard")
@click.argument("images", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--pattern", required=True, help="Inner corners COLSxROWS, e.g. 9x6.")
@click.option("--square-m", "square_m", cls=RenamedOption, old="--square", type=POSITIVE,
              required=True, help="Square side, metres.")
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True,
              help="Camera file to write (OpenCV YAML; '-': stdout).")
@click.option("--force", is_flag=True, help="Replace an existing output file.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
@_model_option
def calibrate_chessboard_cmd(images, pattern, square_m, output, force, as_json,
                             model) -> None:
    """Full OpenCV model (intrinsics, distortion) from chessboard views.

    \b
    Example:
      track calibrate chessboard board*.png --pattern 9x6 --square-m 0.025 -o camera.yaml
    """
    from hitme.calibration import calibration_notes
    from track.calibrate import calibrate_chessboard

    with _camera_outputs(output, force, {"IMAGES": images}, as_json) as outputs:
        grays = [_read_image(p, cv2.IMREAD_GRAYSCALE) for p in images]
        cal = calibrate_chessboard(grays, _parse_pattern(pattern), square_m, model)
        _write_camera(outputs, output, cal.camera, calibration_notes(cal))
    _report_calibration(cal, output, as_json)


@calibrate.command("grid")
@click.argument("images", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--grid", "grid_path", type=click.Path(dir_okay=False), required=True,
              help="The floor grid's grid.json.")
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True,
              help="Camera file to write (OpenCV YAML; '-': stdout).")
@click.option("--force", is_flag=True, help="Replace an existing output file.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
@_model_option
def calibrate_grid_cmd(images, grid_path, output, force, as_json, model) -> None:
    """Full OpenCV model from views of the AprilTag floor grid.

    \b
    Example:
      track calibrate grid view*.png --grid grid.json -o camera.yaml
    """
    from hitme.calibration import calibration_notes
    from track.calibrate import calibrate_tag_grid

    with _camera_outputs(output, force, {"IMAGES": images, "--grid": grid_path},
                         as_json) as outputs:
        grays = [_read_image(p, cv2.IMREAD_GRAYSCALE) for p in images]
        cal = calibrate_tag_grid(grays, grid_path, model)
        _write_camera(outputs, output, cal.camera, calibration_notes(cal))
    _report_calibration(cal, output, as_json)


# --------------------------------------------------------------------------- fit-focal


@cli.command("fit-focal")
@click.argument("data", type=click.Path(dir_okay=False))
@click.option("--principal", nargs=2, type=FINITE, required=True, metavar="CX CY",
              help="Principal point (the image centre), pixels.")
@click.option("--ball-diameter", "ball_diameter_m", type=POSITIVE, default=DEFAULT_BALL_DIAMETER_M,
              show_default=True, help="Ball diameter D, m.")
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True,
              help="The fitted curves to write (JSON).")
@click.option("--force", is_flag=True, help="Replace an existing output file.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def fit_focal(data, principal, ball_diameter_m, output, force, as_json) -> None:
    """Fit the range-dependent focal curves of §1.2.3 to your own measurements.

    DATA is a CSV with columns u_px,v_px,r_px (the Hough circle) and x_m,y_m,z_m (the
    ball's known position in frame P). The output JSON is read by
    `track run --position-model paper-curves --focal-curves FILE`.

    \b
    Example:
      track fit-focal measured.csv --principal 319.5 239.5 -o curves.json
    """
    from hitme.cli import dumps_json
    from hitme.fileio import read_table
    from track.calibrate import curves_to_dict, fit_focal_curves, focal_samples

    with Outputs(force=force, inputs={"DATA": data}) as outputs:
        outputs.file(output, "-o")
        table = read_table(data, ["u_px", "v_px", "r_px", "x_m", "y_m", "z_m"])
        samples = focal_samples(table["u_px"], table["v_px"], table["r_px"],
                                table[["x_m", "y_m", "z_m"]].to_numpy(), tuple(principal),
                                ball_diameter_m)
        fit = fit_focal_curves(*samples)
        doc = {**curves_to_dict(fit.curves), "depth_rms_px": fit.depth_rms_px,
               "lateral_rms_px": fit.lateral_rms_px, "source": str(data)}
        outputs.write_text(output, dumps_json(doc) + "\n")
    if as_json:
        echo_json(doc)
    else:
        c = fit.curves
        click.echo(f"f_y(r) = {c.a_y:.2f} - {c.b_y:.5f} (r - {c.r0_px:.2f})^2   "
                   f"rms {fit.depth_rms_px:.2f} px")
        click.echo(f"f(x) = {c.a:.2f} (1 - exp(-|x|^{c.b:.4f} / {c.c:.4f}))   "
                   f"rms {fit.lateral_rms_px:.2f} px")


# --------------------------------------------------------------------------- histogram


@cli.command("train-histogram")
@click.argument("images", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--masks", multiple=True, type=click.Path(dir_okay=False),
              help="One mask per image (non-zero = ball); repeat, or pass after --masks once "
                   "per image. Without masks each image is taken to be all ball (a crop).")
@click.option("--check-threshold", type=POSITIVE, default=None,
              help="Chi-square threshold of the circle check (default: from the training).")
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True,
              help="The colour model to write (.npz).")
@click.option("--force", is_flag=True, help="Replace an existing output file.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def train_histogram_cmd(images, masks, check_threshold, output, force, as_json) -> None:
    """Train the ball's YCrCb back-projection and HSV check histograms (§1.3-1.4).

    Images are read by OpenCV (BGR order, the order the tracker uses).

    \b
    Example:
      track train-histogram f1.png f2.png --masks m1.png --masks m2.png -o ball.npz
    """
    from track.histogram import save_histogram, train_histogram

    if masks and len(masks) != len(images):
        raise click.UsageError(f"{len(images)} images but {len(masks)} masks")
    with Outputs(force=force, inputs={"IMAGES": images, "--masks": masks}) as outputs:
        outputs.file(output, "-o")
        imgs = [_read_image(p) for p in images]
        mask_imgs = [_read_image(p, cv2.IMREAD_GRAYSCALE) for p in masks] if masks else None
        for i, (img, m) in enumerate(zip(imgs, mask_imgs or [None] * len(imgs), strict=True)):
            if m is not None and m.shape != img.shape[:2]:
                raise TrackError(f"mask is {m.shape[1]}x{m.shape[0]}, image is "
                                 f"{img.shape[1]}x{img.shape[0]}", masks[i])
        hist = train_histogram(imgs, mask_imgs, check_threshold=check_threshold,
                               meta={"images": [str(p) for p in images]})
        save_histogram(outputs.stage(output), hist)
    result = {"histogram_file": output, "images": len(imgs),
              "check_threshold": hist.check_threshold,
              "training_distance_mean": float(hist.training_distances.mean()),
              "training_distance_std": float(hist.training_distances.std())}
    if as_json:
        echo_json(result)
    else:
        click.echo(f"wrote {output}: {len(imgs)} image(s), check threshold "
                   f"{hist.check_threshold:.3f}")


# --------------------------------------------------------------------------- run


def _choice(enum_cls):
    return click.Choice([e.value for e in enum_cls])


@cli.command("run")
@click.argument("video", type=click.Path(dir_okay=False))
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True,
              help="run.csv: t_s,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps in frame P ('-': stdout).")
@click.option("--camera", "camera_file", type=click.Path(dir_okay=False),
              help="OpenCV camera file (intrinsics; its pose, if any, gives gravity in P).")
@click.option("--histogram", type=click.Path(dir_okay=False), default=str(DEFAULT_HISTOGRAM),
              show_default=True,
              help="The ball's colour model (.npz from `track train-histogram`; default: the "
                   "yellow ball shipped with hitme).")
@click.option("--ball-diameter", "ball_diameter_m", type=POSITIVE, default=DEFAULT_BALL_DIAMETER_M,
              show_default=True, help="Ball diameter D, m.")
@click.option("--position-model", type=_choice(PositionModel), default="pinhole",
              show_default=True, help="eqs. 2-3, the fitted curves of §1.2.3, or undistorted.")
@click.option("--focal-px", type=POSITIVE, help="Focal length, pixels (else the camera's).")
@click.option("--focal-curves", type=click.Path(dir_okay=False),
              help="JSON from `track fit-focal` (default: the paper's constants).")
@click.option("--filter", "filter_kind", type=click.Choice(["paper", "gravity"]),
              default="paper", show_default=True,
              help="paper: the six-state model of §1.5; gravity: position+velocity, g known.")
@click.option("--velocity", type=click.Choice(["eq9", "filter"]),
              help="eq9 (default for paper) or the filter's velocity (default for gravity).")
@click.option("--smooth", is_flag=True, help="Rauch-Tung-Striebel smoothing (offline).")
@click.option("--threshold", type=click.IntRange(0, 255), default=60, show_default=True,
              help="Back-projection threshold, 0-255 (8-bit likelihood).")
@click.option("--check-threshold", type=POSITIVE, help="Chi-square limit (default: the file's).")
@click.option("--no-check", is_flag=True, help="Skip the chi-square circle check (§1.4).")
@click.option("--alpha", type=POSITIVE, default=1e-4, show_default=True, help="Q, x and y, m^2.")
@click.option("--beta", type=POSITIVE, default=4e-4, show_default=True, help="Q, z, m^2.")
@click.option("--gamma", type=POSITIVE, default=4e-4, show_default=True, help="R, x and z, m^2.")
@click.option("--delta", type=POSITIVE, default=4e-3, show_default=True, help="R, y (depth), m^2.")
@click.option("--accel-psd", type=POSITIVE, default=0.5, show_default=True,
              help="Gravity model: unmodelled acceleration, m^2/s^3.")
@click.option("--sigma-r-px", "sigma_r_px", cls=RenamedOption, old="--sigma-r", type=POSITIVE,
              default=3.0, show_default=True,
              help="Gravity model: Hough radius noise, px (range-dependent R).")
@click.option("--sigma-centre-px", "sigma_centre_px", cls=RenamedOption, old="--sigma-centre",
              type=POSITIVE, default=3.0,
              show_default=True, help="Gravity model: Hough centre noise, px.")
@click.option("--no-floor", is_flag=True,
              help="Gravity model: do not model floor bounces even if the camera has a pose.")
@click.option("--hough", type=click.Choice(["gradient", "gradient-alt"]), default="gradient",
              show_default=True, help="OpenCV Hough variant (gradient-alt: param2 is 0-1).")
@click.option("--accumulator", type=POSITIVE, default=None,
              help="Hough param2 (default 14 for gradient, 0.8 for gradient-alt).")
@click.option("--gate", type=POSITIVE, help="NIS gate to restart a segment (gravity: 16.27).")
@click.option("--max-gap-s", "max_gap_s", cls=RenamedOption, old="--max-gap", type=POSITIVE,
              default=0.25, show_default=True,
              help="Restart after the ball is lost this long, seconds.")
@click.option("--start", type=PositiveInt(0), default=0, help="First frame (a frame index).")
@click.option("--stop", type=PositiveInt(1), default=None,
              help="Frame to stop before (a frame index).")
@click.option("--step", type=PositiveInt(1), default=1, help="Search every n-th frame.")
@click.option("--detections", "detections_out", type=click.Path(dir_okay=False),
              help="Also write the per-frame circles and unfiltered positions (CSV).")
@click.option("--allow-empty", is_flag=True, help="Write an empty run.csv if no ball is seen.")
@click.option("--force", is_flag=True, help="Replace existing output files.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
def run_cmd(video, output, camera_file, histogram, ball_diameter_m, position_model, focal_px,
            focal_curves, filter_kind, velocity, smooth, threshold, check_threshold, no_check,
            alpha, beta, gamma, delta, accel_psd, sigma_r_px, sigma_centre_px, no_floor, hough,
            accumulator, gate, max_gap_s, start, stop, step, detections_out, allow_empty, force,
            as_json) -> None:
    """Track the ball in a video and write run.csv (frame P, SI, the video's timestamps).

    \b
    Example:
      track run webcam.mp4 --camera webcam_camera.yaml --ball-diameter 0.17 -o run.csv
      track run webcam.mp4 --camera webcam_camera.yaml --filter gravity --smooth -o run.csv
    """
    from hitme.camerafile import load_camera
    from track.calibrate import curves_from_dict
    from track.detect import DetectorConfig, HoughMethod
    from track.histogram import load_histogram
    from track.models import PaperModel
    from track.pinhole import FocalCurves, check_lens
    from track.pipeline import FilterKind, TrackerConfig, track_video
    from track.tracker import VelocitySource

    with Outputs(force=force, inputs={"VIDEO": video, "--camera": camera_file,
                                      "--histogram": histogram,
                                      "--focal-curves": focal_curves}) as outputs:
        piped = to_stdout(output, as_json)
        if not piped:
            outputs.file(output, "-o")
        if detections_out:
            outputs.file(detections_out, "--detections")
        if stop is not None and stop <= start:
            raise click.BadParameter("--stop must be greater than --start")
        hist = load_histogram(histogram)
        camera = load_camera(camera_file, video, lambda m: warn("track", m)) if camera_file else None
        model = PositionModel(position_model)
        check_lens(camera, model)
        if model is PositionModel.UNDISTORTED and camera is None:
            raise click.UsageError("--position-model undistorted needs --camera")
        if model is PositionModel.PINHOLE and camera is None and focal_px is None:
            raise click.UsageError("the pinhole model needs --camera or --focal-px")
        curves = FocalCurves()
        if focal_curves:
            try:
                doc = json.loads(Path(focal_curves).read_text(encoding="utf-8"))
            except (OSError, json.JSONDecodeError) as exc:
                raise TrackError(f"not a readable JSON file ({type(exc).__name__})",
                                 focal_curves) from None
            curves = curves_from_dict(doc, focal_curves)
        if not (beta > alpha and delta > gamma):
            warn("track", "the paper chooses beta > alpha and delta > gamma (§1.5)")
        config = TrackerConfig(
            ball_diameter_m=ball_diameter_m, position_model=model,
            focal_px=(focal_px, focal_px) if focal_px else None, curves=curves,
            detector=DetectorConfig(
                threshold=threshold, check=not no_check, check_threshold=check_threshold,
                method=HoughMethod(hough),
                accumulator=accumulator or (14.0 if hough == "gradient" else 0.8)),
            filter=FilterKind(filter_kind),
            velocity=VelocitySource(velocity) if velocity else None, smooth=smooth,
            paper_model=PaperModel(alpha, beta, gamma, delta), accel_psd=accel_psd,
            sigma_r_px=sigma_r_px, sigma_centre_px=sigma_centre_px, use_floor=not no_floor,
            gate_nis=gate, max_gap_s=max_gap_s, start=start, stop=stop, step=step,
        )
        result = track_video(video, hist, config, camera, allow_empty=allow_empty,
                             progress=progress_wrapper("frames", "frame"))
        if not piped:
            write_csv_atomic(outputs.stage(output), result.run)
        if detections_out:
            write_csv_atomic(outputs.stage(detections_out), result.detections)
    if piped:  # after every file is published: standard output holds the table
        write_csv_atomic("-", result.run)
    summary = {**result.summary, "run_csv": output, "detections_csv": detections_out}
    if as_json:
        echo_json(summary)
    elif not piped:
        click.echo(f"{result.summary['frames_with_ball']} of {result.frames_searched} frames "
                   f"with a ball, {len(result.run)} rows -> {output}")
    if len(result.run) == 0:
        warn("track", f"no ball in any of the {result.frames_searched} frames searched")


# --------------------------------------------------------------------------- pose


@cli.command("pose")
@click.argument("image", type=click.Path(dir_okay=False))
@click.option("--grid", "grid_path", type=click.Path(dir_okay=False), required=True,
              help="The floor grid's grid.json.")
@click.option("--camera", "camera_path", type=click.Path(dir_okay=False), required=True,
              help="The robot camera's calibrated file (intrinsics).")
@click.option("--frame", type=PositiveInt(0), default=0, show_default=True,
              help="When IMAGE is a video: the frame to use.")
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True,
              help="The camera file with its pose (rvec, tvec) to write ('-': stdout).")
@click.option("--force", is_flag=True, help="Replace an existing output file.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def pose(image, grid_path, camera_path, frame, output, force, as_json) -> None:
    """The robot camera's pose on the grid from one view of its tags, for `report compare
    --camera`.

    \b
    Example:
      track pose webcam_view.png --grid grid.json --camera webcam.yaml -o webcam_posed.yaml
    """
    from hitme.camerafile import load_camera, save_camera
    from track.grid_pose import pose_from_grid

    piped = to_stdout(output, as_json)
    with Outputs(force=force, inputs={"IMAGE": image, "--grid": grid_path,
                                      "--camera": camera_path}) as outputs:
        dest = output if piped else outputs.file(output, "-o")
        camera = load_camera(camera_path)
        from hitme.video import PixelFormat, is_video_path, read_frames

        if is_video_path(image):
            first = next(iter(read_frames(image, PixelFormat.YUV420P, start=frame,
                                          stop=frame + 1)), None)
            if first is None:
                raise CalibrationError(f"has no frame {frame}", image)
            gray = np.ascontiguousarray(first.y)
        else:
            gray = _read_image(image, cv2.IMREAD_GRAYSCALE)
        camera.check_image_size(gray.shape[1], gray.shape[0])
        res = pose_from_grid(gray, grid_path, camera, image)
        if not piped:
            save_camera(outputs.stage(dest), res.camera)
    if piped:  # after every file is published: standard output holds the camera file
        save_camera("-", res.camera)
    c = res.camera.centre_g()
    yaw, pitch, roll = np.degrees(res.camera.robot_pose().angles_rad())
    summary = {"rvec": res.camera.rvec, "tvec": res.camera.tvec, "centre_g_m": c,
               "centre_sigma_m": res.centre_sigma_m, "angles_deg": [yaw, pitch, roll],
               "tags": res.tags, "corners": res.corners, "rms_px": res.rms_px,
               "camera_file": str(dest)}
    if as_json:
        echo_json(summary)
        return
    s = res.centre_sigma_m * 1e3
    click.echo(f"camera centre on G: x {c[0]:.4f} y {c[1]:.4f} z {c[2]:.4f} m (σ {s[0]:.1f}, "
               f"{s[1]:.1f}, {s[2]:.1f} mm) from {res.tags} tags ({res.corners} corners, rms "
               f"{res.rms_px:.2f} px)\n  {dest}", err=piped)


def main() -> None:
    main_exit(cli, "track")

