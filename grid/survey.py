r"""Where the tags of a laid grid really lie: a bundle adjustment over overhead views.

A printed grid taped to the floor is off, strip by strip, by millimetres
(``docs/grid-render.md``). Seen by a camera of known intrinsics, the tags of one view fix its
pose and, through the printed tags' size and shape, where each tag lies relative to the
others. :func:`survey_grid` solves, by nonlinear least squares
(``scipy.optimize.least_squares``, a sparse Jacobian), for the camera pose of every view
:math:`(r_k, t_k)` and a planar rigid offset of every tag :math:`(d_i, \theta_i)` about its
nominal centre :math:`c_i`:

.. math::  X_{ij} = c_i + R(\theta_i) (P_{ij} - c_i) + d_i, \qquad
           \min \sum_{k,i,j} | \pi_k(X_{ij}) - u_{kij} |^2

(:math:`P_{ij}` the nominal corners, :math:`u_{kij}` the detected ones, :math:`\pi_k` the
camera of view k; one tag is held at its nominal place while fitting). The floor frame itself
is not observable — the tags may all move and turn together with the cameras following — and
the layout's scale only weakly and with a bias (through the tags' image sizes, which blur
and the corner detector's edge bias change by tenths of a percent), so the gauge is fixed
to the nominal layout by least squares: the similarity that best puts the surveyed centres on
grid.json's is applied (no net shift, turn or expansion of the centres). Tape-measured
distances between tag centres then set the scale (least squares over the tapes; paper that
stretched moved its tags apart).

Paper stretches sheet by sheet (0.1-0.3 %), tags and all: with ``print_groups`` each sheet or
strip gets a print scale :math:`1 + s_g` of its tags' corners about their centres (the
:math:`s_g` sum to zero: a common one is the camera's distance). Without it, strips stretched
differently change the tags' image sizes strip by strip, which a fit of the printed size
reads as a tilt of the floor: from one camera a perspective warp of the layout, 0.9 mm at the
corners of a 3 m grid for 0.15 % between strips. With ``sheet_sigma_m`` the tags are also held
to where their sheet, laid as one piece, puts them (:mod:`grid.survey_sheets`).

The covariance :math:`\hat\sigma^2 (J^T J)^{-1}`, projected into the gauge, gives each tag's
sigma.
"""

# The equations' symbols: K camera matrix, J Jacobian, R rotation (STYLE.md 6).
# ruff: noqa: N803, N806

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix

from grid.errors import GridError
from grid.survey_sheets import sheet_residuals, sheet_rms, sheet_sparsity
from hitme.camera import CameraModel
from hitme.gridfile import GridSpec, GridTag
from hitme.lens import PINHOLE, project_points
from hitme.pose import plane_pose

WARP_BIAS_PX = 0.1
"""The first-order perspective warp of the layout that a fit of free tags draws from one
camera position, as an allowance (type B, not fitted): its size at the farthest tag in
pixels. From one static camera the warp is seen only through the tags' image sizes, and
anything that changes them across the view — paper stretched differently strip by strip,
the detector's edge bias — draws one; views from places apart (:data:`STATIC_VIEWS`) see it
through their parallax and get none. Measured on 10 simulated hand-laid floors
(``benchmarks/bench_grid_survey.py``) with every tag free and its printed size: warped by
0.09 px RMS at the farthest tags (0.6 mm, 1.4 mm at most) while the fit's sigmas said
0.04 mm. Nearly all of it was the strips' different stretch (with exact corners the same
0.9 mm), which ``print_groups`` fits."""

SHEET_WARP_BIAS_PX = 0.02
""":data:`WARP_BIAS_PX` when the tags are held to their sheets (``sheet_sigma_m``): the
sheets' own perspective then shows the warp. Measured on the same floors with 0.1 mm: the
surveyed layouts warped by 0.015 px RMS (0.03 px at most), from the corners' detection errors
(0.01-0.02 px per tag, the same on every keyframe)."""

_MIN_NOISE_PX = 1e-3
"""The corner noise that weights the sheet prior is at least this (exact synthetic corners
would leave the prior without weight)."""

