"""The campaign report: ``campaign.json``, ``campaign.md`` and ``campaign.pdf``.

Per tracker, the paper's Table 4 with one column per experiment (each experiment's own
``report compare`` numbers, read from its ``metrics.json``) and a *pooled* column whose
intervals resample whole throws of every experiment together (:mod:`campaign.pooling`),
with the range bands under it; the truth's own error per experiment (the eq.-12 Δv bound
and the propagated σ of ``estimate truth``); paired differences between trackers on the
same throws, pooled and per experiment; and one line of annotation quality per experiment
(tags, residuals, drift, flagged bounces, warnings, rolling-shutter readout) from its
``annotate bounces --json`` summary, so that a bad session stands out.

The report is cached like a stage: keyed by the hashes of everything it reads and its
settings, recorded in ``OUT/.campaign/campaign-report.json``.
"""

from __future__ import annotations

import hashlib
import io
import json
import textwrap
from dataclasses import dataclass
from itertools import combinations
from pathlib import Path

import numpy as np

import hitme
from campaign.cache import Record, output_hashes, read_record, write_record
from campaign.graph import SAMPLES_FILE
from campaign.manifest import Manifest
from campaign.pooling import THROW_STRIDE, load_samples, pooled_metrics, pooled_paired
from campaign.runner import RunOutcome
from hitme.cli import dumps_json
from hitme.fileio import sha256_file
from hitme.outputs import Outputs
from reports.metrics import METRICS, RANGE_BANDS_M, SPEC_BY_KEY, TABLE4_KEYS, Metric
from reports.tables import fmt_cell

REPORT_FILES = ("campaign.json", "campaign.md", "campaign.pdf")
READS = ("metrics.json", "estimate.json", "truth.csv", "annotate.json", "bounces.csv",
         "reviewed.csv", SAMPLES_FILE)
ROWS = (*TABLE4_KEYS, "n", "n_throws",
        *(f"{k}_{b}" for b, _, _ in RANGE_BANDS_M for k in ("n", "position_error", "v_error")))
EXPERIMENTS_PER_PAGE = 4


@dataclass(frozen=True)
class ReportSettings:
    """The pooled intervals' bootstrap (the experiments' own come from their report options)."""

    n_bootstrap: int = 1000
    seed: int = 0
    confidence: float = 0.95

    def to_json(self) -> dict:
        return {"bootstrap_replicates": self.n_bootstrap, "bootstrap_seed": self.seed,
                "confidence": self.confidence,
                "bootstrap_resampling_unit": "throw, across experiments",
                "pooled_throw_id": f"experiment index * {THROW_STRIDE} + throw"}


def _metric_json(m: Metric) -> dict:
    return {"value": m.value, "ci": [m.ci_low, m.ci_high]}


def _from_metrics_json(run: dict, key: str) -> Metric:
    ci = run.get("ci95", run.get("ci", {})).get(key, [None, None])
    nan = float("nan")
    val = run["metrics"].get(key)
    return Metric(nan if val is None else float(val), nan if ci[0] is None else float(ci[0]),
                  nan if ci[1] is None else float(ci[1]))


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def truth_error(folder: Path) -> dict | None:
    """The truth's own error: eq. 12's Δv bound and the propagated σ (``estimate truth``)."""
    est = _read_json(folder / "estimate.json")
    if est is None:
        return None
    import pandas as pd

    t = pd.read_csv(folder / "truth.csv")
    sp = np.sqrt((t[["sigma_x_m", "sigma_y_m", "sigma_z_m"]] ** 2).sum(axis=1))
    sv = np.sqrt((t[["sigma_vx_mps", "sigma_vy_mps", "sigma_vz_mps"]] ** 2).sum(axis=1))
    bounds = [f["delta_v_bound_mps"] for f in est.get("flights", [])]
    return {"flights": len(est.get("flights", [])), "samples": int(len(t)),
            "delta_v_bound_mps_mean": est["bound"]["mean_delta_v_bound_mps"],
            "delta_v_bound_mps_max": float(max(bounds)) if bounds else None,
            "sigma_position_m_median": float(np.median(sp)) if len(t) else None,
            "sigma_velocity_mps_median": float(np.median(sv)) if len(t) else None,
            "bound_mapping": est["bound"]["mapping"]}


