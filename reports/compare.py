"""``report compare``: score one or more tracker runs against the truth (the library entry).

:func:`compare` validates every input, puts each run into frame G, finds its clock offset,
associates its samples with the analytic truth, and computes the metrics of
:mod:`reports.metrics`; it returns a :class:`CompareResult` and writes nothing.
:func:`render_outputs` turns a result into the bytes of every requested file, and
:func:`write_outputs` writes them — so a problem anywhere leaves no partial output.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np

import hitme
from estimate.truth_model import Truth, TruthAtTimes, truth_from_bounces, truth_from_table
from hitme.ballistics import DEFAULT_BALL_DIAMETER_M, G_STANDARD
from hitme.camera import RobotPose
from hitme.fileio import sha256_file
from hitme.limits import check_ball_diameter
from hitme.outputs import Outputs
from hitme.tables import LengthUnit, RunTable, load_bounces, load_run, load_truth
from reports.clock import OffsetEstimate, estimate_offset, given_offset
from reports.errors import AssociationError, ReportError
from reports.geometry import (
    DEFAULT_POSE,
    Placement,
    RunFrame,
    fit_rigid,
    pose_angles_deg,
    pose_from_rigid,
)
from reports.metrics import (
    DDOF,
    METRICS,
    MIN_THROWS_FOR_CI,
    TABLE4_KEYS,
    Associated,
    PairedDifference,
    RunMetrics,
    compute_metrics,
    paired_difference,
)
from reports.runs import backward_euler_velocity
from reports.tables import TableFormat

TABLE_FORMATS = {".tex": TableFormat.LATEX, ".md": TableFormat.MARKDOWN, ".csv": TableFormat.CSV}
ALIGN_ITERATIONS = 5


@dataclass(frozen=True)
class CompareConfig:
    """Every setting of a comparison (printed on the report's title page).

    Attributes
    ----------
    runs : tuple of Path
        The trackers' ``run.csv`` files.
    truth, bounces : Path, optional
        Exactly one: a ``truth.csv`` (samples) or a ``bounces.csv`` (flights).
    camera_pose : RobotPose, optional
        P -> G; the paper's set-up (:data:`reports.geometry.DEFAULT_POSE`) when omitted.
    time_offset_s : float
        Truth clock = tracker clock + offset (the search centre with ``estimate_offset``).
    estimate_offset : bool
        Estimate each run's offset within ``± offset_window_s``.
    frame : RunFrame
        The runs' frame (``"P"`` or ``"G"`` are accepted).
    units : LengthUnit
        The runs' length unit (``"m"`` or ``"mm"`` are accepted).
    align : bool
        Fit the pose P -> G by least squares (reported as such: it hides error).
    strict : bool
        NaN rows are an error rather than a warned drop.
    ball_diameter_m : float, optional
        With ``bounces``: model the ball centre at D/2 above the floor at each bounce (the
        centre a tracker measures); the project's one ball diameter
        (:data:`hitme.ballistics.DEFAULT_BALL_DIAMETER_M`) when omitted.
    default_sigma_m, default_sigma_s : float, optional
        With ``bounces`` lacking sigma columns (a hand-clicked list): the floor points' and
        times' 1-sigma (:func:`hitme.tables.with_default_sigmas`).
    n_bootstrap, seed, confidence :
        The throw bootstrap.
    """

    runs: tuple[Path, ...]
    truth: Path | None = None
    bounces: Path | None = None
    camera_pose: RobotPose | None = None
    time_offset_s: float = 0.0
    estimate_offset: bool = False
    offset_window_s: float = 0.5
    frame: RunFrame = RunFrame.P
    units: LengthUnit = LengthUnit.M
    align: bool = False
    strict: bool = False
    ball_diameter_m: float | None = None
    g: float = G_STANDARD
    default_sigma_m: float | None = None
    default_sigma_s: float | None = None
    n_bootstrap: int = 1000
    seed: int = 0
    confidence: float = 0.95

    def __post_init__(self) -> None:
        if not self.runs:
            raise ReportError("give at least one run.csv")
        if (self.truth is None) == (self.bounces is None):
            raise ReportError("give exactly one of --truth truth.csv or --bounces bounces.csv")
        if self.ball_diameter_m is not None and self.bounces is None:
            raise ReportError("--ball-diameter applies to --bounces only (a truth.csv has its "
                              "model already: estimate truth --ball-diameter)")
        if self.bounces is not None:  # the centre a tracker measures, D/2 above the floor
            object.__setattr__(self, "ball_diameter_m", check_ball_diameter(
                DEFAULT_BALL_DIAMETER_M if self.ball_diameter_m is None else self.ball_diameter_m))
        try:
            object.__setattr__(self, "frame", RunFrame(self.frame))
        except ValueError:
            raise ValueError(f"frame must be 'P' or 'G', got {self.frame!r}") from None
        object.__setattr__(self, "units", LengthUnit(self.units))
        if not 0 < self.confidence < 1:
            raise ValueError(f"confidence must be in (0, 1), got {self.confidence}")

    def settings(self) -> dict:
        """The settings as plain values (for the title page and the JSON)."""
        pose = self.camera_pose
        return {
            "frame": self.frame.value,
            "units": self.units.value,
            "camera_pose": None if pose is None else {
                "position_m": [float(v) for v in pose.position_m],
                **dict(zip(("yaw_deg", "pitch_deg", "roll_deg"),
                           pose_angles_deg(pose.rotation_g_from_p()), strict=True)),
            },
            "align": self.align,
            "estimate_offset": self.estimate_offset,
            **({"offset_search_centre_s": self.time_offset_s,
                "offset_half_window_s": self.offset_window_s}
               if self.estimate_offset else {"time_offset_s": self.time_offset_s}),
            "strict": self.strict,
            **({"ball_diameter_m": self.ball_diameter_m} if self.bounces is not None else {}),
            **({"default_sigma_m": self.default_sigma_m} if self.default_sigma_m else {}),
            **({"default_sigma_s": self.default_sigma_s} if self.default_sigma_s else {}),
            "g_mps2": self.g,
            "bootstrap_replicates": self.n_bootstrap,
            "bootstrap_resampling_unit": "throw",
            "bootstrap_seed": self.seed,
            "confidence": self.confidence,
            "variance_ddof": DDOF,
        }


def config_from_options(options: Mapping[str, Any]) -> CompareConfig:
    """The :class:`CompareConfig` of ``report compare``'s parsed options (its click parameter
    names: ``runs``, ``truth``, ``bounces``, ``camera_pose``, ``camera_file``, ``time_offset``,
    ...), so that the command and a campaign's pooling build it the same way.

    Raises
    ------
    ReportError
        ``--camera`` and ``--camera-pose`` together, or a camera file without a pose.
    """
    from hitme.camerafile import load_camera
    from hitme.cli import default_sigmas
    from reports.geometry import parse_pose

    o = options
    if o["camera_file"] is not None and o["camera_pose"] is not None:
        raise ReportError("give --camera or --camera-pose, not both")
    pose = parse_pose(o["camera_pose"]) if o["camera_pose"] else None
    if o["camera_file"] is not None:
        cam = load_camera(o["camera_file"])
        if not cam.has_pose:
            raise ReportError("camera file has no pose (rvec, tvec); use --camera-pose",
                              str(o["camera_file"]))
        pose = cam.robot_pose()
    return CompareConfig(
        runs=tuple(o["runs"]), truth=o["truth"], bounces=o["bounces"], camera_pose=pose,
        time_offset_s=0.0 if o["time_offset"] is None else o["time_offset"],
        estimate_offset=o["estimate_offset"], offset_window_s=o["offset_window"],
        frame=o["frame"], units=o["units"], align=o["align"], strict=o["strict"],
        ball_diameter_m=o["ball_diameter"], g=o["g"], n_bootstrap=o["bootstrap"],
        **default_sigmas(o.get("default_sigma_mm"), o.get("default_sigma_ms")),
        seed=o["seed"], confidence=o["confidence"],
    )


@dataclass(frozen=True)
class RunResult:
    """One run, scored.

    Attributes
    ----------
    name : str
    run : hitme.tables.RunTable
    placement : Placement
    offset : OffsetEstimate
    truth_mode : str
        How the truth was evaluated (``bounces``, ``exact`` or ``ballistic``).
    velocity_source : str
        ``"run"`` or ``"backward Euler"`` (§4.2).
    n_excluded : int
        Tracker samples outside every flight.
    associated : Associated
    metrics : RunMetrics
    """

    name: str
    run: RunTable
    placement: Placement
    offset: OffsetEstimate
    truth_mode: str
    velocity_source: str
    n_excluded: int
    associated: Associated
    metrics: RunMetrics
    flight: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0, np.int64))
    rows: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0, np.int64))
    """Index in ``run`` of each associated sample."""


@dataclass(frozen=True)
class CompareResult:
    """A whole comparison: inputs, settings, each run's scores, paired differences."""

    config: CompareConfig
    inputs: tuple[tuple[str, str, str], ...]
    runs: tuple[RunResult, ...]
    paired: tuple[PairedDifference, ...]
    warnings: tuple[str, ...]
    version: str = hitme.__version__
    ci_warnings: tuple[str, ...] = ()
    """The warnings about intervals resting on too few throws (also in ``warnings``; the
    PDF puts them at the top of page 1)."""

    def to_json(self) -> dict:
        """The metrics JSON: per-run keys include the five Table 4 rows, SI units."""
        runs = {}
        for r in self.runs:
            d = {k: r.metrics[k].value for k in TABLE4_KEYS}
            d["ci95" if self.config.confidence == 0.95 else "ci"] = {
                m.key: [r.metrics[m.key].ci_low, r.metrics[m.key].ci_high] for m in METRICS
            }
            d["metrics"] = {m.key: r.metrics[m.key].value for m in METRICS}
            d.update(
                file=str(r.run.path),
                time_offset_s=r.offset.offset_s,
                time_offset_se_s=r.offset.se_s,
                time_offset_method=r.offset.method,
                time_offset_coarse_s=r.offset.coarse_s,
                truth_mode=r.truth_mode,
                velocity_source=r.velocity_source,
                placement=r.placement.describe(),
                n_rows_dropped=r.run.dropped_rows,
                n_tracker_samples=r.run.n,
                n_associated=r.associated.n,
                n_excluded_outside_flights=r.n_excluded,
            )
            runs[r.name] = d
        return {
            "tool": "report compare",
            "version": self.version,
            "units": "SI (m, s, m/s)",
            "frame": "G",
            "ddof": DDOF,
            "settings": self.config.settings(),
            "inputs": [{"role": a, "path": b, "sha256": c} for a, b, c in self.inputs],
            "runs": runs,
            "paired_differences": [
                {"a": p.run_a, "b": p.run_b, "throws": list(p.throws),
                 **{k: {"value": p.values[k].value,
                        "ci": [p.values[k].ci_low, p.values[k].ci_high],
                        "verdict": p.verdict(k)} for k in TABLE4_KEYS}}
                for p in self.paired
            ],
            "warnings": list(self.warnings),
        }


