"""``grid``: design, evaluate, validate and render experiment grids (paper §3.2-3.3).

The commands only parse arguments, call :mod:`grid.design`, :mod:`grid.validate` or
:mod:`grid.render` and print what they return.
"""

from __future__ import annotations

import re
from pathlib import Path

import click

from grid.board_cli import board
from grid.check_cli import check
from grid.design import (
    CameraSpec,
    DesignInputs,
    GridDesign,
    GridTerms,
    design_camera_grid,
    design_grid,
    grid_terms,
    optimal_cells,
    optimal_size,
)
from grid.render_cli import render
from grid.survey_cli import survey
from grid.validate import Noise, plot_validation, validate_bound
from hitme.ballistics import G_STANDARD
from hitme.cli import (
    NONNEGATIVE,
    POSITIVE,
    PositiveInt,
    RenamedOption,
    dumps_json,
    echo_json,
    main_exit,
    progress,
    warn,
)
from hitme.fileio import check_figure_path
from hitme.limits import check_grid_options
from hitme.outputs import Outputs


def _inputs(fps: float | None, timing_error: float | None, flight_time: float, g: float,
            throw_speed: float) -> DesignInputs:
    if timing_error is None:
        if fps is None:
            raise click.UsageError("give --fps or --timing-error-s")
        timing_error = 1.0 / fps
    try:
        return DesignInputs(flight_time, timing_error, g, throw_speed)
    except ValueError as exc:
        raise click.UsageError(str(exc)) from None


def _timing_options(f):
    f = click.option("--throw-speed", type=POSITIVE, default=3.0, show_default=True,
                     help="Throw speed for the relative error, m/s (§3.3 uses 3).")(f)
    f = click.option("--g", "g", type=POSITIVE, default=G_STANDARD, show_default=True,
                     help="Gravity, m/s^2.")(f)
    f = click.option("--timing-error-s", "timing_error", cls=RenamedOption, old="--timing-error",
                     type=POSITIVE, default=None,
                     help="Bounce-timing error Δτ in seconds, replacing 1/fps (sub-frame timing).")(f)
    f = click.option("--flight-time-s", "flight_time", cls=RenamedOption, old="--flight-time",
                     type=POSITIVE, default=1.0, show_default=True,
                     help="Nominal flight time τ between bounces, s.")(f)
    f = click.option("--fps", type=POSITIVE, default=None,
                     help="Overhead camera frame rate; Δτ = 1/fps.")(f)
    return f


def _terms_lines(title: str, t: GridTerms) -> list[str]:
    return [
        title,
        f"  cells n            {t.cells:10.2f}",
        f"  size L             {t.size_m:10.3f} m",
        f"  cell Δx = L/n      {t.cell_m:10.4f} m",
        f"  position error     {t.position_error_m:10.4f} m",
        f"  ε_position         {t.eps_position_mps:10.4f} m/s",
        f"  ε_vertical         {t.eps_vertical_mps:10.4f} m/s",
        f"  ε_horizontal       {t.eps_horizontal_mps:10.4f} m/s",
        f"  bound (eq. 13)     {t.bound_mps:10.4f} m/s",
        f"  strict bound       {t.bound_worst_case_mps:10.4f} m/s",
        f"  relative error     {100 * t.relative_error:10.1f} %",
    ]


def _design_payload(d: GridDesign) -> dict:
    payload = {**d.optimum.as_dict(), "model": d.model,
               "fps": 1.0 / d.inputs.timing_error_s,
               "timing_error_s": d.inputs.timing_error_s,
               "flight_time_s": d.inputs.flight_time_s,
               "g_mps2": d.inputs.g,
               "throw_speed_mps": d.inputs.throw_speed_mps,
               "rounded": d.rounded.as_dict()}
    if d.camera is not None:
        payload["camera"] = d.camera
    return payload


@click.group()
def cli() -> None:
    """Design, evaluate, validate and render the floor grid of a ball-tracking experiment.

    \b
    Examples:
      grid design --fps 30
      grid evaluate --size 4 --cells 40 --fps 30
      grid validate --size 4 --cells 40 --fps 30 --plot bound.png
    """


WIDE_ANGLE_DEG = 100.0
"""Fields of view above this get a warning (wide-angle distortion, fisheye models)."""