def _readout(camera: Path | None) -> float | None:
    """The camera file's ``rolling_shutter_readout_s`` (None: absent, a global shutter)."""
    if camera is None:
        return None
    import cv2

    fs = cv2.FileStorage(str(camera), cv2.FILE_STORAGE_READ)
    try:
        node = fs.getNode("rolling_shutter_readout_s")
        return None if node.empty() else float(node.real())
    finally:
        fs.release()


def annotation_quality(folder: Path, camera: Path | None) -> dict | None:
    """One experiment's annotation at a glance, from ``annotate.json`` and ``bounces.csv``."""
    a = _read_json(folder / "annotate.json")
    if a is None:
        return None
    from annotate.review import flagged
    from hitme.fileio import read_table
    from hitme.schemas import BOUNCES_COLUMNS

    table = read_table(folder / "bounces.csv", BOUNCES_COLUMNS,
                       numeric=["throw", "bounce", "t_s", "x_m", "y_m", "sigma_t_s", "sigma_x_m",
                                "sigma_y_m", "frame", "confidence"])
    reviewed = folder / "reviewed.csv"
    manual = table if not reviewed.is_file() else read_table(reviewed, BOUNCES_COLUMNS,
                                                             numeric=["throw", "bounce"])
    rect, drift = a["rectification"], a["drift"]
    return {
        "method": rect["method"], "tags": rect["tags"], "rms_px": rect["rms_px"],
        "rms_mm": rect["rms_mm"], "leave_one_tag_out_rms_mm": rect["leave_one_tag_out_rms_mm"],
        "drift_max_px": drift["max_px"], "drift_max_mm": drift["max_mm"],
        "throws": len(a["throws"]), "bounces": len(table),
        "reviewed": reviewed.is_file(),
        "manual_bounces": int((manual["source"] == "manual").sum()),
        "flagged_bounces": int(flagged(table).sum()),
        "warnings": list(a["warnings"]) + list(rect.get("warnings", [])),
        "rolling_shutter_readout_s": _readout(camera),
    }


def quality_line(name: str, q: dict) -> str:
    """The annotation-quality line of one experiment."""
    loo = q["leave_one_tag_out_rms_mm"]
    ro = q["rolling_shutter_readout_s"]
    w = q["warnings"]
    return (f"{name}: {q['tags']} tags ({q['method']}), residual {q['rms_px']:.3g} px / "
            f"{q['rms_mm']:.3g} mm (leave-one-tag-out {'n/a' if loo is None else f'{loo:.3g}'} "
            f"mm), drift {q['drift_max_px']:.3g} px / {q['drift_max_mm']:.3g} mm, "
            f"{q['bounces']} bounces in {q['throws']} throws ({q['manual_bounces']} manual"
            f"{' after review' if q['reviewed'] else ''}, "
            f"{q['flagged_bounces']} flagged), readout "
            f"{'global shutter' if not ro else f'{1e3 * ro:.3g} ms'}, {len(w)} warning(s)"
            + (f": {w[0]}" if w else ""))


