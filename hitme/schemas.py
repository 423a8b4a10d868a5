"""The contracts of the pipeline's files (docs/formats.md): CSV columns and JSON Schemas.

Other tools read these files: columns may be added, never renamed or removed. Inside the
project they are read, validated and written by :mod:`hitme.tables` only. The JSON Schemas
(draft 2020-12) of ``grid.json`` and of every command's ``--json`` output ship in the
package, in ``hitme/json_schemas/``: :func:`json_schema` reads one.
"""

from __future__ import annotations

import json
from importlib import resources

BOUNCES_COLUMNS: tuple[str, ...] = (
    "throw", "bounce", "t_s", "x_m", "y_m", "sigma_t_s", "sigma_x_m", "sigma_y_m",
    "frame", "confidence", "source",
)
"""``bounces.csv``: one row per bounce; ``source`` is ``auto`` or ``manual``.

x_m, y_m are the floor contact point (under the ball's centre). Optional extra columns that
``estimate`` reads: ``corr_tx``, ``corr_ty``, ``corr_xy`` (correlations within the bounce's
(t, x, y)), ``event`` and ``z_m`` (a ``release`` row); ``annotate`` adds ``t_video_s``,
``sigma_t_video_s``, ``t_audio_s``, ``audio_minus_video_s`` when it used the audio track, and
:data:`SHARED_TIME_COLUMN` when it estimated the audio-video offset.
"""

SHARED_TIME_COLUMN = "sigma_t_shared_s"
"""Optional ``bounces.csv`` column: the part of ``sigma_t_s`` that is one error shared by every
bounce of the file (``annotate``: the estimated audio-video offset's, which carries what its
median took of the video times' shared parts), as this bounce's loading on it, at most
``sigma_t_s``; a flight's two bounce times covary by the product of theirs."""

BOUNCE_CORRELATION_COLUMNS: tuple[str, ...] = ("corr_tx", "corr_ty", "corr_xy")
"""Optional ``bounces.csv`` columns: the correlations within one bounce's (t, x, y)."""

BOUNCE_SOURCES: tuple[str, ...] = ("auto", "manual")

TRUTH_COLUMNS: tuple[str, ...] = (
    "throw", "t_s", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps",
    "sigma_x_m", "sigma_y_m", "sigma_z_m", "sigma_vx_mps", "sigma_vy_mps", "sigma_vz_mps",
)
"""``truth.csv``: the ballistic truth in frame G, with a 1-sigma per component.

``estimate truth --at run.csv --time-offset S`` writes ``t_s`` on the *tracker's* clock (the
run's own timestamps, so rows pair with run.csv) and adds ``t_truth_s = t_s + S`` on the truth
(overhead) clock; with ``--rate`` both are the truth clock. Extra columns: ``flight``,
``delta_v_bound_mps`` (eq. 12), ``delta_v_bound_strict_mps``, ``centre_height_m``, ``drag_per_m``.
"""

RUN_COLUMNS: tuple[str, ...] = ("t_s", "x_m", "y_m", "z_m")
"""``run.csv``: a tracker's output in frame P unless told otherwise."""

RUN_VELOCITY_COLUMNS: tuple[str, ...] = ("vx_mps", "vy_mps", "vz_mps")
"""Optional velocity columns of ``run.csv``."""


JSON_SCHEMAS: tuple[str, ...] = (
    "grid", "grid-design", "grid-evaluate", "grid-validate", "grid-render",
    "annotate-bounces", "annotate-review", "estimate-truth", "report-compare", "track-run",
    "track-calibrate-ball", "track-calibration", "track-fit-focal", "track-train-histogram",
    "avoid-compare", "avoid-decide", "simulate-experiment", "simulate-campaign", "campaign-run",
    "grid-check", "grid-board", "grid-survey", "annotate-calibrate", "track-pose",
    "simulate-calibration",
)
"""The shipped JSON Schemas: ``grid`` (grid.json) and one per command's ``--json`` output
(``track-calibration`` serves ``track calibrate chessboard`` and ``track calibrate grid``;
``track-fit-focal`` its output file as well)."""


def json_schema(name: str) -> dict:
    """The JSON Schema ``name`` (one of :data:`JSON_SCHEMAS`), read from the installed package.

    Examples
    --------
    >>> json_schema("grid")["title"]
    'grid.json'
    """
    if name not in JSON_SCHEMAS:
        raise KeyError(f"no JSON Schema {name!r}; the schemas are {', '.join(JSON_SCHEMAS)}")
    path = resources.files("hitme").joinpath("json_schemas", f"{name}.schema.json")
    return json.loads(path.read_text(encoding="utf-8"))