STATIC_VIEWS = 0.01
"""Views whose camera centres lie within this fraction of the distance to the grid are one
camera's (the keyframes of a fixed overhead camera): the warp allowance applies to them."""



@dataclass(frozen=True)
class Tape:
    """A tape-measured distance between two tags' centres on the floor."""

    a: int
    b: int
    metres: float


def parse_tape(text: str) -> Tape:
    """``ID_A,ID_B,METRES``.

    Raises
    ------
    ValueError
        Not three comma-separated values, the same tag twice, a distance not > 0, or one
        that looks like millimetres or centimetres (above 50 m).

    Examples
    --------
    >>> parse_tape("3,17,2.5003")
    Tape(a=3, b=17, metres=2.5003)
    """
    parts = [p.strip() for p in str(text).split(",")]
    try:
        a, b, d = int(parts[0]), int(parts[1]), float(parts[2])
        if len(parts) != 3:
            raise IndexError
    except (ValueError, IndexError):
        raise ValueError(f"{text!r} is not ID_A,ID_B,METRES (e.g. 3,17,2.5003)") from None
    if a == b:
        raise ValueError(f"{text!r} measures tag {a} to itself")
    if not (math.isfinite(d) and d > 0):
        raise ValueError(f"{text!r}: the distance must be > 0 m")
    if d > 50:
        raise ValueError(f"{text!r}: {d:g} m looks like millimetres or centimetres (metres)")
    return Tape(a, b, d)


MIN_VIEW_TAGS = 4
"""A view poses the camera (and enters the survey) when it shows this many tags."""


@dataclass(frozen=True)
class SurveyViews:
    """The tags detected in each view: ``ids[k]`` (n_k,), ``corners_px[k]`` (n_k, 4, 2)."""

    ids: list[NDArray[np.int64]]
    corners_px: list[NDArray[np.float64]]
    names: list[str] = field(default_factory=list)

    def usable(self) -> list[int]:
        """The views that pose the camera: those showing at least :data:`MIN_VIEW_TAGS` tags."""
        return [k for k, ids in enumerate(self.ids) if len(ids) >= MIN_VIEW_TAGS]


@dataclass(frozen=True)
class SurveyResult:
    """The grid as laid.

    Attributes
    ----------
    ids : ndarray (T,)
        The surveyed tags (seen in at least one view).
    offsets : ndarray (T, 3)
        ``dx_m, dy_m, turn_rad`` of each tag against grid.json (dx, dy: ``displacement_m``).
    displacement_m, sigma_m : ndarray (T, 2)
        Each tag's centre moved from nominal, and its sigma.
    sigma_turn_rad : ndarray (T,)
    scale, sigma_scale : float
        The layout's scale from the tape measures, and its sigma (1 and 0 without).
    rms_px : float
        Corner residual after the fit.
    laid : GridSpec
        grid.json of the laid grid (every nominal key kept; surveyed tags moved and given
        ``displacement_m``, ``sigma_m``, ``turn_deg``, ``sigma_turn_deg``).
    """

    ids: NDArray[np.int64]
    offsets: NDArray[np.float64]
    displacement_m: NDArray[np.float64]
    sigma_m: NDArray[np.float64]
    sigma_turn_rad: NDArray[np.float64]
    scale: float
    sigma_scale: float
    rms_px: float
    n_views: int
    n_corners: int
    laid: GridSpec
    sheet_rms_m: float | None = None
    """With the tags held to their sheets: the RMS of how far the fitted tag centres lie from
    where their sheets put them (:func:`grid.survey_sheets.sheet_offsets`), to compare with
    ``sheet_sigma_m``: far more says the tags were not printed or laid as ``print_groups``
    says."""


