"""The Table 4-style table as LaTeX (escaped), Markdown and CSV.

One column per run, one row per metric of :data:`reports.metrics.METRICS` (the tracker's
Table 4 rows first, then the counts and the truth's own error), each named by its key — the
name it has on stdout, in the JSON and in the PDF — and each tracker cell ``value [CI low,
CI high]`` (the truth's rows are values: no interval); then the paired differences between
runs. The CSV is tidy (one row per metric and run) so that other tools need no parsing.
"""

from __future__ import annotations

import enum
import io
import math

import pandas as pd

from reports.metrics import DDOF, METRICS, SPEC_BY_KEY, TRACKER_KEYS, TRUTH_KEYS, Metric

_LATEX_SPECIAL = {
    "\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
    "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
    "<": r"\textless{}", ">": r"\textgreater{}", "|": r"\textbar{}",
}
_LATEX_UNICODE = {"Δ": r"\ensuremath{\Delta}", "σ": r"\ensuremath{\sigma}", "−": "-",
                  "–": "--", "±": r"\ensuremath{\pm}", "≥": r"\ensuremath{\geq}"}


def latex_escape(text: str) -> str:
    r"""Escape LaTeX's special characters (and the few Greek letters the labels use).

    Examples
    --------
    >>> latex_escape("run_1 & 50% {x} ^2 Δv")
    'run\\_1 \\& 50\\% \\{x\\} \\textasciicircum{}2 \\ensuremath{\\Delta}v'
    >>> latex_escape("N far (> 2.5 m), mean |e|")
    'N far (\\textgreater{} 2.5 m), mean \\textbar{}e\\textbar{}'
    """
    out = "".join(_LATEX_SPECIAL.get(c, c) for c in str(text))
    for k, v in _LATEX_UNICODE.items():
        out = out.replace(k, v)
    return out


def _latex_unit(unit: str) -> str:
    return latex_escape(unit).replace(r"\textasciicircum{}2", r"\ensuremath{^2}")


def fmt_value(x: float, key: str = "") -> str:
    """A number for a table: 4 significant digits, counts as integers, NaN as 'n/a'.

    Examples
    --------
    >>> fmt_value(0.123456), fmt_value(12.0, "n"), fmt_value(float("nan"))
    ('0.1235', '12', 'n/a')
    """
    if x is None or not math.isfinite(x):
        return "n/a"
    if key == "n" or key.startswith("n_"):
        return f"{int(round(x))}"
    return f"{x:.4g}"


def fmt_cell(m: Metric, key: str = "") -> str:
    """``value [lo, hi]`` (no interval when it is undefined)."""
    v = fmt_value(m.value, key)
    if math.isfinite(m.ci_low) and math.isfinite(m.ci_high):
        return f"{v} [{fmt_value(m.ci_low)}, {fmt_value(m.ci_high)}]"
    return v


def metric_cell(m: Metric, key: str) -> str:
    """A table cell of metric ``key``: the truth's own error without an interval (resampling
    the tracker's throws says nothing about the truth), every other metric with its CI."""
    return fmt_value(m.value, key) if key in TRUTH_KEYS else fmt_cell(m, key)


def table_cells(result) -> tuple[list[str], list[list[str]], list[list[str]]]:
    """Header, metric rows (``group, metric key, unit, one cell per run``) and
    paired-difference rows (the tracker's metrics only) as plain strings."""
    names = [r.name for r in result.runs]
    header = ["group", "metric", "unit", *names]
    rows = [
        [m.group, m.key, m.unit, *[metric_cell(r.metrics[m.key], m.key) for r in result.runs]]
        for m in METRICS
    ]
    paired = []
    for p in result.paired:
        for k in TRACKER_KEYS:
            paired.append([f"{p.run_a} − {p.run_b}", k, SPEC_BY_KEY[k].unit,
                           fmt_cell(p.values[k]), p.verdict(k)])
    return header, rows, paired


def truth_note(result) -> str:
    """How the truth's own error (:data:`reports.metrics.TRUTH_KEYS`) was computed."""
    if result.config.bounces is not None:
        dv = ("the paper's eq. 12 for each flight from its two bounces, Δx = 2·max(σ_x, σ_y) and "
              "Δτ = 2·√(σ_t0² + σ_t1²) (estimate's defaults)")
        sig = "the bounces' (t, x, y) covariances propagated to first order through eq. 10"
    else:
        dv = "the truth file's delta_v_bound_mps (eq. 12, as estimate truth computed it)"
        sig = "the truth file's sigma_* columns (estimate truth's first-order propagation)"
    offset = any(r.offset.se_s > 0 for r in result.runs)
    return (f"The truth's own error at the scored samples (no interval: it is not the tracker's). "
            f"delta_v: {dv}, averaged over the scored samples. truth_sigma_position, "
            f"truth_sigma_velocity: {sig}; the median of the 3-D 1σ"
            + ("; an estimated clock offset's SE σ_δ adds v·σ_δ and g·σ_δ in quadrature."
               if offset else "."))


