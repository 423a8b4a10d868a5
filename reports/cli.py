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
    default_sigma_options,
    echo_json,
    main_exit,
    warn,
)
from hitme.outputs import Outputs
from reports.compare import OutputRequest, compare, config_from_options, render_outputs, write_outputs
from reports.exports import evo_commands
from reports.metrics import SPEC_BY_KEY, TRACKER_KEYS, TRUTH_KEYS
from reports.tables import metric_cell

PROG = "report"


def _legacy_json(args: list[str]) -> list[str]:
    """Rewrite the deprecated ``--json PATH`` forms that are unambiguous (with a warning):
    ``--json=PATH`` and ``--json PATH.json`` become ``--json-out PATH``, ``--json -`` the
    ``--json`` flag. (A run file is a CSV: a ``.json`` operand after ``--json`` is not a run.)"""
    out, i = [], 0
    while i < len(args):
        a = args[i]
        nxt = args[i + 1] if i + 1 < len(args) else None
        if a.startswith("--json="):
            value, i = a.split("=", 1)[1], i + 1
        elif a == "--json" and nxt is not None and (nxt == "-" or (
                nxt.lower().endswith(".json") and not nxt.startswith("-"))):
            value, i = nxt, i + 2
        else:
            out.append(a)
            i += 1
            continue
        warn(PROG, f"--json {value} is deprecated: --json is a flag (JSON on stdout); "
                   "write the file with --json-out PATH")
        out += ["--json"] if value == "-" else ["--json-out", value]
    return out


class _CompareCommand(click.Command):
    """``report compare``, accepting the deprecated ``--json PATH`` forms (:func:`_legacy_json`)."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        return super().parse_args(ctx, _legacy_json(list(args)))


@click.group()
def cli() -> None:
    """Table 4-style accuracy reports for ball trackers."""


@cli.command("compare", cls=_CompareCommand)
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
@click.option("--json", "as_json", is_flag=True,
              help="Print the metrics JSON on stdout instead of the table.")
@click.option("--json-out", "json_path", type=click.Path(path_type=Path), default=None,
              metavar="PATH", help="Also write the metrics JSON to this file.")
@click.option("--export-samples", "samples_path", type=click.Path(path_type=Path), default=None,
              metavar="CSV", help="Also write every scored sample (truth, estimate, errors, "
                                  "truth's sigma, range band; frame G, SI) to this CSV.")
@click.option("--export-tum", "tum_dir", type=click.Path(path_type=Path), default=None,
              metavar="DIR", help="Also write each run and its truth (frame G, truth clock) as "
                                  "TUM trajectories in DIR, for evo_ape.")
@default_sigma_options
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
                frame, units, align, strict, ball_diameter, g, pdf, as_json, json_path,
                samples_path, tum_dir, default_sigma_mm, default_sigma_ms, tables, preview,
                bootstrap, seed, confidence, force) -> None:
    """Score tracker RUNS (run.csv files) against the truth into a Table 4-style report.

    \b
    Example:
      report compare run.csv --truth truth.csv --camera-pose 0,0,0.1,45 \\
          --estimate-offset -o report.pdf --json-out metrics.json --table table.md
      report compare run.csv --bounces bounces.csv --ball-diameter 0.17 \\
          --camera webcam_camera.yaml -o report.pdf --export-tum tum/
    """
    if not 0 < confidence < 1:
        raise click.BadParameter("must be in (0, 1)", param_hint="--confidence")
    request = OutputRequest(
        pdf=pdf, json=json_path, tables=tuple(tables), preview_png=preview, force=force,
        samples_csv=samples_path, tum_dir=tum_dir,
    )
    with Outputs(force=force, inputs={"RUNS": runs, "--truth": truth, "--bounces": bounces,
                                      "--camera": camera_file}) as outputs:
        request.check(outputs=outputs, runs=tuple(runs))
        cfg = config_from_options(click.get_current_context().params)
        result = compare(cfg)
        rendered = render_outputs(result, request)
        write_outputs(rendered, outputs)
    for w in result.warnings:
        warn(PROG, w)
    evo = evo_commands(result, tum_dir) if tum_dir is not None else []
    if as_json:
        echo_json({**result.to_json(), **({"evo_commands": evo} if evo else {})})
        return
    names = [r.name for r in result.runs]
    click.echo(f"{'metric (frame G)':28s} " + " ".join(f"{n:>28s}" for n in names))
    for k in (*TRACKER_KEYS, "n", "n_throws", None, *TRUTH_KEYS):
        if k is None:
            click.echo("the truth's own error (not the tracker's, no interval):")
            continue
        unit = f" ({SPEC_BY_KEY[k].unit})" if SPEC_BY_KEY[k].unit else ""
        click.echo(f"{k + unit:28s} "
                   + " ".join(f"{metric_cell(r.metrics[k], k):>28s}" for r in result.runs))
    for r in result.runs:
        click.echo(f"{r.name}: clock offset {r.offset.offset_s:+.4f} s"
                   + (f" ± {r.offset.se_s:.4f}" if r.offset.method != "given" else "")
                   + f", {r.associated.n} samples scored, {r.n_excluded} outside every flight")
    for cmd in evo:
        click.echo(f"evo (no alignment, the report's own): {cmd}")
    click.echo(f"wrote {', '.join(str(p) for p in rendered)}")


def main() -> None:
    main_exit(cli, PROG)


__all__ = ["cli", "main"]