@dataclass(frozen=True)
class _Problem:
    """Observations flattened: per corner its view, tag index, nominal corner; parameters."""

    view: NDArray[np.int64]
    tag: NDArray[np.int64]
    rel: NDArray[np.float64]       # (M, 2) nominal corner minus nominal centre
    image: NDArray[np.float64]     # (M, 2)
    centres: NDArray[np.float64]   # (T, 2) nominal centres
    n_views: int
    ref: int
    """The tag held at its nominal place while fitting (the gauge is fixed afterwards)."""
    tag_group: NDArray[np.int64]   # (T,) the print group (sheet, strip) of each tag
    n_groups: int
    sheet_weight: tuple[float, float] | None = None
    """Pixels of residual per metre and per radian of a tag's offset from where its sheet puts
    it (:mod:`grid.survey_sheets`); None: the tags are free."""

    @property
    def scale_base(self) -> int:
        """Where the groups' print scales start in the parameters (poses, tags' offsets)."""
        return 6 * self.n_views + 3 * (len(self.centres) - 1)

    @property
    def sheet_base(self) -> int:
        """Where the sheets' motions start (after the print scales, one fewer than groups)."""
        return self.scale_base + self.n_groups - 1

    @property
    def n_params(self) -> int:
        """Poses, the tags' offsets (not the reference's), the groups' print scales less one,
        and with the sheet prior each sheet's motion (dx, dy, turn)."""
        return self.sheet_base + (3 * self.n_groups if self.sheet_weight else 0)

    def offsets(self, x: NDArray) -> NDArray[np.float64]:
        """(T, 3) offsets from the parameters (the reference tag's are zero)."""
        T = len(self.centres)
        free = x[6 * self.n_views: 6 * self.n_views + 3 * (T - 1)].reshape(T - 1, 3)
        return np.insert(free, self.ref, 0.0, axis=0)

    def print_scales(self, x: NDArray) -> NDArray[np.float64]:
        """(G,) each group's print scale less 1, summing to zero: only the groups' differences
        are fitted (a common scale is the camera's distance, :func:`survey_grid`)."""
        free = x[self.scale_base: self.sheet_base]
        return np.r_[free, -free.sum()]


def _floor_points(x: NDArray, pb: _Problem) -> NDArray[np.float64]:
    """(M, 2) floor corners of the laid tags for parameters ``x``."""
    offs = pb.offsets(x)
    th = offs[pb.tag, 2]
    grow = 1.0 + pb.print_scales(x)[pb.tag_group[pb.tag]]
    c, sn = grow * np.cos(th), grow * np.sin(th)
    r = pb.rel
    turned = np.stack([c * r[:, 0] - sn * r[:, 1], sn * r[:, 0] + c * r[:, 1]], axis=1)
    return pb.centres[pb.tag] + turned + offs[pb.tag, :2]


def _residuals(x: NDArray, pb: _Problem, K, dist, model: str = PINHOLE) -> NDArray[np.float64]:
    pts = _floor_points(x, pb)
    proj = np.empty_like(pb.image)
    for k in range(pb.n_views):
        sel = pb.view == k
        p3 = np.c_[pts[sel], np.zeros(int(sel.sum()))]
        uv, _ = project_points(p3, x[6 * k: 6 * k + 3], x[6 * k + 3: 6 * k + 6], K, dist, model)
        proj[sel] = uv.reshape(-1, 2)
    res = (proj - pb.image).ravel()
    return np.r_[res, sheet_residuals(x, pb)] if pb.sheet_weight else res


def _sparsity(pb: _Problem) -> coo_matrix:
    """Which parameters each residual depends on (its view's pose, its tag's offsets, its
    group's print scale: the last group's is minus the others' sum)."""
    M, G = len(pb.view), pb.n_groups
    width = 9 + G - 1
    res = np.repeat(np.arange(2 * M), width).reshape(2 * M, width)
    view = np.repeat(pb.view, 2)[:, None]
    tag = np.repeat(pb.tag, 2)
    tag_col = 6 * pb.n_views + 3 * (tag - (tag > pb.ref))
    cols = np.concatenate([6 * view + np.arange(6), tag_col[:, None] + np.arange(3),
                           np.broadcast_to(pb.scale_base + np.arange(G - 1), (2 * M, G - 1))], axis=1)
    ok = np.ones_like(cols, dtype=bool)
    ok[:, 6:9] = (tag != pb.ref)[:, None]  # the reference tag has no parameters
    group = pb.tag_group[tag]
    ok[:, 9:] = (group[:, None] == np.arange(G - 1)) | (group[:, None] == G - 1)
    rows, cols = res[ok], cols[ok]
    if pb.sheet_weight:
        more_rows, more_cols = sheet_sparsity(pb)
        rows, cols = np.r_[rows, 2 * M + more_rows], np.r_[cols, more_cols]
    n_rows = 2 * M + (3 * len(pb.centres) if pb.sheet_weight else 0)
    return coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)),
                      shape=(n_rows, pb.n_params))