def _caption(result) -> str:
    level = int(round(100 * result.config.confidence))
    return (
        f"Errors in the grid frame G, SI units; tracker cells: value [{level}% bootstrap CI, "
        f"{result.config.n_bootstrap} replicates resampled by throw]; variances with ddof={DDOF}."
    )


def to_markdown(result) -> str:
    """The table as GitHub Markdown."""
    header, rows, paired = table_cells(result)

    def line(cells):
        return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"

    out = [f"<!-- {_caption(result)} -->", line(header[1:]),
           line(["---"] + [":---:"] * (len(header) - 2))]
    out += [line(r[1:]) for r in rows]
    out += ["", truth_note(result)]
    if paired:
        out += ["", "Paired differences (same throws, joint bootstrap):", "",
                line(["runs", "metric", "unit", "difference [CI]", "verdict"]),
                line(["---"] * 5)]
        out += [line(r) for r in paired]
    return "\n".join(out) + "\n"


def to_latex(result) -> str:
    """The table as a LaTeX ``table`` with ``tabular`` (no package beyond LaTeX itself)."""
    header, rows, paired = table_cells(result)
    n = len(header) - 3
    out = [
        r"\begin{table}[ht]", r"\centering", r"\begin{tabular}{ll" + "c" * n + "}", r"\hline",
        " & ".join(latex_escape(h) for h in ["metric", "unit", *header[3:]]) + r" \\",
        r"\hline",
    ]
    group = None
    for r in rows:
        if r[0] != group:
            if group is not None:
                out.append(r"\hline")
            group = r[0]
        out.append(" & ".join([latex_escape(r[1]), _latex_unit(r[2]),
                               *(latex_escape(c) for c in r[3:])]) + r" \\")
    out.append(r"\hline")
    if paired:
        out.append(r"\multicolumn{" + str(n + 2) + r"}{l}{paired differences} \\")
        out.append(r"\hline")
        for r in paired:
            cells = [latex_escape(f"{r[0]}: {r[1]}"), _latex_unit(r[2]),
                     latex_escape(f"{r[3]} ({r[4]})")]
            cells += [""] * (n - 1)
            out.append(" & ".join(cells) + r" \\")
        out.append(r"\hline")
    out += [r"\end{tabular}", r"\caption{" + latex_escape(_caption(result)) + "}",
            r"\end{table}"]
    return "\n".join(out) + "\n"


def to_csv(result) -> str:
    """The table as tidy CSV: ``group,metric,label,unit,run,value,ci_low,ci_high``."""
    records = []
    for m in METRICS:
        for r in result.runs:
            v = r.metrics[m.key]
            lo, hi = (math.nan, math.nan) if m.key in TRUTH_KEYS else (v.ci_low, v.ci_high)
            records.append((m.group, m.key, m.label, m.unit, r.name, v.value, lo, hi))
    for p in result.paired:
        for k in TRACKER_KEYS:
            s, v = SPEC_BY_KEY[k], p.values[k]
            records.append(("paired difference", k, s.label, s.unit, f"{p.run_a} - {p.run_b}",
                            v.value, v.ci_low, v.ci_high))
    table = pd.DataFrame(records, columns=["group", "metric", "label", "unit", "run", "value",
                                           "ci_low", "ci_high"])
    buf = io.StringIO()
    table.to_csv(buf, index=False, float_format="%.9g")
    return buf.getvalue()


class TableFormat(enum.Enum):
    """The formats of ``report compare --table`` (chosen by the file's suffix)."""

    LATEX = "latex"
    MARKDOWN = "markdown"
    CSV = "csv"


def render_table(result, fmt: TableFormat | str) -> str:
    """The table of ``result`` as ``fmt`` (a :class:`TableFormat` or its value)."""
    fmt = TableFormat(fmt)
    if fmt is TableFormat.LATEX:
        return to_latex(result)
    if fmt is TableFormat.MARKDOWN:
        return to_markdown(result)
    return to_csv(result)