_RESOLUTION = re.compile(r"^\s*(\d+)\s*[xX×]\s*(\d+)\s*$")


@cli.command(short_help="The optimal grid from eqs. 12-15.")
@_timing_options
@click.option("--camera-resolution", default=None, metavar="WxH",
              help="Overhead camera resolution: switch to the AprilTag-rectified position model.")
@click.option("--camera-height", type=POSITIVE, default=None, help="Overhead camera height, m.")
@click.option("--localisation-px", type=POSITIVE, default=0.3, show_default=True,
              help="Worst-case sub-pixel localisation error of a bounce point, px.")
@click.option("--camera-fov-deg", "camera_fov", cls=RenamedOption, old="--camera-fov", type=POSITIVE,
              default=None,
              help="Lens field of view across the image's short side, degrees "
                   "(default: a lens that frames the grid).")
@click.option("--margin", type=NONNEGATIVE, default=0.05, show_default=True,
              help="Free border around the grid in the image, as a fraction of L.")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def design(fps, flight_time, timing_error, g, throw_speed, camera_resolution, camera_height,
           localisation_px, camera_fov, margin, as_json) -> None:
    """The optimal n x L grid from the velocity-error bound (eqs. 12-15).

    \b
    Examples:
      grid design --fps 30
      grid design --fps 30 --timing-error-s 0.005
      grid design --fps 30 --camera-resolution 1920x1080 --camera-height 3.5
    """
    inputs = _inputs(fps, timing_error, flight_time, g, throw_speed)
    if camera_resolution is None and camera_height is None:
        result = design_grid(inputs)
    else:
        if camera_resolution is None or camera_height is None:
            raise click.UsageError("--camera-resolution and --camera-height go together")
        m = _RESOLUTION.match(camera_resolution)
        if not m:
            raise click.BadParameter(f"{camera_resolution!r} is not WIDTHxHEIGHT",
                                     param_hint="--camera-resolution")
        try:
            cam = CameraSpec(int(m[1]), int(m[2]), camera_height, localisation_px, margin,
                             camera_fov)
            result = design_camera_grid(inputs, cam)
        except ValueError as exc:
            raise click.UsageError(str(exc)) from None
    if result.camera is not None and result.camera["fov_deg"] > WIDE_ANGLE_DEG:
        warn("grid design", f"framing the grid from {camera_height:g} m needs a "
             f"{result.camera['fov_deg']:.0f}° lens across the short side: lens distortion grows "
             "fast beyond ~100°; raise the camera or shrink the grid")
    if as_json:
        echo_json(_design_payload(result))
        return
    lines = [f"Δτ = {inputs.timing_error_s:.4g} s, τ = {inputs.flight_time_s:g} s, "
             f"ε_r = {inputs.relative_timing_error:.4f}, g = {inputs.g:g} m/s², "
             f"position model: {result.model}"]
    if result.camera is not None:
        c = result.camera
        lines.append(f"camera: GSD {1000 * c['gsd_m']:.2f} mm/px, field of view "
                     f"{c['fov_deg']:.1f}° across the short side")
    lines += _terms_lines("optimum (eqs. 14-15):", result.optimum)
    lines += _terms_lines("rounded (whole metres, printable cells):", result.rounded)
    click.echo("\n".join(lines))


@cli.command(short_help="The error budget (eq. 13) of an existing grid.")
@click.option("--size", type=POSITIVE, required=True, help="Grid side L, m.")
@click.option("--cells", type=PositiveInt(1), required=True, help="Cells per side n.")
@_timing_options
@click.option("--position-error", type=NONNEGATIVE, default=None,
              help="Measured bounce-point error in m, replacing L/n.")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def evaluate(size, cells, fps, flight_time, timing_error, g, throw_speed, position_error,
             as_json) -> None:
    """The error budget (eq. 13) of a grid that already exists.

    \b
    Example (the paper's grid, bound 0.552 m/s):
      grid evaluate --size 4 --cells 40 --fps 30
    """
    inputs = _inputs(fps, timing_error, flight_time, g, throw_speed)
    check_grid_options(size, position_error)  # --size 4000 (mm) gave a 388 m/s "bound"
    t = grid_terms(size, cells, inputs, position_error)
    if as_json:
        echo_json({**t.as_dict(), "timing_error_s": inputs.timing_error_s,
                   "flight_time_s": inputs.flight_time_s,
                   "optimal_cells": optimal_cells(inputs), "optimal_size_m": optimal_size(inputs)})
        return
    click.echo("\n".join(_terms_lines(f"grid {size:g} m x {cells} cells:", t)))