def _similarity(positions: NDArray, centres: NDArray) -> tuple[float, float, NDArray, NDArray]:
    """The similarity (scale k, turn w, rotation R, shift t) that best puts ``positions`` on
    ``centres`` by least squares (2-D Procrustes): ``k R p + t``."""
    ca, cb = positions.mean(axis=0), centres.mean(axis=0)
    a, b = positions - ca, centres - cb
    cross = float((a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]).sum())
    dot = float((a * b).sum())
    w = math.atan2(cross, dot)
    k = math.hypot(cross, dot) / float((a**2).sum())
    R = np.array([[math.cos(w), -math.sin(w)], [math.sin(w), math.cos(w)]])
    return k, w, R, cb - k * ca @ R.T


def _tape_scale(centres: NDArray, pairs, tape_sigma_m: float) -> tuple[float, float]:
    """The layout's scale from tape-measured centre distances (least squares) and its sigma."""
    d_est = np.array([np.linalg.norm(centres[a] - centres[b]) for a, b, _ in pairs])
    d_tape = np.array([d for _, _, d in pairs])
    k = float(d_est @ d_tape / (d_est @ d_est))
    return k, float(tape_sigma_m / math.sqrt(d_est @ d_est))


def _gauge_projector(centres: NDArray) -> NDArray[np.float64]:
    """(3T, 3T) linear map of offsets (dx, dy, turn per tag) to the nominal gauge: the mean
    shift, the mean turn and the mean expansion of the centres about their centroid removed
    (the linearised :func:`_similarity`)."""
    T = len(centres)
    ct = centres - centres.mean(axis=0)
    norm = float((ct**2).sum()) or 1.0
    modes, fit = np.zeros((4, 3 * T)), np.zeros((4, 3 * T))
    modes[0, 0::3] = modes[1, 1::3] = 1.0
    fit[0, 0::3] = fit[1, 1::3] = 1.0 / T
    modes[2, 0::3], modes[2, 1::3], modes[2, 2::3] = -ct[:, 1], ct[:, 0], 1.0
    fit[2, 0::3], fit[2, 1::3] = -ct[:, 1] / norm, ct[:, 0] / norm
    modes[3, 0::3], modes[3, 1::3] = ct[:, 0], ct[:, 1]
    fit[3, 0::3], fit[3, 1::3] = ct[:, 0] / norm, ct[:, 1] / norm
    return np.eye(3 * T) - modes.T @ fit


def _problem(spec: GridSpec, views: SurveyViews, print_groups=None, held: bool = False):
    """The flattened problem and the surveyed ids, over the views kept
    (:meth:`SurveyViews.usable`); ``print_groups`` maps a tag id to its print group."""
    grid_ids, grid_corners = spec.tag_corners_m()
    lookup = {int(i): k for k, i in enumerate(grid_ids)}
    kept = views.usable()
    seen = sorted({int(i) for k in kept for i in views.ids[k]})
    index = {i: n for n, i in enumerate(seen)}
    centres = np.array([grid_corners[lookup[i]].mean(axis=0) for i in seen]).reshape(-1, 2)
    view, tag, rel, image = [], [], [], []
    for n, k in enumerate(kept):
        for i, c in zip(views.ids[k], views.corners_px[k], strict=True):
            t = index[int(i)]
            view += [n] * 4
            tag += [t] * 4
            rel.append(grid_corners[lookup[int(i)]] - centres[t])
            image.append(c)
    ref = int(np.argmin(np.linalg.norm(centres - centres.mean(axis=0), axis=1)))
    if held and not set(seen) <= set(print_groups or ()):
        # A sheet prior over tags on no sheet would hold them all together as one sheet.
        raise ValueError("sheet_sigma_m needs print_groups naming every seen tag's sheet")
    labels = [print_groups.get(i) if print_groups else None for i in seen]
    _, tag_group = np.unique(np.array([str(g) for g in labels]), return_inverse=True)
    pb = _Problem(np.array(view), np.array(tag), np.concatenate(rel), np.concatenate(image),
                  centres, len(kept), ref, tag_group.astype(np.int64),
                  int(tag_group.max()) + 1)
    return pb, np.array(seen, dtype=np.int64)


