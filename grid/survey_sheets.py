r"""The tags of one printed sheet lie as the sheet was laid: the survey's prior on the tags.

A strip of roll paper or a sheet carries its tags where the printer put them, to a fraction
of a millimetre; laying it moves them together — a shift, a turn about the sheet's centre and
the paper's stretch (``docs/grid-render.md``). :func:`grid.survey.survey_grid` can take that as
a prior: each sheet ``g`` gets a motion :math:`(e_g, \phi_g)` about the centroid :math:`C_g` of
its tags' nominal centres, its print scale :math:`s_g` is the one the tags' sizes already
carry, and each tag's fitted offset :math:`(d_i, \theta_i)` is pulled toward where its sheet
puts it,

.. math::  \hat d_i = e_g + \phi_g J (c_i - C_g) + s_g (c_i - C_g), \qquad \hat\theta_i = \phi_g,

with :math:`J` the quarter turn, by the rows :math:`(d_i - \hat d_i) / \sigma_d` and
:math:`(\theta_i - \hat\theta_i) / \sigma_\theta` (in pixels of corner residual, weighted by
the corner noise: :attr:`grid.survey._Problem.sheet_weight`).

Why it matters: from one camera position the floor's tilt and the layout's perspective warp
are one mode, seen only through the tags' image sizes; with a print scale per sheet the tilt
along the strips' width is left to the sizes' gradient inside a strip. Tags held to their
sheet show it through the sheet's own perspective instead — the two long columns of a strip
imaged at different lengths — a lever ten times longer.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def sheet_centres(pb) -> NDArray[np.float64]:
    """(G, 2) the centroid of each sheet's tags' nominal centres."""
    n = np.bincount(pb.tag_group, minlength=pb.n_groups).astype(float)
    return np.stack([np.bincount(pb.tag_group, pb.centres[:, c], pb.n_groups) / n
                     for c in range(2)], axis=1)


def sheet_offsets(x: NDArray, pb) -> NDArray[np.float64]:
    """(T, 3) each tag's offset (dx, dy, turn) as its sheet's motion and stretch put it."""
    motion = x[pb.sheet_base: pb.sheet_base + 3 * pb.n_groups].reshape(pb.n_groups, 3)
    g = pb.tag_group
    r = pb.centres - sheet_centres(pb)[g]
    m, s = motion[g], pb.print_scales(x)[g]
    return np.c_[m[:, 0] - m[:, 2] * r[:, 1] + s * r[:, 0],
                 m[:, 1] + m[:, 2] * r[:, 0] + s * r[:, 1], m[:, 2]]


def _off_sheet(x: NDArray, pb) -> NDArray[np.float64]:
    """(T, 3) each tag's offset (dx, dy m, turn rad) from where its sheet puts it."""
    return pb.offsets(x) - sheet_offsets(x, pb)


def sheet_residuals(x: NDArray, pb) -> NDArray[np.float64]:
    """(3T,) the weighted offsets of the tags from where their sheets put them."""
    w_m, w_rad = pb.sheet_weight
    return (_off_sheet(x, pb) * np.array([w_m, w_m, w_rad])).ravel()


def sheet_rms(x: NDArray, pb) -> float:
    """RMS (metres) of the tag centres' distances from where their sheets put them."""
    return float(np.sqrt(np.mean(np.sum(_off_sheet(x, pb)[:, :2] ** 2, axis=1))))


def sheet_sparsity(pb) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Rows (from 0 for the first tag's dx row) and columns of the prior's nonzero Jacobian:
    each row, its tag's offsets, its sheet's motion and every print scale."""
    n_tags, n_groups = len(pb.centres), pb.n_groups
    tag = np.arange(n_tags)
    own = np.where(tag[:, None] == pb.ref, -1,
                   6 * pb.n_views + 3 * (tag - (tag > pb.ref))[:, None] + np.arange(3))
    sheet = pb.sheet_base + 3 * pb.tag_group[:, None] + np.arange(3)
    scales = np.broadcast_to(pb.scale_base + np.arange(n_groups - 1), (n_tags, n_groups - 1))
    cols = np.concatenate([own, sheet, scales], axis=1)       # (T, 6 + G - 1): per tag
    cols = np.repeat(cols, 3, axis=0)                          # its three rows
    rows = np.repeat(np.arange(3 * n_tags), cols.shape[1]).reshape(cols.shape)
    ok = cols >= 0
    return rows[ok], cols[ok]
