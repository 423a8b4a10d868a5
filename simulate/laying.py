"""A printed grid laid by hand: where each tag really lies (``grid_laid.json``).

The floor is printed as ``grid render`` tiles it (:func:`grid.render.plan_pages` on the
configured paper) and each strip or sheet is laid on its own: a rigid shift, a turn about the
strip's centre and a stretch of the paper about it, ``p' = c + (1 + s) R(theta) (p - c) + d``,
with ``d``, ``theta``, ``s`` drawn per strip (:class:`simulate.config.LayingConfig`), and
optionally every tag moved on its own as well. A tag belongs to the strip whose part of the
floor between its cut lines holds the tag's centre (a tag a seam crosses goes with one side).

The experiment's ``grid.json`` stays nominal (what the lab believes); the footage is rendered
with the laid grid, and ``grid_laid.json`` records it: a grid.json of the true corners, each
tag with its displacement from nominal, and the strips' draws under ``laying``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from grid.tiling import page_of_tags, parse_paper, plan_pages
from hitme.gridfile import GridSpec, GridTag, check_grid
from simulate.config import LayingConfig
from simulate.errors import ConfigError


@dataclass(frozen=True)
class StripLaying:
    """How one strip (or sheet) was laid: ``p' = c + (1 + s) R(theta) (p - c) + d``."""

    label: str
    tag_ids: tuple[int, ...]
    centre_m: tuple[float, float]
    shift_m: tuple[float, float]
    turn_rad: float
    stretch: float

    def apply(self, points_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """Floor points ``(..., 2)`` of the strip where the laid strip puts them."""
        c, s = math.cos(self.turn_rad), math.sin(self.turn_rad)
        rot = (1.0 + self.stretch) * np.array([[c, -s], [s, c]])
        centre = np.asarray(self.centre_m)
        return centre + (np.asarray(points_m) - centre) @ rot.T + np.asarray(self.shift_m)

    def as_dict(self) -> dict[str, Any]:
        return {"strip": self.label, "tags": list(self.tag_ids),
                "centre_m": list(self.centre_m), "shift_m": list(self.shift_m),
                "turn_deg": math.degrees(self.turn_rad), "stretch": self.stretch}


@dataclass(frozen=True)
class LaidGrid:
    """The nominal grid, the grid as laid, and the strips' draws."""

    nominal: GridSpec
    laid: GridSpec
    strips: tuple[StripLaying, ...]
    paper: str

    def document(self) -> dict[str, Any]:
        """``grid_laid.json``: the laid grid (grid.json keys) and the ``laying`` record."""
        doc = self.laid.to_json()
        doc["laying"] = {"paper": self.paper, "nominal_grid": "grid.json",
                         "strips": [s.as_dict() for s in self.strips]}
        return doc


def lay_grid(spec: GridSpec, cfg: LayingConfig, rng: np.random.Generator) -> LaidGrid:
    """Lay the printed ``spec`` by hand as ``cfg`` says (draws from ``rng``).

    Raises
    ------
    ConfigError
        A laying so rough that tags overlap, or a paper the grid cannot be tiled on.
    """
    try:
        pages = plan_pages(spec, parse_paper(cfg.paper))
    except Exception as exc:  # noqa: BLE001 - LayoutError or ValueError: a config mistake
        raise ConfigError(f"laying.paper: {exc}") from None
    owner = page_of_tags(spec, pages)
    strips = []
    for k, page in enumerate(pages):
        x0, y0, w, h = page.window_m
        d = rng.normal(0.0, cfg.shift_sigma_m, 2) if cfg.shift_sigma_m > 0 else np.zeros(2)
        theta = math.radians(float(rng.normal(0.0, cfg.turn_sigma_deg))) \
            if cfg.turn_sigma_deg > 0 else 0.0
        s = float(rng.uniform(*cfg.stretch)) if cfg.stretch[1] > cfg.stretch[0] \
            else float(cfg.stretch[0])
        ids = tuple(int(t.id) for t, o in zip(spec.tags, owner, strict=True) if o == k)
        strips.append(StripLaying(page.label, ids, (x0 + w / 2, y0 + h / 2),
                                  (float(d[0]), float(d[1])), theta, s))
    tags = []
    for tag, o in zip(spec.tags, owner, strict=True):
        strip = strips[int(o)]
        corners = strip.apply(tag.corners_m)
        if cfg.tag_sigma_m > 0:
            corners = corners + rng.normal(0.0, cfg.tag_sigma_m, 2)
        moved = corners.mean(axis=0) - tag.centre_m
        tags.append(GridTag(tag.id, corners, {
            "strip": strip.label, "displacement_m": [float(moved[0]), float(moved[1])],
            "turn_deg": math.degrees(strip.turn_rad)}))
    laid = GridSpec(spec.family, spec.size_m, spec.cells, tuple(tags), dict(spec.extra))
    try:
        check_grid(laid, "laying")
    except Exception as exc:  # noqa: BLE001 - InputError: the laying config is too rough
        raise ConfigError(f"the grid as laid is not a grid: {exc}") from None
    return LaidGrid(spec, laid, tuple(strips), cfg.paper)