def _initial(pb: _Problem, K, dist, model: str = PINHOLE) -> NDArray[np.float64]:
    """Each view's pose from the nominal layout (PnP), offsets 0, scale 1."""
    x = np.zeros(pb.n_params)
    pts = pb.centres[pb.tag] + pb.rel
    for k in range(pb.n_views):
        sel = pb.view == k
        obj = np.c_[pts[sel], np.zeros(int(sel.sum()))]
        pose = plane_pose(K, dist, obj, pb.image[sel], model=model)
        if pose is None:
            raise GridError(f"view {k + 1}: the camera pose cannot be solved from its tags")
        x[6 * k: 6 * k + 6] = np.r_[pose]
    return x


def _check_views(spec: GridSpec, views: SurveyViews, tapes, source: str,
                 grid_source: str | None) -> None:
    """Refuse views with too few tags and tapes naming tags that were never seen."""
    from hitme.tag_orientation import check_tag_orientation

    grid_ids, grid_corners = spec.tag_corners_m()
    lookup = {int(i): k for k, i in enumerate(grid_ids)}
    good = views.usable()
    if not good:
        most = max((len(ids) for ids in views.ids), default=0)
        raise GridError(f"no view shows {MIN_VIEW_TAGS} or more of the grid's tags (at most {most}): is the "
                        f"grid in view, and is it this grid.json's?", source)
    k = max(good, key=lambda k: len(views.ids[k]))
    floor = np.array([grid_corners[lookup[int(i)]] for i in views.ids[k]])
    check_tag_orientation(views.ids[k], floor, views.corners_px[k], grid_source)
    seen = {int(i) for k in good for i in views.ids[k]}
    for t in tapes:
        missing = [i for i in (t.a, t.b) if i not in seen]
        if missing:
            raise GridError(f"--tape {t.a},{t.b},{t.metres:g}: tag {missing[0]} is not seen in "
                            f"any view (or not in grid.json)", source)


def _noise_variance(res: NDArray, pb: _Problem, n_params: int) -> float:
    """The corner noise variance that the sigmas use: the residuals' own, or, when it is
    larger, what the corners' mean residuals over the views imply for one view.

    The keyframes of a static camera show every corner at the same pixels: its detection
    error is mostly the same in each (blur, the print, the detector's edge bias), not
    averaged down by the number of views as independent noise would be. ``n |mean|^2`` of a
    corner seen ``n`` times is the one-view variance either way: ``sigma^2`` for independent
    views, ``n sigma^2`` for identical ones; its dof discount removes the tags' offsets and
    one pose fitted to those means.
    """
    plain = float(res @ res) / max(len(res) - n_params, 1)
    r = res.reshape(-1, 2)
    key = 4 * pb.tag + np.arange(len(pb.tag)) % 4  # each tag's 4 corners, in every view
    n = np.bincount(key, minlength=4 * len(pb.centres)).astype(float)
    seen = n > 0
    mean = np.stack([np.bincount(key, r[:, c], len(n)) for c in range(2)], axis=1)
    mean = mean[seen] / n[seen, None]
    dof = 2 * int(seen.sum()) - 3 * (len(pb.centres) - 1) - (pb.n_groups - 1) - 6
    shared = float(np.sum(n[seen] * np.sum(mean**2, axis=1))) / max(dof, 1)
    return max(plain, shared)