@cli.command(short_help="Monte Carlo check of the bound.")
@click.option("--size", type=POSITIVE, required=True, help="Grid side L, m.")
@click.option("--cells", type=PositiveInt(1), required=True, help="Cells per side n.")
@_timing_options
@click.option("--position-error", type=NONNEGATIVE, default=None,
              help="Bounce-point error in m, replacing L/n.")
@click.option("--throws", type=PositiveInt(1), default=1_000_000, show_default=True,
              help="Simulated throws of the Monte Carlo.")
@click.option("--noise", type=click.Choice([n.value for n in Noise]), default="uniform",
              show_default=True, help="uniform: within ±Δx, ±Δτ; gaussian: Δx, Δτ as 1σ.")
@click.option("--flight-time-spread", type=NONNEGATIVE, default=0.1, show_default=True,
              help="Flight times uniform in τ(1 ± spread).")
@click.option("--seed", type=PositiveInt(0), default=0, show_default=True,
              help="Seed of the random generator.")
@click.option("--plot", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write a histogram of |Δv| against the bounds (PNG or PDF).")
@click.option("--force", is_flag=True, help="Replace an existing --plot file.")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def validate(size, cells, fps, flight_time, timing_error, g, throw_speed, position_error,
             throws, noise, flight_time_spread, seed, plot, force, as_json) -> None:
    """Monte Carlo check of the bound: perturb simulated throws and recompute eq. 10.

    \b
    Example:
      grid validate --size 4 --cells 40 --fps 30 --throws 1000000 --plot bound.png
    """
    inputs = _inputs(fps, timing_error, flight_time, g, throw_speed)
    check_grid_options(size, position_error)
    if flight_time_spread >= 1:
        raise click.BadParameter("must be < 1", param_hint="--flight-time-spread")
    if inputs.timing_error_s >= inputs.flight_time_s * (1 - flight_time_spread):
        raise click.UsageError("the timing error must be smaller than the shortest flight time")
    with Outputs(force=force) as outputs:
        if plot is not None:
            outputs.file(check_figure_path(plot, force), "--plot")
        result = validate_bound(size, cells, inputs, throws, Noise(noise), seed,
                                position_error, flight_time_spread,
                                progress=lambda chunks: progress(chunks, desc="throws"))
        if plot is not None:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot as plt

            fig, ax = plt.subplots(figsize=(7, 4))
            plot_validation(ax, result)
            fig.tight_layout()
            fig.savefig(outputs.stage(plot), format=plot.suffix.lstrip(".") or "png", dpi=120)
            plt.close(fig)
    s = result.summary()
    if as_json:
        click.echo(dumps_json(s))
        return
    click.echo("\n".join([
        f"{throws:,} throws on a {size:g} m x {cells} grid, {noise} perturbations:",
        f"  bound (eq. 13)         {s['bound_mps']:.4f} m/s",
        f"  strict bound at τ_min  {s['bound_worst_case_mps']:.4f} m/s "
        f"(τ_min = {inputs.flight_time_s * (1 - flight_time_spread):g} s)",
        f"  |Δv| max               {s['max_mps']:.4f} m/s",
        f"  |Δv| 99th percentile   {s['p99_mps']:.4f} m/s",
        f"  |Δv| median            {s['p50_mps']:.4f} m/s",
        f"  share above eq. 13     {100 * s['share_above_bound']:.3f} %",
        f"  share above own eq. 12 {100 * s['share_above_own_bound']:.3f} %",
        f"  share above strict     {100 * s['share_above_worst_case']:.3f} %",
    ]))


cli.add_command(render)
cli.add_command(board)
cli.add_command(check)
cli.add_command(survey)


def main() -> None:
    """Console entry point of ``grid``."""
    main_exit(cli, "grid")
