r"""The overhead camera's focal length from the tags and the flights together (no camera file).

A near-overhead view of a flat grid fixes the floor-to-image mapping but hardly the focal
length f: the camera height scales with f, and the distortion and principal point trade
against the little perspective a few degrees of tilt give (a straight-down view: none). The
ball's flights under known gravity do fix it: the fit places each flight's apex
:math:`g \tau^2 / 8` above its contacts (eq. 10), and the image of a ball that high - its
radial parallax from the nadir and its growing radius - depends on the camera height in
metres. :func:`focal_from_flights` therefore profiles, over f, with everything else refitted:

- the tags: the calibration's :math:`\chi^2(f)` (principal point, distortion and pose
  refitted, :func:`annotate.rectification.refit_with_focal`), in units of its corner noise;
- the flights: every throw refitted through that camera, the signed centre and radius
  residuals of all their frames in units of the noise at the best f, capped at 4 sigma (a
  few bad frames cannot decide), a throw that cannot be fitted counting as all capped.

A coarse log grid finds the basin, a finer one the minimum; the two profiles' curvatures
there give :math:`\sigma_f`. The flights' residuals are correlated from frame to frame (the
detector's slowly varying bias), so their curvature is divided by the variance inflation
:math:`(1 + \rho) / (1 - \rho)` of their measured lag-one autocorrelation :math:`\rho`;
and a bias common to a whole throw (its radius, its blur) is seen only in how the throws'
own estimates scatter, which bounds sigma_f from below (:func:`_estimate`). A centroid bias
common to *all* throws is not seen at all, and the ball detector's centres have one along
the parallax (on the 1080p benchmark it puts f 0.2-1.6 % long, docs/annotate.md, Limits):
sigma_f therefore adds in quadrature how far the estimate moves when every throw's centres
are pulled toward the nadir, in proportion to the ball's height, by :data:`NADIR_BIAS_PX`
(:func:`_bias_allowance`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from annotate import selection
from annotate.corners import CornerSet
from annotate.errors import BallNotFoundError
from annotate.fitconfig import FitConfig
from annotate.rectification import Rectification, RectificationMethod, refit_with_focal
from annotate.throws import Track
from annotate.trajectory import predict
from hitme.camera import CameraModel

COARSE = np.exp(np.linspace(np.log(0.35), np.log(2.8), 11))
"""The coarse focal lengths, relative to the tags' estimate (or guess)."""

FINE = np.exp(np.linspace(-0.12, 0.12, 7))
"""The fine ones, relative to the coarse minimum (4 % apart)."""


CAP = 16.0
"""A residual's largest contribution to the flights' chi^2 (4 sigma squared)."""

NADIR_BIAS_PX = 0.30
"""The centroid bias toward the camera's nadir, growing with the ball's height, that sigma_f
allows for, px rms over the frames (:func:`pulled_to_nadir`): the size its coverage was
measured with (``benchmarks/bench_selfcal.py``: the focal length within 2 sigma_f on 9 of 10
seeds), about the largest constant centre bias measured on the benchmark scenes
(:attr:`annotate.fitconfig.FitConfig.detector_bias_px`); the fit's own height-growing
pattern is smaller (0.11 px), but sigma_f was not measured with that."""


def _flight_residuals(camera: CameraModel, tracks: Sequence[Track], cfg: FitConfig,
                      starts: Sequence | None = None):
    """``(residuals (N, 3) of u, v, r in px, fits)`` of every frame of every throw fitted
    through ``camera``; a throw that cannot be fitted has inf residuals (the same frames for
    every focal length)."""
    res, fits = [], []
    for j, tr in enumerate(tracks):
        start = starts[j] if starts is not None else None
        try:
            fit = selection.fit_throw(tr, camera, cfg, start=start)
        except BallNotFoundError:
            res.append(np.full((len(tr.t_s), 3), np.inf))
            fits.append(start)
            continue
        uv, r = predict(fit.params, fit.layout, tr.t_s, camera, cfg)
        res.append(np.column_stack([uv - tr.uv_px, r - tr.r_px]))
        fits.append(fit)
    return np.concatenate(res), fits


def _lag_one(res: NDArray[np.float64], lengths: Sequence[int]) -> float:
    """Lag-one autocorrelation of the (finite, scaled) residuals within the throws."""
    num = den = 0.0
    start = 0
    for n in lengths:
        e = res[start:start + n]
        start += n
        ok = np.all(np.isfinite(e), axis=1) & np.all(np.abs(e) < 4, axis=1)
        pair = ok[1:] & ok[:-1]
        num += float(np.sum(e[1:][pair] * e[:-1][pair]))
        den += float(np.sum(e[ok] ** 2))
    return float(np.clip(num / den, 0.0, 0.95)) if den > 0 else 0.0


