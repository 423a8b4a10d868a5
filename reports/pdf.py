"""The PDF report (matplotlib ``PdfPages``), rendered in memory.

Pages: (1) title (flowing onto more pages with many runs) — a warning at the top when an
interval rests on fewer than 5 throws, inputs with their SHA-256, tool version, every setting,
how each run was placed in frame G and its clock offset, the tracker's Table 4 rows with the
samples and throws scored, and the truth's own error (Δv bound, σ) in a table of its own with
how it was computed; (2) the full table with confidence intervals and the paired differences;
(3) per run, Figure 6-style x, y, z against time beside the residuals with the truth's ±2σ
band; (4) error histograms; (5) error against range, the range bands shaded and labelled.
Every metric is named by its key, as on stdout and in the JSON; every error is in frame G,
said once on each page. The PDF carries no creation date, so the same inputs give the same
file.
"""

from __future__ import annotations

import io
import textwrap

from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure

from reports.figures import (
    plot_axis_vs_time,
    plot_error_histogram,
    plot_error_vs_range,
    plot_residual_vs_time,
)
from reports.metrics import DDOF, SPEC_BY_KEY, TRACKER_KEYS, TRUTH_KEYS, per_sample
from reports.tables import fmt_cell, metric_cell, table_cells, truth_note

A4 = (8.27, 11.69)
RUNS_PER_TABLE_PAGE = 3


def _short(path: str, width: int = 70) -> str:
    return path if len(path) <= width else "…" + path[-(width - 1):]


class _Flow:
    """Text flowing down A4 pages: a new page starts when the current one is full."""

    def __init__(self) -> None:
        self.figs: list[Figure] = []
        self.new_page()

    def new_page(self) -> None:
        self.figs.append(Figure(figsize=A4))
        self.y = 0.965

    @property
    def fig(self) -> Figure:
        return self.figs[-1]

    def reserve(self, height: float) -> float:
        """Make room for ``height`` (figure fraction); return the top of the room."""
        if self.y - height < 0.05:
            self.new_page()
        top = self.y
        self.y -= height
        return top

    def text(self, s: str, size: float = 8.0, dy: float = 0.017, x: float = 0.06, **kw) -> None:
        top = self.reserve(dy)
        self.fig.text(x, top, s, fontsize=size, va="top", **kw)


def title_figures(result) -> list[Figure]:
    """The title page(s): what was compared, with which settings, and the Table 4 rows.

    One page for one or two runs; with many runs the text flows onto further pages.
    """
    f = _Flow()
    f.text("Tracker accuracy report", size=17, dy=0.03, weight="bold")
    f.text("Table 4 of \u201cHit Me If You Can\u201d, with confidence intervals. Every error "
           "is in the grid frame G, SI units.", size=10, dy=0.022)
    f.text(f"hitme {result.version} \u00b7 report compare", size=8.5, dy=0.03, color="0.3")
    for w in result.ci_warnings:
        for i, line in enumerate(textwrap.wrap(w, 105)):
            f.text(("\u26a0 " if i == 0 else "   ") + line, size=8.5, dy=0.016, weight="bold",
                   color="firebrick")
    if result.ci_warnings:
        f.y -= 0.008
    _inputs_and_settings(f, result)
    _runs_text(f, result)
    _metric_table(f, result, "Table 4: the tracker's errors", (*TRACKER_KEYS, "n", "n_throws"))
    _metric_table(f, result, "The truth's own error (not the tracker's; no interval)",
                  TRUTH_KEYS)
    for line in textwrap.wrap(truth_note(result), 125):
        f.text(line, size=7, dy=0.012, color="0.3")
    f.y -= 0.006
    _notes(f, result)
    return f.figs


def _inputs_and_settings(f: _Flow, result) -> None:
    f.text("Inputs (SHA-256)", size=10.5, dy=0.02, weight="bold")
    for role, path, digest in result.inputs:
        f.text(f"{role:6s} {_short(path)}", size=7.5, dy=0.013, family="monospace")
        f.text(f"       {digest}", size=6.5, dy=0.016, family="monospace", color="0.35")
    f.y -= 0.008
    f.text("Settings", size=10.5, dy=0.02, weight="bold")
    for k, v in result.config.settings().items():
        if isinstance(v, dict):
            v = ", ".join(f"{a}={_num(b)}" for a, b in v.items())
        if k == "frame":  # the run files' frame, not the report's (always G)
            k, v = "frame of the run files", (f"{v} (moved into G, see Runs)" if v != "G" else v)
        f.text(f"{k}: {v}", size=7.5, dy=0.0135, family="monospace")
    f.y -= 0.008


