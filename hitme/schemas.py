"""The column contracts of the pipeline's files (DESIGN.md, "File contracts").

Other tools read these files: columns may be added, never renamed or removed.
"""

from __future__ import annotations

BOUNCES_COLUMNS: tuple[str, ...] = (
    "throw", "bounce", "t_s", "x_m", "y_m", "sigma_t_s", "sigma_x_m", "sigma_y_m",
    "frame", "confidence", "source",
)
"""``bounces.csv``: one row per bounce; ``source`` is ``auto`` or ``manual``."""

BOUNCE_SOURCES: tuple[str, ...] = ("auto", "manual")

TRUTH_COLUMNS: tuple[str, ...] = (
    "throw", "t_s", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps",
    "sigma_x_m", "sigma_y_m", "sigma_z_m", "sigma_vx_mps", "sigma_vy_mps", "sigma_vz_mps",
)
"""``truth.csv``: the ballistic truth in frame G, with a 1-sigma per component."""

RUN_COLUMNS: tuple[str, ...] = ("t_s", "x_m", "y_m", "z_m")
"""``run.csv``: a tracker's output in frame P unless told otherwise."""

RUN_VELOCITY_COLUMNS: tuple[str, ...] = ("vx_mps", "vy_mps", "vz_mps")
"""Optional velocity columns of ``run.csv``."""