class _Profile:
    """The tags' and the flights' costs at every focal length tried."""

    def __init__(self, rect: Rectification, matched: CornerSet, tracks: Sequence[Track],
                 cfg: FitConfig, width: int, height: int):
        self.args = (rect, matched, tracks, cfg, width, height)
        self.f, self.sse, self.res, self.fits = [], [], [], []

    def add(self, f: float, starts=None) -> None:
        rect, matched, tracks, cfg, width, height = self.args
        try:
            cam, sse = refit_with_focal(matched, rect.camera.camera_matrix, width, height, f)
            res, fits = _flight_residuals(cam, tracks, cfg, starts)
        except Exception:  # noqa: BLE001 - a failed recalibration just drops this f
            return
        self.f.append(f)
        self.sse.append(sse)
        self.res.append(res)
        self.fits.append(fits)

    def scaled(self) -> tuple[NDArray, NDArray, list[NDArray], NDArray, NDArray]:
        """``(f (F,), tags chi^2 (F,), per f the frames' capped squared residuals (N, 3) of
        u, v, r in units of the noise, uncapped (N, 3) at the focal length whose fit leaves
        the smallest residuals, the noise scales (3,) px)``, sorted by f; the noise scales
        are that fit's."""
        order = np.argsort(self.f)
        f = np.asarray(self.f)[order]
        res = [self.res[k] for k in order]
        sse = np.asarray(self.sse)[order]
        med = [np.median(np.where(np.isfinite(e), np.abs(e), np.inf), axis=0) for e in res]
        best = int(np.argmin([m[0] + m[1] for m in med]))
        scale = np.maximum(1.4826 * med[best], 0.03)
        n_tags = 2 * len(self.args[1])
        s2 = sse.min() / max(n_tags - 12, 1)
        return (f, sse / s2, [np.minimum((e / scale) ** 2, CAP) for e in res],
                res[best] / scale, scale)

    def costs(self) -> tuple[NDArray, NDArray, NDArray, float]:
        """``(f (F,), tags chi^2 (F,), each throw's flights chi^2 (T, F), lag-one rho)``,
        sorted by f (:meth:`scaled`)."""
        f, tags, sq, best, _ = self.scaled()
        lengths = [len(t.t_s) for t in self.args[2]]
        cut = np.cumsum(lengths)[:-1]
        flights = np.array([[np.sum(part) for part in np.split(q.sum(axis=1), cut)]
                            for q in sq]).T
        return f, tags, flights, _lag_one(best, lengths)


def _curvature(x: NDArray, y: NDArray) -> tuple[float, float]:
    """``(a, vertex)`` of the parabola ``a (x - vertex)^2 + c`` through three points
    (a = 0 when they do not curve upward)."""
    a, b, _ = np.polyfit(x, y, 2)
    if not np.isfinite(a) or a <= 0:
        return 0.0, float(x[1])
    return float(a), float(-b / (2 * a))


def _estimate(f, tags, flights, rho) -> tuple[float, float, float]:
    """``(f, sigma_f, inflation)`` from the profiles around their joint minimum.

    Each throw's flights give their own parabola (curvature ``a_j``, vertex ``v_j``); the
    estimate is their information-weighted mean with the tags'. Its sigma is the larger of
    the curvatures' (flights divided by the correlation's inflation) and the spread of the
    throws about it (the sandwich estimator, throws as independent clusters: what a bias
    common to a throw's frames leaves), widened by Student's t for their number so that
    two sigma still covers 95 %.
    """
    from scipy.stats import t as student

    vif = (1.0 + rho) / (1.0 - rho)
    total = tags + flights.sum(axis=0) / vif
    k = int(np.clip(np.argmin(total), 1, len(f) - 2))
    x = f[k - 1:k + 2]
    a_t, v_t = _curvature(x, tags[k - 1:k + 2])
    per = np.array([_curvature(x, c[k - 1:k + 2]) for c in flights])
    a, v = per[:, 0] / vif, np.clip(per[:, 1], f[0], f[-1])
    info = a_t + a.sum()
    if info <= 0:
        return float(f[k]), 0.3 * float(f[k]), vif
    f_best = float(np.clip((a_t * v_t + np.sum(a * v)) / info, f[0], f[-1]))
    sigma = 1.0 / np.sqrt(info)
    n = int(np.sum(a > 0))
    if n >= 2:
        spread = np.sqrt(n / (n - 1) * np.sum(a**2 * (v - f_best) ** 2)) / info
        sigma = max(sigma, spread * student.ppf(0.975, n - 1) / student.ppf(0.975, np.inf))
    return f_best, float(sigma), vif


