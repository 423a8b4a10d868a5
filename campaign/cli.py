"""``campaign``: run a whole measurement campaign (thin CLI over :mod:`campaign.runner`)."""

from __future__ import annotations

from pathlib import Path

import click

from campaign.errors import CampaignError
from campaign.graph import KINDS
from hitme.cli import NONNEGATIVE, PositiveInt, dumps_json, echo_json, is_quiet, main_exit

PROG = "campaign"


@click.group()
def cli() -> None:
    """Many experiments, every stage, one report — on Dask, from a laptop to a cluster."""


def _summary_lines(outcome, report) -> list[str]:
    lines = []
    for e in outcome.experiments:
        if e.ok:
            lines.append(f"{e.name}: ok — " + ", ".join(f"{s.stage} {s.status}" for s in e.stages))
        else:
            f = e.failure
            lines.append(f"{e.name}: FAILED at {f.stage}: {f.reason}" if f else
                         f"{e.name}: FAILED")
    c = outcome.counts()
    lines.append(f"stages: {c['ran']} ran, {c['cached']} cached, {c['failed']} failed, "
                 f"{c['skipped']} skipped ({outcome.where}, {outcome.submitted} task(s))")
    if report.status == "none":
        lines.append("campaign report: none (no experiment completed)")
    else:
        lines.append(f"campaign report {report.status}: "
                     + ", ".join(str(p) for p in report.paths))
    return lines


@cli.command("run")
@click.argument("manifest", type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--outdir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Output folder: one sub-folder per experiment, and the campaign report.")
@click.option("--serial", is_flag=True, help="Run the stages one after the other in this "
              "process (no Dask cluster).")
@click.option("--scheduler", default=None, metavar="tcp://HOST:PORT",
              help="Use an existing Dask scheduler (its workers must see the same paths).")
@click.option("--cluster", type=click.Choice(["slurm", "pbs", "sge"]), default=None,
              help="Start workers through the HPC queue (needs the 'hpc' extra, dask-jobqueue).")
@click.option("--jobs", type=PositiveInt(1), default=1, show_default=True,
              help="With --cluster: how many queue jobs to start.")
@click.option("--workers", type=PositiveInt(1), default=None,
              help="LocalCluster worker processes [default: the machine's cores].")
@click.option("--force", "force", multiple=True, metavar="[EXPERIMENT:]STAGE",
              help=f"Redo this stage ({', '.join(KINDS)} or all), in every experiment or in "
                   "the one named, and the stages that depend on it, even when cached; "
                   "repeatable.")
@click.option("--bootstrap", type=PositiveInt(0), default=1000, show_default=True,
              help="Replicates of the pooled intervals (resampled by throw across experiments).")
@click.option("--seed", type=PositiveInt(0), default=0, show_default=True,
              help="Seed of the pooled bootstrap.")
@click.option("--confidence", type=NONNEGATIVE, default=0.95, show_default=True,
              help="Confidence level of the pooled intervals, in (0, 1).")
@click.option("--dry-run", is_flag=True, help="Only say which stages would run.")
@click.option("--json", "as_json", is_flag=True, help="Print the run's summary as JSON.")
def run_cmd(manifest, outdir, serial, scheduler, cluster, jobs, workers, force, bootstrap,
            seed, confidence, dry_run, as_json) -> int:
    """Run every stage of every experiment of MANIFEST (campaign.toml) that is not cached.

    Each experiment's outputs go to OUTDIR/<name>/, exactly as the single commands write
    them; the campaign report to OUTDIR/campaign.{pdf,json,md}. Exit 0 when every
    experiment ran, 1 when some failed (each with its reason), 2 for a bad manifest.

    \b
    Example:
      simulate campaign -o sim --experiments 4
      campaign run sim/campaign.toml -o out/
      campaign run sim/campaign.toml -o out/ --scheduler tcp://10.0.0.5:8786
    """
    from campaign.manifest import load_manifest
    from campaign.report import ReportSettings, write_campaign_report
    from campaign.runner import Where, dry_run_plan, make_plan, run_campaign
    from hitme.fileio import write_text_atomic

    if not 0 < confidence < 1:
        raise click.BadParameter("must be in (0, 1)", param_hint="--confidence")
    quiet = is_quiet()  # -q: no progress bar, no dashboard line
    where = Where(serial=serial, scheduler=scheduler, cluster=cluster, workers=workers,
                  jobs=jobs)
    where.check()
    m = load_manifest(manifest)
    kinds = frozenset(force)
    make_plan(m, outdir, kinds)  # a bad --force is refused before anything runs
    if outdir.exists() and not outdir.is_dir():
        raise CampaignError("exists and is not a folder", str(outdir))
    if dry_run:
        plan = dry_run_plan(m, outdir, kinds)
        if as_json:
            echo_json(plan)
        else:
            click.echo(f"{len(plan['to_run'])} stage(s) to run, {len(plan['cached'])} cached")
            for s in plan["to_run"]:
                click.echo(f"  run {s}")
        return 0
    def dashboard(link: str) -> None:
        if not quiet:
            click.echo(f"campaign: Dask dashboard at {link}", err=True)

    outcome = run_campaign(m, outdir, where, kinds, show_progress=not quiet,
                           on_dashboard=dashboard)
    outdir.mkdir(parents=True, exist_ok=True)  # (after the cluster answered: a bad address
    # or queue leaves nothing behind)
    report = write_campaign_report(m, outcome, outdir, ReportSettings(bootstrap, seed, confidence),
                                   force=bool(kinds))
    summary = {**outcome.to_json(), "campaign_report": {
        "status": report.status, "files": [str(p) for p in report.paths]}}
    (outdir / ".campaign").mkdir(exist_ok=True)
    write_text_atomic(outdir / ".campaign" / "last-run.json", dumps_json(summary) + "\n")
    if as_json:
        echo_json(summary)
    else:
        for line in _summary_lines(outcome, report):
            click.echo(line)
    return 0 if outcome.ok else 1


def main() -> None:
    main_exit(cli, PROG)


__all__ = ["cli", "main"]