def _warp_modes(centres: NDArray, metres_per_px: float, bias_px: float) -> NDArray[np.float64]:
    """(2, 3T) the layout's two first-order perspective warps ``p (a x + b y)`` about the
    centroid, each of ``bias_px`` at the farthest tag, as tag offsets (dx, dy, turn: the
    warp's local rotation)."""
    c = centres - centres.mean(axis=0)
    x, y = c[:, 0], c[:, 1]
    size = bias_px * metres_per_px / max(float(np.max(np.sum(c**2, axis=1))), 1e-12)
    return size * np.array([np.c_[x * x, x * y, y / 2].ravel(), np.c_[x * y, y * y, -x / 2].ravel()])


def _tag_sigmas(fit, pb: _Problem, metres_per_px: float | None,
                variance: float) -> NDArray[np.float64]:
    """(T, 3) sigmas of each tag's (dx, dy, turn) in the nominal gauge: ``sigma^2 (J^T J)^-1``
    (``variance``: :func:`_noise_variance`) with the perspective warps' allowance
    (:data:`WARP_BIAS_PX`, :data:`SHEET_WARP_BIAS_PX`), projected by :func:`_gauge_projector`."""
    J = fit.jac.toarray() if hasattr(fit.jac, "toarray") else np.asarray(fit.jac)
    cov = variance * np.linalg.pinv(J.T @ J)
    T, base = len(pb.centres), 6 * pb.n_views
    cov_offs = np.zeros((3 * T, 3 * T))
    keep = np.delete(np.arange(3 * T), np.arange(3 * pb.ref, 3 * pb.ref + 3))
    cov_offs[np.ix_(keep, keep)] = cov[base: base + 3 * (T - 1), base: base + 3 * (T - 1)]
    if metres_per_px is not None:  # views from one place: the warp allowance
        bias = WARP_BIAS_PX if pb.sheet_weight is None else SHEET_WARP_BIAS_PX
        warp = _warp_modes(pb.centres, metres_per_px, bias)
        cov_offs = cov_offs + warp.T @ warp
    P = _gauge_projector(pb.centres)
    return np.sqrt(np.clip(np.diag(P @ cov_offs @ P.T), 0, None)).reshape(T, 3)


def _metres_per_px(x: NDArray, pb: _Problem, K: NDArray) -> float | None:
    """The floor's metres per pixel at the layout's centroid, from the first view; None when
    the views were not all taken from one place (:data:`WARP_BIAS_PX` does not apply)."""
    centres = np.array([-cv2.Rodrigues(x[6 * k: 6 * k + 3])[0].T @ x[6 * k + 3: 6 * k + 6]
                        for k in range(pb.n_views)])
    distance = float(np.linalg.norm(centres[0] - np.r_[pb.centres.mean(axis=0), 0.0]))
    if np.max(np.linalg.norm(centres - centres[0], axis=1)) > STATIC_VIEWS * distance:
        return None  # views from places apart see the warp through their parallax
    return distance / float(K[0, 0])


def _fit(pb: _Problem, x0: NDArray, K, dist, model: str):
    """``scipy.optimize.least_squares`` of :func:`_residuals` from ``x0``, sparse Jacobian."""
    return least_squares(_residuals, x0, args=(pb, K, dist, model), method="trf", x_scale="jac",
                         jac_sparsity=_sparsity(pb), max_nfev=200)


def _solve(pb: _Problem, K, dist, model: str, sheet_sigma_m: float | None):
    """The fit, the problem it solved and the corner noise variance: the tags free first;
    with ``sheet_sigma_m`` again from there, each tag pulled toward where its sheet puts it
    (weighted by the first fit's noise, :mod:`grid.survey_sheets`)."""
    fit = _fit(pb, _initial(pb, K, dist, model), K, dist, model)
    variance = _noise_variance(fit.fun, pb, len(fit.x))
    if sheet_sigma_m is not None:
        half_side = 0.5 * float(np.median(np.linalg.norm(pb.rel, axis=1))) * math.sqrt(2)
        w = max(math.sqrt(variance), _MIN_NOISE_PX) / sheet_sigma_m
        pb = replace(pb, sheet_weight=(w, w * half_side))
        fit = _fit(pb, np.r_[fit.x, np.zeros(3 * pb.n_groups)], K, dist, model)
    return fit, pb, variance


