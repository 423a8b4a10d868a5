"""The scored samples themselves, for people who plot their own figures or use other tools.

- :func:`samples_table` / ``report compare --export-samples errors.csv``: one row per
  associated tracker sample of every run — the truth, the estimate, the errors, the truth's σ
  and the range band — in frame G, SI units (columns in ``docs/formats.md``). Every metric of
  the report is a statistic of these columns: the mean of ``position_error_m`` over a run's
  rows *is* its ``position_error``.
- :func:`tum_files` / ``--export-tum DIR``: per run, the truth and the run at the run's
  associated samples as TUM trajectory text (``timestamp tx ty tz qx qy qz qw``, frame G,
  truth clock, identity orientation: a ball has none), so that
  ``evo_ape tum DIR/truth_<run>.tum DIR/<run>.tum`` (no alignment) gives the report's mean
  position error. Both files of a run have the same timestamps, so evo pairs every sample
  with its own truth (its default ``--t_max_diff`` of 10 ms is never needed).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd

from hitme.tables import truth_to_tum
from reports.metrics import band_masks, per_sample

SAMPLES_FLOAT_FORMAT = "%.15g"
"""Enough digits that a statistic of the exported columns equals the report's to ~1e-14."""


def range_band(range_m: np.ndarray) -> np.ndarray:
    """The band name (``near``, ``medium``, ``far``) of each distance from the camera."""
    out = np.full(len(range_m), "", dtype=object)
    for band, mask in band_masks(range_m).items():
        out[mask] = band
    return out


def _per_axis(cols: dict, name: str, values) -> None:
    """``cols[name.format(axis)]`` for each axis x, y, z of the (N, 3) ``values``."""
    for i, ax in enumerate("xyz"):
        cols[name.format(ax)] = values[:, i]


def _run_samples(r) -> pd.DataFrame:
    """One run's associated samples with their errors (frame G)."""
    a = r.associated
    q = per_sample(a)
    cols: dict[str, object] = {
        "run": r.name,
        "throw": a.throw,
        "flight": r.flight if len(r.flight) == a.n else np.full(a.n, -1),
        "t_s": a.t_s,
        "t_run_s": r.run.t_s[r.rows] if len(r.rows) == a.n else a.t_s - r.offset.offset_s,
    }
    _per_axis(cols, "{}_true_m", a.position_true_m)
    _per_axis(cols, "{}_est_m", a.position_est_m)
    _per_axis(cols, "e{}_m", q["e"])
    cols["position_error_m"] = q["pe"]
    _per_axis(cols, "v{}_true_mps", a.velocity_true_mps)
    _per_axis(cols, "v{}_est_mps", a.velocity_est_mps)
    _per_axis(cols, "ev{}_mps", q["ev"])
    cols["velocity_error_mps"] = q["ve"]
    _per_axis(cols, "sigma_{}_m", a.sigma_position_m)
    _per_axis(cols, "sigma_v{}_mps", a.sigma_velocity_mps)
    cols["delta_v_bound_mps"] = a.delta_v_mps
    cols["range_m"] = q["range"]
    cols["range_band"] = range_band(q["range"])
    cols["along_ray_error_m"] = q["along"]
    cols["lateral_error_m"] = q["lateral"]
    return pd.DataFrame(cols)


def samples_table(result) -> pd.DataFrame:
    """Every run's associated samples, one row each (the columns of ``docs/formats.md``)."""
    return pd.concat([_run_samples(r) for r in result.runs], ignore_index=True)


def samples_csv(result) -> bytes:
    """:func:`samples_table` as CSV bytes (empty cells where a value is undefined)."""
    return samples_table(result).to_csv(index=False, float_format=SAMPLES_FLOAT_FORMAT,
                                        lineterminator="\n").encode()


def tum_stem(name: str) -> str:
    """A run's name as a file stem (``/`` and other path characters become ``_``)."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", name)


def tum_paths(folder: Path, name: str) -> tuple[Path, Path]:
    """The truth's and the run's TUM file of run ``name`` in ``folder``."""
    stem = tum_stem(name)
    return folder / f"truth_{stem}.tum", folder / f"{stem}.tum"


def tum_files(result, folder: Path) -> dict[Path, bytes]:
    """Per run, ``truth_<run>.tum`` and ``<run>.tum`` in ``folder`` (see the module docstring)."""
    out: dict[Path, bytes] = {}
    for r in result.runs:
        a = r.associated
        truth_path, run_path = tum_paths(folder, r.name)
        for path, xyz in ((truth_path, a.position_true_m), (run_path, a.position_est_m)):
            frame = pd.DataFrame({"t_s": a.t_s, "x_m": xyz[:, 0], "y_m": xyz[:, 1],
                                  "z_m": xyz[:, 2]})
            out[path] = truth_to_tum(frame).encode()
    return out


def evo_commands(result, folder: Path) -> list[str]:
    """The ``evo_ape`` command of each run's TUM pair (no alignment: the report's own)."""
    return ["evo_ape tum {} {}".format(*tum_paths(folder, r.name)) for r in result.runs]


__all__ = ["evo_commands", "range_band", "samples_csv", "samples_table", "tum_files", "tum_paths",
           "tum_stem"]
