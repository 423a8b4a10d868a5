"""Each experiment's stages: the command line a person would type, its inputs, outputs, order.

``annotate bounces`` → (``annotate review --decisions`` when the manifest has decisions) →
``estimate truth``; ``track run`` once per tracker; ``report compare`` after the bounces, the
truth and every run. Every stage runs in the experiment's own folder, writing its outputs
there under the names below (relative, as a person in that folder would), reading its inputs
by absolute path.

Outputs of one experiment (``OUT/<folder>/``): ``bounces.csv``, ``annotate.json`` (the
``--json`` summary), ``reviewed.csv`` and ``review.json`` (with decisions), ``truth.csv`` and
``estimate.json``, ``run_<tracker>.csv`` and ``track_<tracker>.json``, ``report.pdf``,
``metrics.json``, ``table.md``; and the campaign's own ``.campaign/`` records.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from campaign.manifest import Experiment

KINDS = ("annotate", "review", "estimate", "track", "report")
DEFAULT_TRUTH_RATE_HZ = "200"
SAMPLES_FILE = ".campaign/report-samples.npz"


@dataclass(frozen=True)
class InputRef:
    """An input file in a command line (its path on the shared file system at run time)."""

    role: str


@dataclass(frozen=True)
class StageSpec:
    """One stage of one experiment, fully determined by the manifest.

    Attributes
    ----------
    experiment : str
    stage : str
        Unique within the experiment: ``annotate``, ``review``, ``estimate``,
        ``track-<tracker>``, ``report``.
    kind : str
        One of :data:`KINDS` (what ``--force`` names).
    command : tuple of str
        The console script and its subcommand, e.g. ``("annotate", "bounces")``.
    args : tuple of (str or InputRef)
    inputs : tuple of (role, Path)
        Absolute paths; an upstream stage's output is a path in ``folder``.
    outputs : tuple of str
        Files the stage writes in ``folder`` (always).
    optional_outputs : tuple of str
        Files it may write (``reviewed.rejected.csv``).
    stdout_to : str, optional
        The file the tool's ``--json`` stdout is saved to.
    deps : tuple of str
        Stages of the same experiment that must finish first.
    folder : Path
    merge : str, optional
        An output that is merged into (``annotate bounces --merge``) rather than replaced.
    editable : tuple of str
        Outputs a person may edit (kept when changed: see :func:`campaign.cache.decide`).
    """

    experiment: str
    stage: str
    kind: str
    command: tuple[str, ...]
    args: tuple[str | InputRef, ...]
    inputs: tuple[tuple[str, Path], ...]
    outputs: tuple[str, ...]
    folder: Path
    optional_outputs: tuple[str, ...] = ()
    stdout_to: str | None = None
    deps: tuple[str, ...] = ()
    merge: str | None = None
    editable: tuple[str, ...] = ()

    @property
    def tool(self) -> str:
        return " ".join(self.command)

    def key_args(self) -> tuple[str, ...]:
        """The command line with inputs as ``{role}`` placeholders (for the cache key)."""
        return tuple(f"{{{a.role}}}" if isinstance(a, InputRef) else a for a in self.args)

    def argv(self) -> list[str]:
        """The command line with the inputs' paths: an upstream output relative to the
        experiment's folder (where the tool runs, as a person in that folder would type it),
        anything else absolute."""
        paths = {role: _relative_to(p, self.folder) for role, p in self.inputs}
        return [paths[a.role] if isinstance(a, InputRef) else a for a in self.args]

    @property
    def all_outputs(self) -> tuple[str, ...]:
        return (*self.outputs, *self.optional_outputs)


def _relative_to(path: Path, folder: Path) -> str:
    try:
        return str(path.relative_to(folder))
    except ValueError:
        return str(path)


def experiment_stages(e: Experiment, out_dir: Path) -> tuple[StageSpec, ...]:
    """The stages of ``e`` in an order that respects their dependencies.

    Parameters
    ----------
    e : Experiment
    out_dir : Path
        The campaign's output folder (absolute).
    """
    folder = out_dir / e.folder
    d = repr(float(e.ball_diameter_m))
    spec = lambda **kw: StageSpec(experiment=e.name, folder=folder, **kw)  # noqa: E731
    ann_inputs = [("video", e.overhead_video), ("grid", e.grid)]
    ann_args: list[str | InputRef] = [InputRef("video"), "--grid", InputRef("grid")]
    if e.overhead_camera is not None:
        ann_inputs.append(("camera", e.overhead_camera))
        ann_args += ["--camera", InputRef("camera")]
    ann_args += ["--ball-diameter", d, "-o", "bounces.csv", "--json", *e.annotate_args]
    stages = [spec(stage="annotate", kind="annotate", command=("annotate", "bounces"),
                   args=tuple(ann_args), inputs=tuple(ann_inputs),
                   outputs=("bounces.csv", "annotate.json"), stdout_to="annotate.json",
                   merge="bounces.csv", editable=("bounces.csv",))]
    bounces, bounce_stage = "bounces.csv", "annotate"
    if e.decisions is not None:
        stages.append(spec(
            stage="review", kind="review", command=("annotate", "review"),
            args=(InputRef("bounces"), "--decisions", InputRef("decisions"), "--video",
                  InputRef("video"), "-o", "reviewed.csv", "--json", *e.review_args),
            inputs=(("bounces", folder / "bounces.csv"), ("decisions", e.decisions),
                    ("video", e.overhead_video)),
            outputs=("reviewed.csv", "review.json"), optional_outputs=("reviewed.rejected.csv",),
            stdout_to="review.json", deps=("annotate",)))
        bounces, bounce_stage = "reviewed.csv", "review"
    est_args = list(e.estimate_args)
    if "--rate" not in est_args:
        est_args += ["--rate", DEFAULT_TRUTH_RATE_HZ]
    stages.append(spec(
        stage="estimate", kind="estimate", command=("estimate", "truth"),
        args=(InputRef("bounces"), "--ball-diameter", d, "-o", "truth.csv", "--json", *est_args),
        inputs=(("bounces", folder / bounces),), outputs=("truth.csv", "estimate.json"),
        stdout_to="estimate.json", deps=(bounce_stage,)))
    track_stages, run_inputs = _track_stages(e, folder, d, spec)
    stages += track_stages
    stages.append(spec(
        stage="report", kind="report", command=("report", "compare"),
        args=(*(InputRef(r) for r, _ in run_inputs), "--bounces", InputRef("bounces"),
              "--ball-diameter", d, "--camera", InputRef("camera"), "-o", "report.pdf",
              "--json-out", "metrics.json", "--table", "table.md", *e.report_args),
        inputs=(*run_inputs, ("bounces", folder / bounces), ("camera", e.webcam_camera)),
        outputs=("report.pdf", "metrics.json", "table.md", SAMPLES_FILE),
        deps=("estimate", *(s.stage for s in track_stages))))
    return tuple(stages)


def _track_stages(e: Experiment, folder: Path, d: str,
                  spec) -> tuple[list[StageSpec], list[tuple[str, Path]]]:
    """One ``track run`` stage per tracker (none with given runs), and the runs to report."""
    if e.webcam_video is None:
        return [], [(f"run:{n}", p) for n, p in e.runs]
    stages, runs = [], []
    for t in e.trackers:
        name = f"run_{t.name}.csv"
        stages.append(spec(
            stage=f"track-{t.name}", kind="track", command=("track", "run"),
            args=(InputRef("video"), "--camera", InputRef("camera"), "--ball-diameter", d,
                  "-o", name, "--json", *t.args),
            inputs=(("video", e.webcam_video), ("camera", e.webcam_camera)),
            outputs=(name, f"track_{t.name}.json"), stdout_to=f"track_{t.name}.json"))
        runs.append((f"run:{t.name}", folder / name))
    return stages, runs


def downstream(stages: tuple[StageSpec, ...], kinds: frozenset[str]) -> frozenset[str]:
    """The stages of kind in ``kinds`` and every stage that depends on one of them.

    Examples
    --------
    >>> from campaign.manifest import Experiment, Tracker
    >>> e = Experiment("a", "a", Path("/o.mp4"), Path("/g.json"), Path("/w.yaml"),
    ...                webcam_video=Path("/w.mp4"), trackers=(Tracker("paper", ()),))
    >>> sorted(downstream(experiment_stages(e, Path("/out")), frozenset({"estimate"})))
    ['estimate', 'report']
    """
    out = {s.stage for s in stages if s.kind in kinds}
    for s in stages:  # topological order: one pass suffices
        if any(d in out for d in s.deps):
            out.add(s.stage)
    return frozenset(out)


__all__ = ["KINDS", "InputRef", "SAMPLES_FILE", "StageSpec", "downstream", "experiment_stages"]
