"""``estimate``: ground-truth flights and velocities with error bars from bounces (§3.1-3.2).

The command parses arguments, builds a :class:`estimate.truth.TruthConfig`, calls
:func:`estimate.truth.estimate_truth` and writes what it returns.
"""

from __future__ import annotations

import warnings

import click

from estimate.errors import SamplesError
from estimate.flights import PlausibilityLimits
from estimate.truth import BoundConfig, TruthConfig, estimate_truth
from hitme.ballistics import DEFAULT_BALL_DIAMETER_M, G_STANDARD
from hitme.cli import (
    FINITE,
    NONNEGATIVE,
    POSITIVE,
    PositiveInt,
    RenamedOption,
    default_sigma_options,
    default_sigmas,
    echo_json,
    main_exit,
    progress,
    to_stdout,
    warn,
)
from hitme.errors import SkippedRowWarning
from hitme.fileio import read_table
from hitme.limits import check_ball_diameter
from hitme.outputs import Outputs
from hitme.tables import TruthFormat, load_bounces, load_run_times, save_truth

PROG = "estimate"


@click.group()
def cli() -> None:
    """Ballistic ground truth (paper §3.1-3.2) from bounce events."""


@cli.command("truth")
@click.argument("bounces", type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Output truth file (truth.csv, or TUM text with --format tum; '-': stdout).")
@click.option("--at", "at_run", type=click.Path(dir_okay=False), default=None,
              help="Sample at the t_s timestamps of this CSV (a tracker's run.csv).")
@click.option("--rate", type=POSITIVE, default=None,
              help="Sample at this fixed rate on the truth clock, Hz [default: 200].")
@click.option("--time-offset", type=FINITE, default=0.0, show_default=True,
              help="Truth time = run time + this offset, s (with --at).")
@click.option("--time-offset-sigma", type=NONNEGATIVE, default=0.0, show_default=True,
              help="1-sigma of the offset, s; propagated into the sigmas.")
@click.option("--ball-diameter", type=POSITIVE, default=DEFAULT_BALL_DIAMETER_M, show_default=True,
              help="Ball diameter D, m: the ball's centre is D/2 above the floor at each bounce.")
@click.option("--centre-height", type=NONNEGATIVE, default=None,
              help="The centre's height at contact directly, m (instead of --ball-diameter; "
                   "0 is the paper's model, the centre on the floor, warned).")
@click.option("--drag", type=NONNEGATIVE, default=None,
              help="Quadratic drag coefficient k of -k|v|v, 1/m (about 0.02 for a 17 cm ball).")
@click.option("--drag-sigma", type=NONNEGATIVE, default=0.0, show_default=True,
              help="1-sigma of --drag, 1/m.")
@click.option("--fit-drag", "fit_drag_points", type=click.Path(dir_okay=False), default=None,
              help="Fit k to the points t_s,x_m,y_m,z_m[,sigma_m] of this CSV (frame G, the "
                   "clock of --at).")
@click.option("--g", "g", type=POSITIVE, default=G_STANDARD, show_default=True, help="Gravity, m/s^2.")
@click.option("--cell", type=POSITIVE, default=None,
              help="Eq. 12's Δx as the paper's reading resolution L/n, m (default: from sigmas).")
@click.option("--dtau-s", "dtau", cls=RenamedOption, old="--dtau", type=POSITIVE, default=None,
              help="Eq. 12's Δτ as the paper's timer error, e.g. 1/fps, s (default: from sigmas).")
@click.option("--bound-k", type=POSITIVE, default=2.0, show_default=True,
              help="Δx = k·σ_xy and Δτ = k·σ_τ when --cell / --dtau-s are not given.")
@click.option("--ceiling", type=POSITIVE, default=5.0, show_default=True,
              help="Highest plausible apex, m.")
@click.option("--max-speed", type=POSITIVE, default=30.0, show_default=True,
              help="Highest plausible speed, m/s.")
@click.option("--max-flight-s", "max_flight", cls=RenamedOption, old="--max-flight", type=POSITIVE,
              default=3.0, show_default=True,
              help="Longest plausible flight, s.")
@click.option("--max-growth", type=NONNEGATIVE, default=0.05, show_default=True,
              help="A flight may be this fraction longer than the previous one of its throw.")
@click.option("--skip-bad", is_flag=True, help="Warn and skip bad rows and flights instead of failing.")
@default_sigma_options
@click.option("--use-release", is_flag=True,
              help="Also start a flight at a throw's 'release' row (event column; needs z_m).")
@click.option("--check-mc", type=PositiveInt(10), default=None,
              help="Cross-check the propagated sigmas by a Monte Carlo with this many draws.")
@click.option("--seed", type=PositiveInt(0), default=0, show_default=True, help="Seed of --check-mc.")
@click.option("--format", "fmt", type=click.Choice([f.value for f in TruthFormat]), default="csv",
              show_default=True,
              help="csv: truth.csv (docs/formats.md); tum: 'timestamp tx ty tz qx qy qz qw' for evo.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@click.option("--force", is_flag=True, help="Replace an existing output file.")
def truth_cmd(bounces, output, at_run, rate, time_offset, time_offset_sigma, ball_diameter,
              centre_height, drag, drag_sigma, fit_drag_points, g, cell, dtau, bound_k, ceiling,
              max_speed, max_flight, max_growth, skip_bad, default_sigma_mm, default_sigma_ms,
              use_release, check_mc, seed, fmt, as_json, force) -> None:
    """Ballistic truth between consecutive bounces, with eq. 12 bounds and propagated sigmas.

    \b
    Example:
      estimate truth bounces.csv --rate 200 -o truth.csv
      estimate truth bounces.csv --at run.csv --time-offset 0.033 --ball-diameter 0.17 \\
          -o truth.csv --check-mc 2000 --json
    """
    if at_run is not None and rate is not None:
        raise click.UsageError("give --at or --rate, not both")
    if at_run is None and (time_offset != 0.0 or time_offset_sigma != 0.0):
        raise click.UsageError("--time-offset applies to --at timestamps only")
    diameter_given = click.get_current_context().get_parameter_source("ball_diameter") \
        is not click.core.ParameterSource.DEFAULT
    if diameter_given and centre_height is not None:
        raise click.UsageError("give --ball-diameter or --centre-height, not both")
    if drag is not None and fit_drag_points is not None:
        raise click.UsageError("give --drag or --fit-drag, not both")
    if drag is None and drag_sigma > 0:
        raise click.UsageError("--drag-sigma needs --drag")
    check_ball_diameter(ball_diameter)
    height = 0.5 * ball_diameter if centre_height is None else centre_height
    if height == 0:
        warn(PROG, "--centre-height 0 puts the ball's centre on the floor at every bounce (the "
             "paper's model): a tracker measures the centre, D/2 higher")
    try:
        config = TruthConfig(
            g=g, centre_height_m=height, drag_per_m=drag or 0.0, drag_sigma_per_m=drag_sigma,
            bound=BoundConfig(k_sigma=bound_k, cell_m=cell, dtau_s=dtau),
            limits=PlausibilityLimits(max_speed, ceiling, max_flight, max_growth),
            skip_bad=skip_bad, use_release=use_release)
    except ValueError as exc:
        raise click.UsageError(str(exc)) from None
    piped = to_stdout(output, as_json)
    with Outputs(force=force, inputs={"BOUNCES": bounces, "--at": at_run,
                                      "--fit-drag": fit_drag_points}) as outputs:
        if not piped:
            outputs.file(output, "-o")
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", SkippedRowWarning)
            table = load_bounces(bounces, skip_bad=skip_bad,
                                 **default_sigmas(default_sigma_mm, default_sigma_ms))
            times = load_run_times(at_run).t_s if at_run else None
            points = read_table(fit_drag_points, ["t_s", "x_m", "y_m", "z_m"]) \
                if fit_drag_points else None
            result = estimate_truth(
                table, times, rate_hz=None if at_run else (rate or 200.0),
                time_offset_s=time_offset, time_offset_sigma_s=time_offset_sigma, config=config,
                fit_points=points, source=bounces)
        for w in caught:
            if issubclass(w.category, SkippedRowWarning):
                warn(PROG, str(w.message))
        if check_mc:
            result = result.check_monte_carlo(
                check_mc, seed, progress=lambda chunks: progress(chunks, desc="Monte Carlo"))
            mc = result.monte_carlo
            if mc.max_rel_sigma_diff > max(0.05, 6 * mc.expected_rel_noise):
                warn(PROG, f"Monte Carlo sigmas differ from the propagated ones by up to "
                           f"{100 * mc.max_rel_sigma_diff:.1f}% (the linearisation is strained)")
        if len(result.samples) == 0:
            raise SamplesError(f"none of the {result.requested} times falls inside a flight "
                               "(check --time-offset: truth time = run time + offset)", at_run)
        save_truth("-" if piped else outputs.stage(output), result.samples, TruthFormat(fmt))
    if piped:
        return  # standard output holds the table
    summary = result.summary()
    if as_json:
        echo_json({"bounces": bounces, "output": output, "format": fmt, **summary})
        return
    s = result.samples
    n_throws = len(summary["throws"])
    click.echo(f"{output}: {len(s)} samples in {len(result.flights)} flight(s) of {n_throws} "
               f"throw(s) ({summary['dropped_samples']} times outside every flight dropped); "
               f"model {result.config.model()}")
    for f in summary["flights"]:
        click.echo(f"  throw {f['throw']} bounces {f['bounces'][0]}->{f['bounces'][1]}: "
                   f"tau {f['tau_s']:.4f} s, |v0| {f['speed0_mps']:.3f} m/s "
                   f"± {f['sigma_v0_norm_mps']:.3f} (1σ), Δv bound {f['delta_v_bound_mps']:.3f} "
                   f"m/s (strict {f['delta_v_bound_strict_mps']:.3f})")
    if result.drag_fit is not None:
        d = result.drag_fit
        click.echo(f"  drag k = {d.drag_per_m:.4g} ± {d.drag_sigma_per_m:.2g} /m from {d.points} "
                   f"points (rms {d.rms_m:.4g} m, drag-free {d.rms_drag_free_m:.4g} m)")
    if result.monte_carlo is not None:
        mc = result.monte_carlo
        click.echo(f"  Monte Carlo ({mc.draws} draws, {mc.samples} samples): sigmas within "
                   f"{100 * mc.max_rel_sigma_diff:.1f}% (median {100 * mc.median_rel_sigma_diff:.2f}%, "
                   f"noise ~{100 * mc.expected_rel_noise:.1f}%), correlations within "
                   f"{mc.max_corr_diff:.3f}")


def main() -> None:
    main_exit(cli, PROG)