def survey_grid(spec: GridSpec, camera: CameraModel, views: SurveyViews,
                tapes: tuple[Tape, ...] = (), tape_sigma_m: float = 0.001,
                source: str = "views", grid_source: str | None = None,
                print_groups: dict[int, object] | None = None,
                sheet_sigma_m: float | None = None) -> SurveyResult:
    """Measure where every seen tag lies (see the module docstring for the model).

    Parameters
    ----------
    spec : GridSpec
        The nominal grid (grid.json): ids, printed size and shape, nominal places.
    camera : CameraModel
        Calibrated intrinsics and distortion (the pose is solved per view).
    views : SurveyViews
        The tags detected in each view.
    tapes, tape_sigma_m : tuple of Tape, float
        Tape-measured centre distances (they set the layout's scale), and their sigma.
    source, grid_source : str
        Name the footage and the grid file in errors.
    print_groups : dict, optional
        Tag id to the sheet or strip it is printed on (``grid.tiling.page_of_tags``): each
        group's print scale is fitted (module docstring); without, the printed size.
    sheet_sigma_m : float, optional
        With ``print_groups`` naming every seen tag's sheet (else ValueError): how far
        (sigma, metres) a tag may lie from where its sheet puts it (:mod:`grid.survey_sheets`).
        None: every tag free.

    Raises
    ------
    GridError
        No view with 4 tags, a tape naming an unseen tag, a pose that cannot be solved.
    InputError
        grid.json's corner order disagrees with the tags' orientation.
    """
    _check_views(spec, views, tapes, source, grid_source)
    K, dist, model = camera.camera_matrix, camera.distortion, camera.model
    pb, ids = _problem(spec, views, print_groups, sheet_sigma_m is not None)
    fit, pb, variance = _solve(pb, K, dist, model, sheet_sigma_m)
    x, res = fit.x, fit.fun[: 2 * len(pb.view)]
    sd = _tag_sigmas(fit, pb, _metres_per_px(x, pb, K), variance)
    offs = pb.offsets(x)
    k, w, R, t = _similarity(pb.centres + offs[:, :2], pb.centres)
    scale, sigma_scale = 1.0, 0.0
    if tapes:
        where = {int(i): n for n, i in enumerate(ids)}
        gauged = k * (pb.centres + offs[:, :2]) @ R.T + t
        pairs = [(where[tp.a], where[tp.b], tp.metres) for tp in tapes]
        scale, sigma_scale = _tape_scale(gauged, pairs, tape_sigma_m)
    mid = pb.centres.mean(axis=0)

    def laid(p):  # the fit's floor frame to grid.json's, then scaled by the tapes
        return mid + scale * (k * p @ R.T + t - mid)

    corners = laid(_floor_points(x, pb))
    moved = laid(pb.centres + offs[:, :2]) - pb.centres
    turns = offs[:, 2] + w
    return SurveyResult(ids, np.c_[moved, turns], moved, scale * sd[:, :2], sd[:, 2], scale,
                        sigma_scale, float(np.sqrt(np.mean(res**2))), pb.n_views,
                        len(pb.view), _laid_spec(spec, ids, corners, pb, moved, sd, turns),
                        sheet_rms(x, pb) if pb.sheet_weight else None)


def _laid_spec(spec: GridSpec, ids, pts, pb: _Problem, moved, sd, turns) -> GridSpec:
    """grid.json of the laid grid: surveyed tags moved, with their displacement and sigma."""
    where = {int(i): n for n, i in enumerate(ids)}
    corners = {n: pts[np.flatnonzero(pb.tag == n)[:4]] for n in range(len(ids))}
    tags = []
    for tag in spec.tags:
        n = where.get(tag.id)
        if n is None:
            tags.append(GridTag(tag.id, tag.corners_m, {**tag.extra, "surveyed": False}))
            continue
        tags.append(GridTag(tag.id, corners[n], {
            **tag.extra, "surveyed": True,
            "displacement_m": moved[n].tolist(), "sigma_m": sd[n, :2].tolist(),
            "turn_deg": math.degrees(turns[n]), "sigma_turn_deg": math.degrees(sd[n, 2])}))
    return GridSpec(spec.family, spec.size_m, spec.cells, tuple(tags), dict(spec.extra))