def _runs_text(f: _Flow, result) -> None:
    f.text("Runs", size=10.5, dy=0.02, weight="bold")
    for r in result.runs:
        off = r.offset
        off_txt = (f"{off.offset_s:+.4f} s (given)" if off.method == "given" else
                   f"{off.offset_s:+.4f} ± {off.se_s:.4f} s (estimated in "
                   f"[{off.window_s[0]:+.3g}, {off.window_s[1]:+.3g}] s; SE: {off.method})")
        f.text(f"{r.name}: {r.run.n} samples ({r.run.dropped_rows} NaN rows dropped), "
               f"{r.associated.n} in flight, {r.n_excluded} outside every flight (excluded)",
               size=7.5, dy=0.0135)
        f.text(f"clock offset {off_txt}", size=7.5, dy=0.0135, x=0.08)
        f.text(r.placement.describe(), size=7.5, dy=0.0135, x=0.08,
               color="firebrick" if r.placement.source in ("aligned", "default") else "black")
        f.text(f"truth evaluated: {r.truth_mode}; velocity: {r.velocity_source}",
               size=7.5, dy=0.017, x=0.08)
    f.y -= 0.01


def _metric_table(f: _Flow, result, title: str, keys) -> None:
    """A table of ``keys`` (rows) for every run (columns), a few runs per table."""
    for start in range(0, len(result.runs), RUNS_PER_TABLE_PAGE):
        chunk = result.runs[start:start + RUNS_PER_TABLE_PAGE]
        rows = [[k, SPEC_BY_KEY[k].unit, *[metric_cell(r.metrics[k], k) for r in chunk]]
                for k in keys]
        height = 0.019 * (len(rows) + 1)
        top = f.reserve(0.02 + height + 0.01)
        f.fig.text(0.06, top, title, fontsize=10.5, weight="bold", va="top")
        ax = f.fig.add_axes((0.06, top - 0.02 - height, 0.88, height))
        ax.axis("off")
        widths = [0.24, 0.09] + [0.67 / len(chunk)] * len(chunk)
        tab = ax.table(cellText=rows, colLabels=["metric", "unit", *[r.name for r in chunk]],
                       cellLoc="center", bbox=(0, 0, 1, 1), colWidths=widths)
        tab.auto_set_font_size(False)
        tab.set_fontsize(7.5)
    f.y -= 0.005


def _notes(f: _Flow, result) -> None:
    for p in result.paired:
        d, dv = p.values["position_error"], p.values["v_error"]
        f.text(f"paired difference on the same throws, {p.run_a} − {p.run_b}:", size=7.5,
               dy=0.014)
        f.text(f"position_error {fmt_cell(d)} m ({p.verdict('position_error')});  v_error "
               f"{fmt_cell(dv)} m/s ({p.verdict('v_error')})", size=7.5, dy=0.017, x=0.08)
    level = int(round(100 * result.config.confidence))
    note = (f"Tracker cells: value [{level}% bootstrap CI, {result.config.n_bootstrap} replicates "
            f"resampled by throw]; variances: ddof = {DDOF}. Paper's Table 4 for comparison: "
            "position_error 0.395-1.449 m, delta_v 0.488-0.606 m/s, v_error 5.9-35.2 m/s.")
    f.y -= 0.005
    for line in textwrap.wrap(note, 120):
        f.text(line, size=7, dy=0.012, color="0.3")
    if result.warnings:
        f.y -= 0.01
        f.text("Warnings:", size=8, dy=0.014, weight="bold", color="firebrick")
        for w in result.warnings:
            f.text(_short(w, 130), size=6.5, dy=0.012, color="firebrick")


def title_page_figure(result) -> Figure:
    """Page 1 alone (for a preview PNG)."""
    return title_figures(result)[0]