def _unique_names(paths: tuple[Path, ...]) -> list[str]:
    names = [p.stem for p in paths]
    if len(set(names)) == len(names):
        return names
    names = [f"{p.parent.name}/{p.stem}" for p in paths]
    return names if len(set(names)) == len(names) else [f"{i + 1}:{p.stem}" for i, p in
                                                        enumerate(paths)]


def _place(run: RunTable, cfg: CompareConfig, truth: Truth, warnings: list[str]):
    """Pose, offset and association of one run; alternates with the fit when ``align``."""
    if cfg.frame is RunFrame.G:
        camera = cfg.camera_pose.position_m if cfg.camera_pose is not None else np.zeros(3)
        placement = Placement(RunFrame.G, None, "run in G", np.asarray(camera, float))
        if cfg.camera_pose is None:
            warnings.append(
                f"{run.path}: run in frame G without --camera-pose; ranges and camera rays are "
                "measured from the grid origin"
            )
    elif cfg.camera_pose is not None:
        placement = Placement(RunFrame.P, cfg.camera_pose, "given", cfg.camera_pose.position_m)
    else:
        placement = Placement(RunFrame.P, DEFAULT_POSE, "default", DEFAULT_POSE.position_m)
        if not cfg.align:
            warnings.append(
                f"{run.path}: no --camera-pose; assuming the paper's set-up (camera at grid "
                "vertex (0, 0, 0), yaw 45 deg, level)"
            )
    iterations = ALIGN_ITERATIONS if cfg.align else 1
    offset = given_offset(cfg.time_offset_s)
    search = truth.for_search() if cfg.estimate_offset else truth
    for _ in range(iterations):
        pos_g = placement.to_grid(run.position_m)
        if cfg.estimate_offset:
            offset = estimate_offset(
                search, run.t_s, pos_g, centre_s=cfg.time_offset_s,
                half_window_s=cfg.offset_window_s,
            )
        at: TruthAtTimes = truth.evaluate(run.t_s + offset.offset_s)
        if cfg.align:
            m = at.in_flight
            if m.sum() < 3:
                break
            rot, trans = fit_rigid(run.position_m[m], at.position_m[m])
            pose = pose_from_rigid(rot, trans)
            res = run.position_m[m] @ rot.T + trans - at.position_m[m]
            rms = float(np.sqrt(np.mean(np.sum(res**2, axis=1))))
            placement = Placement(cfg.frame, pose, "aligned", pose.position_m, rms)
    if cfg.align and placement.source != "aligned":
        raise AssociationError("--align: fewer than 3 tracker samples inside a flight", str(run.path))
    return placement, offset, at


