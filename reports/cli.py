"""``report``: score tracker runs against the truth (thin CLI over :mod:`reports.compare`)."""

from __future__ import annotations

from pathlib import Path

import click

from hitme.ballistics import DEFAULT_BALL_DIAMETER_M, G_STANDARD
from hitme.cli import (
    FINITE,
    NONNEGATIVE,
    POSITIVE,
    PositiveInt,
    echo_json,
    main_exit,
    warn,
)
from hitme.limits import check_ball_diameter
from hitme.outputs import Outputs
from reports.compare import OutputRequest, compare, config_from_options, render_outputs, write_outputs
from reports.metrics import SPEC_BY_KEY, TABLE4_KEYS
from reports.tables import fmt_cell

PROG = "report"


@click.group()
def cli() -> None:
    """Table 4-style accuracy reports for ball trackers."""


@cli.command("compare")
@click.argument("runs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--truth", type=click.Path(path_type=Path), help="truth.csv (samples, frame G).")
@click.option("--bounces", type=click.Path(path_type=Path), help="bounces.csv (flights).")
@click.option("--camera-pose", metavar="X,Y,Z,YAW[,PITCH,ROLL]",
              help="Robot camera pose on the grid: metres and DEGREES. Default: the paper's "
                   "set-up 0,0,0,45 (warned).")
@click.option("--camera", "camera_file", type=click.Path(path_type=Path), default=None,
              help="The robot camera's file (OpenCV YAML with rvec, tvec: grid -> camera); "
                   "its pose replaces --camera-pose.")
@click.option("--time-offset", type=FINITE, default=None, metavar="S",
              help="Truth clock = tracker clock + S (the search centre with --estimate-offset).")
@click.option("--estimate-offset", is_flag=True,
              help="Estimate each run's clock offset by least squares (reported with its SE).")
@click.option("--offset-window", type=POSITIVE, default=0.5, show_default=True, metavar="S",
              help="Half-width of the offset search window, seconds.")
@click.option("--frame", type=click.Choice(["P", "G"]), default="P", show_default=True,
              help="Frame of the runs: P (robot camera, paper §1.1) or G (grid).")
@click.option("--units", type=click.Choice(["m", "mm"]), default="m", show_default=True,
              help="Units of the runs' positions (velocities per second).")
@click.option("--align", is_flag=True,
              help="Fit the pose P->G by least squares (flagged in the report: hides error).")
@click.option("--strict", is_flag=True, help="NaN rows are an error, not a warned drop.")
@click.option("--ball-diameter", type=POSITIVE, default=None, metavar="M",
              help="With --bounces: the ball centre is D/2 above the floor at each bounce "
                   f"(what a tracker measures) [default with --bounces: {DEFAULT_BALL_DIAMETER_M}].")
@click.option("--g", "g", type=POSITIVE, default=G_STANDARD, show_default=True,
              help="Gravity of the truth's flights, m/s^2 (as given to `estimate truth --g`).")
@click.option("-o", "--output", "pdf", required=True, type=click.Path(path_type=Path),
              help="The PDF report.")
@click.option("--json", "json_path", type=click.Path(path_type=Path), default=None,
              help="Also write the metrics JSON here ('-' for stdout).")
@click.option("--table", "tables", multiple=True, type=click.Path(path_type=Path),
              help="Also write the table: .tex, .md or .csv (repeatable).")
@click.option("--preview", type=click.Path(path_type=Path), default=None,
              help="Also write page 1 as PNG.")
@click.option("--bootstrap", type=PositiveInt(0), default=1000, show_default=True,
              help="Bootstrap replicates (resampled by throw; 0: no CIs).")
@click.option("--seed", type=PositiveInt(0), default=0, show_default=True,
              help="Seed of the bootstrap.")
@click.option("--confidence", type=NONNEGATIVE, default=0.95, show_default=True,
              help="Confidence level of the intervals, in (0, 1).")
@click.option("--force", is_flag=True, help="Replace existing output files.")
def compare_cmd(runs, truth, bounces, camera_pose, camera_file, time_offset, estimate_offset, offset_window,
                frame, units, align, strict, ball_diameter, g, pdf, json_path, tables, preview,
                bootstrap, seed, confidence, force) -> None:
    """Score tracker RUNS (run.csv files) against the truth into a Table 4-style report.

    \b
    Example:
      report compare run.csv --truth truth.csv --camera-pose 0,0,0.1,45 \\
          --estimate-offset -o report.pdf --json metrics.json --table table.md
      report compare run.csv --bounces bounces.csv --ball-diameter 0.17 \\
          --camera webcam_camera.yaml -o report.pdf
    """
    if not 0 < confidence < 1:
        raise click.BadParameter("must be in (0, 1)", param_hint="--confidence")
    if ball_diameter is not None:
        check_ball_diameter(ball_diameter)
    stdout_json = json_path is not None and str(json_path) == "-"
    request = OutputRequest(
        pdf=pdf, json=None if stdout_json else json_path, tables=tuple(tables),
        preview_png=preview, force=force,
    )
    with Outputs(force=force, inputs={"RUNS": runs, "--truth": truth, "--bounces": bounces,
                                      "--camera": camera_file}) as outputs:
        request.check(outputs=outputs)
        params = click.get_current_context().params
        if bounces is not None and params["ball_diameter"] is None:
            params["ball_diameter"] = DEFAULT_BALL_DIAMETER_M  # the centre D/2 up, not on the floor
        cfg = config_from_options(params)
        result = compare(cfg)
        rendered = render_outputs(result, request)
        write_outputs(rendered, outputs)
    for w in result.warnings:
        warn(PROG, w)
    if stdout_json:
        echo_json(result.to_json())
        return
    names = [r.name for r in result.runs]
    click.echo(f"{'metric':28s} " + " ".join(f"{n:>28s}" for n in names))
    for k in TABLE4_KEYS:
        spec = SPEC_BY_KEY[k]
        click.echo(f"{k + ' (' + spec.unit + ')':28s} "
                   + " ".join(f"{fmt_cell(r.metrics[k], k):>28s}" for r in result.runs))
    for r in result.runs:
        click.echo(f"{r.name}: clock offset {r.offset.offset_s:+.4f} s"
                   + (f" ± {r.offset.se_s:.4f}" if r.offset.method != "given" else "")
                   + f", {r.associated.n} samples scored, {r.n_excluded} outside every flight")
    click.echo(f"wrote {', '.join(str(p) for p in rendered)}")


def main() -> None:
    main_exit(cli, PROG)


__all__ = ["cli", "main"]