def pulled_to_nadir(tracks: Sequence[Track], camera: CameraModel,
                    bias_px: float) -> list[Track]:
    """The tracks with their centres moved toward the camera's nadir in proportion to the
    ball's height (its radius over its radius on the floor, the throw's 5th percentile, less
    one), ``bias_px`` rms over all their frames: the one centroid bias pattern the focal
    length is sensitive to (less parallax: a taller camera)."""
    c = camera.centre_g()
    nadir = camera.project(np.array([[c[0], c[1], 0.0]]))[0]
    pats = [np.clip(tr.r_px / np.percentile(tr.r_px, 5) - 1.0, 0.0, None) for tr in tracks]
    rms = float(np.sqrt(np.mean(np.concatenate(pats) ** 2)))
    if not rms > 0:
        return list(tracks)
    out = []
    for tr, p in zip(tracks, pats, strict=True):
        d = tr.uv_px - nadir
        unit = d / np.maximum(np.linalg.norm(d, axis=1), 1e-9)[:, None]
        out.append(replace(tr, uv_px=tr.uv_px - bias_px * (p / rms)[:, None] * unit))
    return out


def _bias_allowance(prof: _Profile, f_best: float, camera: CameraModel, vif: float) -> float:
    r"""How far the estimate moves, px, when the throws' centres carry a bias the fit cannot
    see (:data:`NADIR_BIAS_PX`) in the pattern that moves f (:func:`pulled_to_nadir`).

    A bias common to all throws is not seen in their spread (:func:`_estimate`) and the
    ball detector's centres have one (docs/annotate.md, Limits): the three profiled focal
    lengths nearest the estimate are evaluated again on the pulled tracks, each throw started
    from its fit there, and the vertex of tags + flights / inflation compared.
    """
    rect, matched, tracks, cfg, width, height = prof.args
    f, tags, sq, _, scale = prof.scaled()
    k = int(np.clip(np.argmin(np.abs(f - f_best)), 1, len(f) - 2))
    pulled = pulled_to_nadir(tracks, camera, NADIR_BIAS_PX)
    fits = [prof.fits[j] for j in np.argsort(prof.f)]
    moved = []
    for j in (k - 1, k, k + 1):
        cam, _ = refit_with_focal(matched, rect.camera.camera_matrix, width, height, float(f[j]))
        res, _ = _flight_residuals(cam, pulled, cfg, fits[j])
        moved.append(np.sum(np.minimum((res / scale) ** 2, CAP)))
    x = f[k - 1:k + 2]
    flights = np.array([np.sum(q) for q in sq[k - 1:k + 2]])
    a0, v0 = _curvature(x, tags[k - 1:k + 2] + flights / vif)
    a1, v1 = _curvature(x, tags[k - 1:k + 2] + np.asarray(moved) / vif)
    return abs(v1 - v0) if a0 > 0 and a1 > 0 else 0.0


def focal_from_flights(rect: Rectification, matched: CornerSet, tracks: Sequence[Track],
                       fitcfg: FitConfig, width: int, height: int) -> tuple[Rectification, str]:
    """Self-calibrate the focal length from the tags and the flights (module docstring).

    Returns the rectification (method ``gravity``, its ``sigma_f_px`` and the camera one
    sigma longer for the error bars; or ``rect`` unchanged when no focal length lets a
    throw be fitted) and a note for the warnings.
    """
    prof = _Profile(rect, matched, tracks, fitcfg, width, height)
    f0 = float(rect.camera.camera_matrix[0, 0])
    for f in f0 * COARSE:
        prof.add(f)
    finite = [np.isfinite(e).all(axis=1).any() for e in prof.res]
    if not any(finite):
        return rect, "could not self-calibrate the focal length from the flights either"
    f, tags, flights, rho = prof.costs()
    # Centred where the estimate will look: the flights weighed by their correlation.
    k = int(np.argmin(tags + flights.sum(axis=0) * (1 - rho) / (1 + rho)))
    starts = prof.fits[int(np.argsort(prof.f)[k])]
    for g in f[k] * FINE:
        if not np.any(np.isclose(g, f, rtol=1e-3)):
            prof.add(float(g), starts)
    f, tags, flights, rho = prof.costs()
    f_best, sigma_stat, vif = _estimate(f, tags, flights, rho)
    cam, _ = refit_with_focal(matched, rect.camera.camera_matrix, width, height, f_best)
    bias = _bias_allowance(prof, f_best, cam, vif)
    sigma_f = float(np.hypot(sigma_stat, bias))
    shifted, _ = refit_with_focal(matched, rect.camera.camera_matrix, width, height,
                                  f_best + sigma_f)
    out = replace(rect, camera=cam, method=RectificationMethod.GRAVITY, sigma_f_px=sigma_f,
                  focal_shift_camera=shifted)
    return out, (f"focal length self-calibrated from the tags and the flights (gravity): "
                 f"{f_best:.0f} +- {sigma_f:.0f} px (the flights' residuals correlated "
                 f"frame to frame: their information divided by {vif:.1f}; {bias:.0f} px of "
                 f"the sigma for a centroid bias of {NADIR_BIAS_PX:g} px along "
                 "the parallax, which no spread of the throws shows)")