def _score_run(run: RunTable, name: str, cfg: CompareConfig, truth: Truth,
               warnings: list[str]) -> RunResult:
    placement, offset, at = _place(run, cfg, truth, warnings)
    m = at.in_flight
    n_in = int(m.sum())
    if n_in < 2:
        t0, t1 = run.t_s[0] + offset.offset_s, run.t_s[-1] + offset.offset_s
        s0, s1 = truth.span_s
        raise AssociationError(
            f"no overlap in time with the truth: run covers {t0:.3f}-{t1:.3f} s on the truth "
            f"clock (offset {offset.offset_s:+.4g} s), truth flights cover {s0:.3f}-{s1:.3f} s; "
            "check --time-offset or use --estimate-offset",
            str(run.path),
        )
    n_excl = run.n - n_in
    if n_excl > 0.5 * run.n:
        warnings.append(
            f"{run.path}: {n_excl} of {run.n} tracker samples are outside every flight and excluded"
        )
    pos_g = placement.to_grid(run.position_m)
    if run.has_velocity:
        vel_g, vsrc = placement.vectors_to_grid(run.velocity_mps), "run"
    else:
        vel_g, vsrc = backward_euler_velocity(run.t_s, pos_g), "backward Euler"
    # An estimated clock offset is part of the truth's uncertainty at each tracker sample:
    # x(t + δ) moves by v σ_δ and v(t + δ) by g σ_δ (vertically), added in quadrature.
    sig_p, sig_v = at.sigma_position_m[m], at.sigma_velocity_mps[m]
    if offset.se_s > 0:
        sig_p = np.hypot(sig_p, at.velocity_mps[m] * offset.se_s)
        sig_v = np.hypot(sig_v, np.array([0.0, 0.0, truth.g]) * offset.se_s)
    a = Associated(
        t_s=run.t_s[m] + offset.offset_s,
        throw=at.throw[m],
        position_est_m=pos_g[m],
        position_true_m=at.position_m[m],
        velocity_est_mps=vel_g[m],
        velocity_true_mps=at.velocity_mps[m],
        sigma_position_m=sig_p,
        sigma_velocity_mps=sig_v,
        delta_v_mps=at.delta_v_mps[m],
        camera_g_m=np.asarray(placement.camera_g_m, dtype=np.float64),
    )
    metrics = compute_metrics(a, n_boot=cfg.n_bootstrap, seed=cfg.seed, level=cfg.confidence)
    return RunResult(name, run, placement, offset, at.mode, vsrc, n_excl, a, metrics, at.flight[m],
                     np.flatnonzero(m))


