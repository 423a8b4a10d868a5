"""``avoid``: the decision methods of paper §2 and the comparison of Tables 1–3.

The commands parse arguments, call :mod:`avoid.compare` or :mod:`avoid.decisions` and print
what they return.
"""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from avoid.compare import CompareConfig, format_tables, run_comparison
from avoid.decisions import READINGS, Reading, decide_optimal, decide_parallelepiped
from avoid.decisions.optimal import check_theta
from avoid.plot import figure3
from avoid.trajectories import ThrowDistribution
from avoid.trigger import TriggerConfig, should_trigger
from hitme.ballistics import G_STANDARD
from hitme.cli import NONNEGATIVE, POSITIVE, PositiveInt, RenamedOption, echo_json, main_exit
from hitme.fileio import check_figure_path
from hitme.limits import check_ball_state
from hitme.outputs import Outputs


@click.group()
def cli() -> None:
    """Decide how the robot dodges the ball (paper §2).

    \b
    Example:
      avoid compare --trajectories 48020 --seed 0 --theta-rad 0.3 --plot fig3.png
    """


def _half_sizes(values: tuple[float, ...]) -> tuple[float, ...]:
    return tuple(values) if values else (0.2, 0.0)


@cli.command()
@click.option("--trajectories", type=PositiveInt(1), default=48020, show_default=True,
              help="Number of throws (the paper uses 48020).")
@click.option("--seed", type=PositiveInt(0), default=0, show_default=True,
              help="Seed of the random generator.")
@click.option("--theta-rad", "theta", cls=RenamedOption, old="--theta", type=float, default=0.3,
              show_default=True,
              help="θ of the 'optimal' method, radians in [0, π/2].")
@click.option("--half-size", "-R", "half_sizes", type=NONNEGATIVE, multiple=True,
              help="R of the parallelepipedic method, metres; repeat for several "
                   "[default: 0.2 and 0].")
@click.option("--reading", type=click.Choice(READINGS), default=Reading.CROSS_PLANES.value,
              show_default=True, help="Reading of the paper's x', y', z' (docs/avoid.md).")
@click.option("--baseline-trajectories", type=PositiveInt(1), default=None,
              help="Decide only the first N throws by gradient descent (its time and "
                   "statistics are over those) [default: all].")
@click.option("--g", "g", type=POSITIVE, default=G_STANDARD, show_default=True, help="Gravity, m/s^2.")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False), default=None,
              help="Write a Figure 3-style picture of the first two throws (png, pdf, svg).")
@click.option("--force", is_flag=True, help="Overwrite the --plot file if it exists.")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output on stdout.")
def compare(trajectories: int, seed: int, theta: float, half_sizes: tuple[float, ...],
            reading: str, baseline_trajectories: int | None, g: float, plot_path: str | None,
            force: bool, as_json: bool) -> None:
    """Run both methods on seeded throws and print Tables 1-3 (§2.3).

    Throws come from the documented distribution of avoid.trajectories (1.5-3.5 m from the
    robot, aimed at it); for each method: the mean time per decision and the mean, variance
    and median of d·v_opt. JSON keys per method: time_s, dot_mean, dot_var, dot_median.

    \b
    Example:
      avoid compare --trajectories 48020 --seed 0 --theta-rad 0.3 --plot fig3.png
      avoid compare --reading first-contact --json
    """
    with Outputs(force=force) as outputs:
        if plot_path is not None:
            outputs.file(check_figure_path(plot_path, force), "--plot")
        config = CompareConfig(trajectories=trajectories, seed=seed, theta=theta,
                               half_sizes_m=_half_sizes(half_sizes), reading=reading,
                               baseline_trajectories=baseline_trajectories,
                               distribution=ThrowDistribution(g=g))
        result = run_comparison(config)
        if plot_path is not None:
            k = min(2, trajectories)
            figure3(outputs.stage(plot_path), result.p0_m[:k], result.v0_mps[:k],
                    theta=theta, half_size_m=config.half_sizes_m[0], reading=reading, g=g,
                    fmt=Path(plot_path).suffix.lstrip(".").lower())
    if as_json:
        payload = result.as_dict()
        if plot_path is not None:
            payload["plot"] = plot_path
        echo_json(payload)
    else:
        click.echo(format_tables(result))
        if plot_path is not None:
            click.echo(f"wrote {plot_path}")


@cli.command()
@click.option("--position", type=float, nargs=3, required=True, metavar="X Y Z",
              help="Ball position in the paper frame P (x right, y forward, z up), metres.")
@click.option("--velocity", type=float, nargs=3, required=True, metavar="VX VY VZ",
              help="Ball velocity, m/s.")
@click.option("--theta-rad", "theta", cls=RenamedOption, old="--theta", type=float, default=0.3,
              show_default=True,
              help="θ of the 'optimal' method, radians in [0, π/2].")
@click.option("--half-size", "-R", "half_size", type=NONNEGATIVE, default=0.2,
              show_default=True, help="R of the parallelepipedic method, metres.")
@click.option("--reading", type=click.Choice(READINGS), default=Reading.CROSS_PLANES.value,
              show_default=True, help="Reading of the paper's x', y', z'.")
@click.option("--measurements", type=PositiveInt(0), default=4, show_default=True,
              help="Measurements the Kalman filter has had.")
@click.option("--fear-radius", type=POSITIVE, default=0.5, show_default=True,
              help="Fear factor r: radius of the sphere around the robot, metres.")
@click.option("--reaction-time-s", "reaction_time", cls=RenamedOption, old="--reaction-time",
              type=POSITIVE, default=0.5, show_default=True,
              help="Reaction time t: look-ahead horizon, seconds.")
@click.option("--g", "g", type=POSITIVE, default=G_STANDARD, show_default=True, help="Gravity, m/s^2.")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output on stdout.")
def decide(position: tuple[float, float, float], velocity: tuple[float, float, float],
           theta: float, half_size: float, reading: str, measurements: int, fear_radius: float,
           reaction_time: float, g: float, as_json: bool) -> None:
    """Decide for one ball state: trigger, closest point and both directions.

    \b
    Example:
      avoid decide --position 0 2 0.5 --velocity 0 -5 1.5 --theta-rad 0.3
    """
    theta = check_theta(theta)
    check_ball_state(position, velocity)
    p, v = np.array(position), np.array(velocity)
    trig = should_trigger(p, v, measurements, TriggerConfig(fear_radius, reaction_time, g=g))
    d_opt, cp = decide_optimal(p, v, theta, g)
    d_par = decide_parallelepiped(p, v, half_size, g, reading)
    payload = {
        "triggered": bool(trig[0]),
        "closest_t_s": float(cp.t_s[0]),
        "closest_distance_m": float(cp.distance_m[0]),
        "closest_point_m": cp.r_m[0],
        "optimal_direction": d_opt[0],
        "parallelepiped_direction": d_par[0],
    }
    if as_json:
        echo_json(payload)
        return
    click.echo(f"triggered                 {'yes' if payload['triggered'] else 'no'} "
               f"(r = {fear_radius:g} m within t = {reaction_time:g} s, "
               f"{measurements} measurements)")
    click.echo(f"closest point             t = {cp.t_s[0]:.4f} s, distance "
               f"{cp.distance_m[0]:.4f} m, at {np.round(cp.r_m[0], 4).tolist()} m")
    click.echo(f"optimal direction         {np.round(d_opt[0], 4).tolist()} (θ = {theta:g})")
    click.echo(f"parallelepipedic          {np.round(d_par[0], 4).tolist()} "
               f"(R = {half_size:g}, {reading})")


def main() -> None:
    main_exit(cli, "avoid")