def _vertex(f: NDArray, cost: NDArray) -> tuple[float, float]:
    """``(minimum, sigma)`` of a chi^2 profile: the parabola through its lowest three points
    (sigma inf when they do not curve upward)."""
    k = int(np.clip(np.argmin(cost), 1, len(f) - 2))
    a, v = _curvature(f[k - 1:k + 2], cost[k - 1:k + 2])
    return v, (1.0 / np.sqrt(a) if a > 0 else float("inf"))


def focal_terms(rect: Rectification, matched: CornerSet, tracks: Sequence[Track],
                fitcfg: FitConfig, width: int, height: int,
                focals: NDArray[np.float64]) -> dict[str, tuple[float, float]]:
    """Which term of the self-calibration puts the focal length where (a diagnostic).

    The profile of :func:`focal_from_flights` evaluated at ``focals`` (px) and split: the
    tags' chi^2 alone, the flights' centre residuals alone, their radius residuals alone and
    all the flights; each term's minimum and its curvature sigma (the flights' not inflated
    for their correlation). Returns ``{"tags" | "centres" | "radii" | "flights": (f, sigma)}``.
    """
    prof = _Profile(rect, matched, tracks, fitcfg, width, height)
    for f in focals:
        prof.add(float(f))
    f, tags, sq, _, _ = prof.scaled()
    cols = np.array([q.sum(axis=0) for q in sq])
    return {"tags": _vertex(f, tags), "centres": _vertex(f, cols[:, 0] + cols[:, 1]),
            "radii": _vertex(f, cols[:, 2]), "flights": _vertex(f, cols.sum(axis=1))}


def lens_in_fits(fits: Sequence, rect: Rectification, cfg: FitConfig):
    r"""The focal length's uncertainty carried through every throw's fit.

    Each throw is refitted (its bounces kept) through :attr:`Rectification.
    focal_shift_camera`, the tags' camera with f one sigma longer and everything else
    refitted; the change of each bounce's (t, x, y), :math:`\delta`, adds
    :math:`\delta \delta^T` to its covariance. That is more than the floor point's shift at
    a fixed pixel: a taller camera changes the flights' heights, so the fit moves the
    contacts in time and along the flight.

    Returns
    -------
    fits : list of (Track, BounceFit)
        With the lens term in their covariances.
    shifts : tuple of ndarray (K, 3)
        :math:`\delta` per throw (:attr:`Rectification.lens_shift`): signed, since the one
        focal length moves all the bounces together, and an estimate from several of them
        (the audio offset) does not average that away.
    """
    out, shifts = [], []
    for tr, fit in fits:
        try:
            moved = selection.fit_throw(tr, rect.focal_shift_camera, cfg, start=fit)
            d = np.column_stack([moved.t_s - fit.t_s, moved.xy_m - fit.xy_m])
        except BallNotFoundError:
            d = np.zeros((len(fit.t_s), 3))
        shifts.append(d)
        out.append((tr, replace(fit, covariance=fit.covariance + np.einsum("ki,kj->kij", d, d))))
    return out, tuple(shifts)


def lens_warning(before: Sequence, after: Sequence, rect: Rectification) -> str | None:
    """What the focal length's uncertainty costs the bounces, when it is noticeable: the
    median widening of sigma_t and of the floor point's sigma (None below 10 %)."""
    def widen(k0, k1):
        v0 = np.concatenate([np.sum(np.diagonal(f.covariance, axis1=1, axis2=2)[:, k0:k1],
                                    axis=1) for _, f in before])
        v1 = np.concatenate([np.sum(np.diagonal(f.covariance, axis1=1, axis2=2)[:, k0:k1],
                                    axis=1) for _, f in after])
        return float(np.median(np.sqrt(v1 / np.maximum(v0, 1e-30)))) - 1.0

    t, xy = widen(0, 1), widen(1, 3)
    if max(t, xy) < 0.1:
        return None
    f = float(rect.camera.camera_matrix[0, 0])
    return (f"the footage fixes the focal length only to {100 * rect.sigma_f_px / f:.1f} % "
            f"({f:.0f} +- {rect.sigma_f_px:.0f} px): that widens the bounces' sigma_t by "
            f"{100 * t:.0f} % and their floor sigma by {100 * xy:.0f} % (median); a camera "
            "file removes it (docs/calibration.md, then --camera)")