def compare(cfg: CompareConfig) -> CompareResult:
    """Score every run of ``cfg`` against its truth.

    Raises
    ------
    ReportError
        Any bad input (each names its file); nothing has been written.
    """
    warnings: list[str] = []
    if cfg.truth is not None:
        sampled = truth_from_table(load_truth(cfg.truth), cfg.g)
        truth: Truth = sampled
        inputs = [("truth", str(cfg.truth), sha256_file(cfg.truth))]
        rec = sampled.recorded_offset_s
        if np.isfinite(rec) and not cfg.estimate_offset and abs(rec - cfg.time_offset_s) > 1e-6:
            warnings.append(
                f"{cfg.truth}: sampled with a clock offset of {rec:+.6g} s (t_truth_s - t_s) "
                f"but the report uses {cfg.time_offset_s:+.6g} s; pass --time-offset {rec:.6g}?"
            )
    else:
        table = load_bounces(cfg.bounces, default_sigma_m=cfg.default_sigma_m,
                             default_sigma_s=cfg.default_sigma_s)
        truth = truth_from_bounces(table, 0.5 * cfg.ball_diameter_m, cfg.g)
        inputs = [("bounces", str(cfg.bounces), sha256_file(cfg.bounces))]
    runs = []
    for path, name in zip(cfg.runs, _unique_names(cfg.runs), strict=True):
        run = load_run(path, units=cfg.units, strict=cfg.strict, name=name)
        warnings.extend(run.warnings)
        inputs.append(("run", str(path), sha256_file(path)))
        runs.append(run)
    results = tuple(_score_run(run, run.name, cfg, truth, warnings) for run in runs)
    ci_warnings = tuple(w for w in (_few_throws(r, cfg) for r in results) if w)
    warnings.extend(ci_warnings)
    paired = tuple(
        paired_difference(a.associated, b.associated, a.name, b.name, n_boot=cfg.n_bootstrap,
                          seed=cfg.seed, level=cfg.confidence)
        for a, b in combinations(results, 2)
    )
    return CompareResult(cfg, tuple(inputs), results, paired, tuple(warnings),
                         ci_warnings=ci_warnings)