def report_key(manifest: Manifest, outcome: RunOutcome, settings: ReportSettings) -> str:
    """Hash of everything the report reads, and its settings."""
    parts = []
    for e in outcome.experiments:
        f = e.failure
        files = {n: sha256_file(e.folder / n) if (e.folder / n).is_file() else None
                 for n in READS}
        parts.append({"name": e.name, "ok": e.ok, "failed": f.reason if f else None,
                      "files": files})
    payload = json.dumps({"version": hitme.__version__, "experiments": parts,
                          "settings": settings.to_json(),
                          "cameras": [str(x.overhead_camera) for x in manifest.experiments]},
                         sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()


def build_report(manifest: Manifest, outcome: RunOutcome, settings: ReportSettings) -> dict:
    """The campaign report as one JSON-ready dict (every number the Markdown and PDF show)."""
    by_name = {e.name: e for e in manifest.experiments}
    done = [e for e in outcome.experiments if e.ok]
    trackers: list[str] = []
    for e in done:
        for t in by_name[e.name].tracker_names:
            if t not in trackers:
                trackers.append(t)
    samples = [load_samples(e.folder / SAMPLES_FILE) for e in done]
    metrics = {e.name: _read_json(e.folder / "metrics.json") for e in done}
    kw = {"n_boot": settings.n_bootstrap, "seed": settings.seed, "level": settings.confidence}
    table4: dict[str, dict] = {}
    pooled_all: dict[str, dict] = {}
    for t in trackers:
        cols = {}
        for e in done:
            names = by_name[e.name].tracker_names
            if t not in names:
                continue
            run = list(metrics[e.name]["runs"].values())[names.index(t)]
            cols[e.name] = {k: _metric_json(_from_metrics_json(run, k)) for k in ROWS}
        pooled = pooled_metrics(samples, t, **kw)
        table4[t] = {"experiments": cols,
                     "pooled": {k: _metric_json(pooled[k]) for k in ROWS}}
        pooled_all[t] = {m.key: _metric_json(pooled[m.key]) for m in METRICS}
    paired = _paired_rows(trackers, samples, done, by_name, metrics, kw)
    return {
        "tool": "campaign run",
        "version": hitme.__version__,
        "manifest": str(manifest.path),
        "units": "SI (m, s, m/s)",
        "frame": "G",
        "settings": settings.to_json(),
        "experiments": [e.name for e in outcome.experiments],
        "trackers": trackers,
        "table4": table4,
        "pooled_metrics": pooled_all,
        "truth_error": {e.name: truth_error(e.folder) for e in done},
        "paired_differences": paired,
        "annotation_quality": {
            e.name: annotation_quality(e.folder, by_name[e.name].overhead_camera)
            for e in outcome.experiments if (e.folder / "annotate.json").is_file()},
        "failed": {e.name: f"{e.failure.stage}: {e.failure.reason}"
                   for e in outcome.experiments if e.failure is not None},
    }


def _paired_rows(trackers: list[str], samples: list, done: list, by_name: dict,
                 metrics: dict, kw: dict) -> list[dict]:
    """Paired differences between every two trackers: pooled over the throws both scored,
    and per experiment as that experiment's report gave them (signed a - b)."""
    paired = []
    for a, b in combinations(trackers, 2):
        p = pooled_paired(samples, a, b, **kw)
        if p is None:
            continue
        per_exp = {}
        for e in done:
            names = by_name[e.name].tracker_names
            if a in names and b in names:
                runs = list(metrics[e.name]["runs"])
                ra, rb = runs[names.index(a)], runs[names.index(b)]
                for d in metrics[e.name]["paired_differences"]:
                    if {d["a"], d["b"]} == {ra, rb}:
                        per_exp[e.name] = _signed(d, 1.0 if d["a"] == ra else -1.0)
        paired.append({"a": a, "b": b, "throws": len(p.throws),
                       "pooled": {k: {**_metric_json(p.values[k]), "verdict": p.verdict(k)}
                                  for k in TABLE4_KEYS},
                       "experiments": per_exp})
    return paired


def _signed(d: dict, sign: float) -> dict:
    """A report's paired difference turned to read a - b (its CI flipped with it)."""
    return {k: {"value": sign * d[k]["value"] if d[k]["value"] is not None else None,
                "ci": sorted(sign * c for c in d[k]["ci"]) if None not in d[k]["ci"]
                else [None, None]}
            for k in TABLE4_KEYS}


def _cell(d: dict, key: str = "") -> str:
    nan = float("nan")
    v = d.get("value")
    lo, hi = d.get("ci", [None, None])
    return fmt_cell(Metric(nan if v is None else v, nan if lo is None else lo,
                           nan if hi is None else hi), key)


def _label(key: str) -> tuple[str, str]:
    return key, SPEC_BY_KEY[key].unit  # the metric's one name, as in report compare


def table4_rows(report: dict, tracker: str) -> tuple[list[str], list[list[str]]]:
    """Header and rows of one tracker's Table 4 (experiments, then pooled)."""
    t = report["table4"][tracker]
    names = [n for n in report["experiments"] if n in t["experiments"]]
    header = ["metric", "unit", *names, "pooled"]
    rows = [[*_label(k), *(_cell(t["experiments"][n][k], k) for n in names),
             _cell(t["pooled"][k], k)] for k in ROWS]
    return header, rows


def _md_line(cells: list[str]) -> str:
    return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"


def truth_rows(report: dict) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the truth's own error, one row per experiment."""
    header = ["experiment", "flights", "Δv bound mean (m/s)", "Δv bound max (m/s)",
              "σ position median (m)", "σ velocity median (m/s)"]
    keys = ("delta_v_bound_mps_mean", "delta_v_bound_mps_max", "sigma_position_m_median",
            "sigma_velocity_mps_median")
    rows = [[n, str(te["flights"]), *("n/a" if te[k] is None else f"{te[k]:.4g}" for k in keys)]
            for n, te in report["truth_error"].items() if te is not None]
    return header, rows


def paired_rows(report: dict) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the paired differences: pooled with its verdict, then per experiment."""
    names = report["experiments"]
    header = ["trackers", "metric", "unit", "pooled [CI]", "verdict", *names]
    rows = []
    for p in report["paired_differences"]:
        for k in TABLE4_KEYS:
            per = [_cell(p["experiments"][n][k]) if n in p["experiments"] else "—" for n in names]
            rows.append([f"{p['a']} − {p['b']}", *_label(k), _cell(p["pooled"][k]),
                         p["pooled"][k]["verdict"], *per])
    return header, rows


def intro(report: dict) -> str:
    """What the numbers are (the report's first paragraph)."""
    s = report["settings"]
    level = int(round(100 * s["confidence"]))
    return (f"hitme {report['version']} · {len(report['experiments'])} experiment(s) · "
            f"trackers: {', '.join(report['trackers']) or 'none'} · frame G, SI units. "
            f"Experiment columns: each experiment's `report compare`; pooled: "
            f"[{level}% bootstrap CI, {s['bootstrap_replicates']} replicates resampled by "
            f"throw across experiments, seed {s['bootstrap_seed']}].")


def _md_table(header: list[str], rows: list[list[str]], centred_from: int = 1) -> list[str]:
    rule = ["---"] * centred_from + [":---:"] * (len(header) - centred_from)
    return [_md_line(header), _md_line(rule), *(_md_line(r) for r in rows), ""]


def to_markdown(report: dict) -> str:
    """The report as GitHub Markdown."""
    out = ["# Campaign report", "", intro(report), ""]
    for t in report["trackers"]:
        out += [f"## Table 4 — tracker `{t}`", "", *_md_table(*table4_rows(report, t), 2)]
    out += ["## The truth's own error (estimate truth)", "", *_md_table(*truth_rows(report))]
    if report["paired_differences"]:
        out += ["## Paired differences (same throws, joint throw bootstrap)", "",
                *_md_table(*paired_rows(report), 3)]
    out += ["## Annotation quality", ""]
    out += [f"- {quality_line(n, q)}" for n, q in report["annotation_quality"].items()
            if q is not None]
    if report["failed"]:
        out += ["", "## Failed experiments", ""]
        out += [f"- {n}: {why}" for n, why in report["failed"].items()]
    return "\n".join(out) + "\n"


A4 = (8.27, 11.69)


def _text_pages(title: str, lines: list[str]):
    from matplotlib.figure import Figure

    per_page = 62
    for start in range(0, max(len(lines), 1), per_page):
        fig = Figure(figsize=A4)
        fig.text(0.06, 0.965, title, fontsize=14, weight="bold", va="top")
        y = 0.93
        for ln in lines[start:start + per_page]:
            fig.text(0.06, y, ln, fontsize=7, va="top", family="monospace")
            y -= 0.0142
        yield fig


def _table_page(title: str, header: list[str], rows: list[list[str]], fontsize: float = 7):
    from matplotlib.figure import Figure

    fig = Figure(figsize=A4)
    fig.text(0.05, 0.975, title, fontsize=12, weight="bold", va="top")
    ax = fig.add_axes((0.03, 0.03, 0.94, 0.92))
    ax.axis("off")
    if rows:
        tab = ax.table(cellText=rows, colLabels=header, loc="upper center", cellLoc="left")
        tab.auto_set_font_size(False)
        tab.set_fontsize(fontsize)
        tab.auto_set_column_width(list(range(len(header))))
        tab.scale(1.0, 1.3)
    return fig


def _columns(header: list[str], rows: list[list[str]], keep: int, cols: list[int]):
    """The first ``keep`` columns and the columns ``cols``."""
    idx = [*range(keep), *cols]
    return [header[i] for i in idx], [[r[i] for i in idx] for r in rows]


def to_pdf(report: dict) -> bytes:
    """The report as PDF bytes (no creation date: the same inputs give the same file).

    Page 1: what the numbers are, each experiment's annotation quality and the failures;
    then per tracker Table 4 (experiments in groups of :data:`EXPERIMENTS_PER_PAGE`, the
    pooled column on every page); the truth's own error; the paired differences.
    """
    from matplotlib.backends.backend_pdf import PdfPages

    quality = [w for n, q in report["annotation_quality"].items() if q is not None
               for w in textwrap.wrap(quality_line(n, q), 110, subsequent_indent="    ")]
    failed = [w for n, why in report["failed"].items()
              for w in textwrap.wrap(f"{n}: {why}", 110, subsequent_indent="    ")]
    figs = list(_text_pages("Campaign report", [
        *textwrap.wrap(intro(report), 110), "", "Annotation quality:", *quality, "",
        *(["Failed experiments:", *failed] if failed else [])]))
    for t in report["trackers"]:
        header, rows = table4_rows(report, t)
        n = len(header) - 3
        for start in range(0, max(n, 1), EXPERIMENTS_PER_PAGE):
            cols = [*range(2 + start, 2 + min(start + EXPERIMENTS_PER_PAGE, n)), len(header) - 1]
            figs.append(_table_page(f"Table 4 — tracker {t}", *_columns(header, rows, 2, cols)))
    figs.append(_table_page("The truth's own error (estimate truth)", *truth_rows(report), 7))
    if report["paired_differences"]:
        header, rows = paired_rows(report)
        n = len(header) - 5
        for start in range(0, max(n, 1), EXPERIMENTS_PER_PAGE):
            cols = list(range(5 + start, 5 + min(start + EXPERIMENTS_PER_PAGE, n)))
            figs.append(_table_page("Paired differences (same throws, joint throw bootstrap)",
                                    *_columns(header, rows, 5, cols)))
    buf = io.BytesIO()
    with PdfPages(buf, metadata={"Title": "hitme campaign report",
                                 "Creator": f"hitme {report['version']}",
                                 "CreationDate": None}) as pdf:
        for fig in figs:
            pdf.savefig(fig)
    return buf.getvalue()


@dataclass(frozen=True)
class ReportOutcome:
    """Whether the campaign report was rebuilt, and where it is."""

    status: str  # "ran", "cached" or "none" (no experiment completed)
    paths: tuple[Path, ...]


def write_campaign_report(manifest: Manifest, outcome: RunOutcome, out_dir: Path,
                          settings: ReportSettings = ReportSettings(),
                          force: bool = False) -> ReportOutcome:
    """Build (or keep, when cached) ``campaign.json``, ``campaign.md`` and ``campaign.pdf``."""
    out_dir = out_dir.resolve()
    paths = tuple(out_dir / n for n in REPORT_FILES)
    if not any(e.ok for e in outcome.experiments):
        return ReportOutcome("none", ())
    key = report_key(manifest, outcome, settings)
    rec = read_record(out_dir, "campaign-report")
    now = output_hashes(out_dir, REPORT_FILES)
    if (not force and rec is not None and rec.status == "done" and rec.key == key
            and all(now[n] == h for n, h in rec.outputs.items())):
        return ReportOutcome("cached", paths)
    report = build_report(manifest, outcome, settings)
    rendered = {"campaign.json": (dumps_json(report) + "\n").encode(),
                "campaign.md": to_markdown(report).encode(), "campaign.pdf": to_pdf(report)}
    with Outputs(force=True) as outputs:  # the campaign replaces its own report: all three
        for n, data in rendered.items():
            outputs.write_bytes(outputs.file(out_dir / n, "-o"), data)
    write_record(out_dir, Record("campaign-report", key, "done",
                                 {n: hashlib.sha256(d).hexdigest() for n, d in rendered.items()},
                                 {}))
    return ReportOutcome("ran", paths)


__all__ = ["REPORT_FILES", "ReportOutcome", "ReportSettings", "annotation_quality",
           "build_report", "quality_line", "to_markdown", "to_pdf", "truth_error",
           "write_campaign_report"]