def _num(v) -> str:
    if isinstance(v, list):
        return "(" + ", ".join(f"{x:.4g}" for x in v) + ")"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def table_figures(result) -> list[Figure]:
    """The full metric table (and paired differences), a few runs per page."""
    header, rows, paired = table_cells(result)
    names = header[3:]
    level = int(round(100 * result.config.confidence))
    figs = []
    for start in range(0, max(len(names), 1), RUNS_PER_TABLE_PAGE):
        cols = list(range(3 + start, 3 + min(start + RUNS_PER_TABLE_PAGE, len(names))))
        fig = Figure(figsize=A4)
        fig.text(0.05, 0.975, f"All metrics (frame G, SI units; tracker cells: value [{level}% "
                 "CI]; the truth's own error: value)", fontsize=11, weight="bold", va="top")
        ax = fig.add_axes((0.03, 0.03, 0.94, 0.92))
        ax.axis("off")
        cells = [[r[0], r[1], SPEC_BY_KEY[r[1]].label, r[2], *[r[c] for c in cols]]
                 for r in rows]
        tab = ax.table(cellText=cells, colLabels=["group", "metric", "meaning", "unit",
                                                  *[header[c] for c in cols]],
                       loc="upper center", cellLoc="left")
        tab.auto_set_font_size(False)
        tab.set_fontsize(5.5)
        tab.auto_set_column_width(list(range(4 + len(cols))))
        figs.append(fig)
    if paired:
        fig = Figure(figsize=A4)
        fig.text(0.05, 0.975, "Paired differences of the tracker's errors (frame G; same "
                 "throws, joint throw bootstrap)", fontsize=11, weight="bold", va="top")
        ax = fig.add_axes((0.03, 0.03, 0.94, 0.92))
        ax.axis("off")
        tab = ax.table(cellText=paired, colLabels=["runs", "metric", "unit", "difference [CI]",
                                                   "verdict"], loc="upper center",
                       cellLoc="left")
        tab.auto_set_font_size(False)
        tab.set_fontsize(7)
        tab.auto_set_column_width(list(range(5)))
        figs.append(fig)
    return figs


def trajectory_figure(r) -> Figure:
    """Figure 6-style page of one run: x, y, z against time (left) and the estimate's
    residual with the truth's ±2σ band (right), frame G."""
    a = r.associated
    fig = Figure(figsize=A4)
    axes = fig.subplots(3, 2, sharex=True)
    for i, name in enumerate("xyz"):
        plot_axis_vs_time(axes[i, 0], a.t_s, a.position_est_m[:, i], a.position_true_m[:, i],
                          r.flight, axis_name=f"{name}_G")
        plot_residual_vs_time(axes[i, 1], a.t_s, a.position_est_m[:, i] - a.position_true_m[:, i],
                              a.sigma_position_m[:, i], r.flight, axis_name=f"{name}_G")
        axes[i, 1].legend(fontsize=6, loc="upper right")
    axes[0, 0].legend(fontsize=7, loc="best")
    fig.subplots_adjust(wspace=0.35)
    for ax in axes[-1]:
        ax.set_xlabel("time on the truth clock (s)")
    fig.suptitle(f"{r.name}: actual and estimated position, and the estimate's error "
                 "(frame G; Figure 6 style)", fontsize=10)
    return fig


def distribution_figures(result) -> list[Figure]:
    """Error histograms, and errors against range."""
    q = {r.name: per_sample(r.associated) for r in result.runs}
    fig = Figure(figsize=A4)
    ax1, ax2 = fig.subplots(2, 1)
    plot_error_histogram(ax1, {k: v["pe"] for k, v in q.items()}, xlabel="position error (m)")
    plot_error_histogram(ax2, {k: v["ve"] for k, v in q.items()}, xlabel="velocity error (m/s)")
    fig.suptitle("Error distributions", fontsize=11)
    fig2 = Figure(figsize=A4)
    ax3, ax4 = fig2.subplots(2, 1)
    rng = {k: v["range"] for k, v in q.items()}
    plot_error_vs_range(ax3, rng, {k: v["pe"] for k, v in q.items()}, ylabel="position error (m)")
    plot_error_vs_range(ax4, rng, {k: v["ve"] for k, v in q.items()},
                        ylabel="velocity error (m/s)")
    fig2.suptitle("Error against range from the camera, by range band (frame G)", fontsize=11)
    return [fig, fig2]


def render_pdf(result) -> bytes:
    """The whole report as PDF bytes."""
    buf = io.BytesIO()
    meta = {"Title": "hitme tracker accuracy report", "Creator": f"hitme {result.version}",
            "CreationDate": None}
    with PdfPages(buf, metadata=meta) as pdf:
        for fig in title_figures(result):
            pdf.savefig(fig)
        for fig in table_figures(result):
            pdf.savefig(fig)
        for r in result.runs:
            pdf.savefig(trajectory_figure(r))
        for fig in distribution_figures(result):
            pdf.savefig(fig)
    return buf.getvalue()


def render_title_png(result, dpi: int = 110) -> bytes:
    """Page 1 as PNG bytes (for a README)."""
    buf = io.BytesIO()
    title_page_figure(result).savefig(buf, format="png", dpi=dpi, facecolor="white")
    return buf.getvalue()