def _few_throws(r: RunResult, cfg: CompareConfig) -> str | None:
    """A warning when ``r``'s intervals rest on fewer than :data:`MIN_THROWS_FOR_CI` throws."""
    k = int(r.metrics["n_throws"].value)
    if not cfg.n_bootstrap or k >= MIN_THROWS_FOR_CI:
        return None
    if k <= 1:
        return f"{r.run.path}: only one throw; no bootstrap confidence intervals"
    return (f"{r.run.path}: the confidence intervals rest on {k} throws (fewer than "
            f"{MIN_THROWS_FOR_CI}): a throw bootstrap this small is unstable; read them as "
            "indicative only")


@dataclass(frozen=True)
class OutputRequest:
    """Where to write: the PDF, optionally the JSON, tables (format by suffix), a page-1 PNG,
    the per-sample errors (``samples_csv``) and a folder of TUM trajectories (``tum_dir``)."""

    pdf: Path
    json: Path | None = None
    tables: tuple[Path, ...] = ()
    preview_png: Path | None = None
    force: bool = False
    samples_csv: Path | None = None
    tum_dir: Path | None = None

    def paths(self) -> list[Path]:
        """The single files (the TUM folder's files are named after the runs)."""
        return [p for _, p in self.named()]

    def named(self) -> list[tuple[str, Path]]:
        """Each single output file with its option."""
        out = [("-o", self.pdf), *(("--table", t) for t in self.tables)]
        out += [(o, p) for o, p in (("--json-out", self.json), ("--preview", self.preview_png),
                                    ("--export-samples", self.samples_csv)) if p is not None]
        return out

    def check(self, inputs: tuple[Path, ...] = (), outputs: Outputs | None = None,
              runs: tuple[Path, ...] = ()) -> None:
        """Refuse an unknown format, an existing output (without ``force``; the TUM files of
        ``runs`` too), an output that is also an input, or the same output twice; declare
        them in ``outputs``."""
        own = outputs if outputs is not None else Outputs(force=self.force,
                                                          inputs={"an input": list(inputs)})
        try:
            for option, p in self.named():
                own.file(p, option)
            if self.tum_dir is not None:
                from reports.exports import tum_paths

                if not self.tum_dir.exists() and not self.tum_dir.resolve().parent.is_dir():
                    raise ReportError("--export-tum: the folder's parent does not exist",
                                      str(self.tum_dir))
                names = tuple(q.name for name in _unique_names(tuple(runs))
                              for q in tum_paths(self.tum_dir, name))
                own.folder(self.tum_dir, "--export-tum", names=names)
        finally:
            if outputs is None:
                own.discard()  # a check only
        if self.pdf.suffix.lower() != ".pdf":
            raise ReportError(f"the report is a PDF: name it .pdf, not {self.pdf.suffix!r}",
                              str(self.pdf))
        if self.preview_png is not None and self.preview_png.suffix.lower() != ".png":
            raise ReportError("the preview is a PNG: name it .png, not "
                              f"{self.preview_png.suffix!r}", f"--preview {self.preview_png}")
        for t in self.tables:
            if t.suffix.lower() not in TABLE_FORMATS:
                raise ReportError(
                    f"unknown table format {t.suffix!r}: use .tex, .md or .csv", str(t)
                )


def render_outputs(result: CompareResult, request: OutputRequest) -> dict[Path, bytes]:
    """The bytes of every requested output, rendered in memory."""
    from hitme.cli import dumps_json
    from reports.exports import samples_csv, tum_files
    from reports.pdf import render_pdf, render_title_png
    from reports.tables import render_table

    out: dict[Path, bytes] = {request.pdf: render_pdf(result)}
    if request.json is not None:
        out[request.json] = (dumps_json(result.to_json()) + "\n").encode()
    for t in request.tables:
        out[t] = render_table(result, TABLE_FORMATS[t.suffix.lower()]).encode()
    if request.preview_png is not None:
        out[request.preview_png] = render_title_png(result)
    if request.samples_csv is not None:
        out[request.samples_csv] = samples_csv(result)
    if request.tum_dir is not None:
        out.update(tum_files(result, request.tum_dir))
    return out


def write_outputs(rendered: dict[Path, bytes], outputs: Outputs) -> None:
    """Stage the rendered outputs in ``outputs`` (declared by :meth:`OutputRequest.check`)."""
    for p, data in rendered.items():
        outputs.write_bytes(p, data)


__all__ = [
    "CompareConfig", "CompareResult", "OutputRequest", "RunResult", "compare",
    "render_outputs", "write_outputs",
]
