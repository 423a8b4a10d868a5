"""Every throw's fit: the observations at their row times, the readout, the pooled drag.

:func:`fit_at_readout` is the part of ``annotate bounces`` between the ball's detections and
the bounce table: each throw fitted (:mod:`annotate.selection`) with every observation at its
row's time for the stated readout, or for the middle of the physical range and then for the
footage's estimate (:mod:`annotate.readout`); one drag constant for the ball
(:func:`pool_drag`); the readout's uncertainty added to every bounce.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from annotate import readout as rs
from annotate import selection
from annotate.errors import BallNotFoundError
from annotate.fit import BounceFit
from annotate.fitconfig import FitConfig
from annotate.flicker import Flicker, measure_flicker
from annotate.rectification import SELF_CALIBRATE_ABOVE, Rectification, RectificationMethod
from annotate.selfcal import focal_from_flights, lens_in_fits, lens_warning
from annotate.throws import Track, exposure_from_blur, split_throws
from hitme.camera import CameraModel


def fit_throws(tracks: list[Track], rect: Rectification, matched, fitcfg: FitConfig,
               width: int, height: int, warnings: list[str]):
    """Every throw's bounces: ``(rectification, [(track, fit)])``; a throw that cannot be
    fitted is skipped with a warning. When the tags could not fix the focal length, or only
    loosely, it is first self-calibrated from the tags and the throws together (the
    rectification that returns)."""
    if rect.method is RectificationMethod.HOMOGRAPHY or (
            rect.method is RectificationMethod.CALIBRATED
            and rect.sigma_f_px > SELF_CALIBRATE_ABOVE * rect.camera.camera_matrix[0, 0]):
        rect, note = focal_from_flights(rect, matched, tracks, fitcfg, width, height)
        warnings.append(note)
    fits = []
    for tr in tracks:
        try:
            fits.append((tr, selection.fit_throw(tr, rect.camera, fitcfg)))
        except BallNotFoundError as exc:
            warnings.append(f"ball track at t = {tr.t_s[0]:.2f}-{tr.t_s[-1]:.2f} s skipped: "
                            f"{exc.message}")
    return rect, fits


def pool_drag(fits: list[tuple[Track, BounceFit]], camera: CameraModel, fitcfg: FitConfig):
    """One drag constant for the ball: ``(refitted fits, drag summary, drag_t)``.

    The per-throw estimates are combined by inverse variance and every throw is refitted
    with it fixed; what its uncertainty does to the events is added back, by the
    regression of the events on kappa in the free-drag fit. ``drag_t`` (K,) is each bounce
    time's share of it, in the table's order: one unknown, so shared by all throws.
    """
    if not fitcfg.fit_drag:
        return fits, {"fitted": False, "drag_per_m": 0.0}, np.zeros(sum(len(f.t_s)
                                                                         for _, f in fits))
    kap, var = [], []
    for _, f in fits:
        i = f.layout.kappa
        kap.append(f.drag_per_m)
        var.append(max(f.param_cov[i, i], 1e-8))
    w = 1.0 / np.asarray(var)
    k_hat = float(np.clip(np.sum(w * np.asarray(kap)) / w.sum(), 0.0, 0.3))
    sigma_k = float(np.sqrt(1.0 / w.sum()))
    drag = {"fitted": True, "drag_per_m": k_hat, "sigma_drag_per_m": sigma_k, "per_throw": kap}
    fixed = replace(fitcfg, fit_drag=False, drag_per_m=k_hat)
    refits, drag_t = [], []
    for tr, f in fits:
        g = selection.fit_throw(tr, camera, fixed, start=f)
        lay = f.layout
        i = lay.kappa
        beta = f.param_cov[lay.events, i] / max(f.param_cov[i, i], 1e-12)
        extra = np.outer(beta, beta) * sigma_k**2
        drag_t.append(beta[lay.times] * sigma_k)
        cov = np.array([g.covariance[k] + extra[lay.event(k), lay.event(k)]
                        for k in range(lay.n_bounces)])
        refits.append((tr, replace(g, covariance=cov)))
    return refits, drag, np.concatenate(drag_t)


def time_correlation(fits: list[tuple[Track, BounceFit]]) -> np.ndarray:
    """The correlation (K, K) of all bounce times' errors from the fits alone, in the table's
    order: each throw's from its fit's parameter covariance (its bounces share the track and
    its slowly drifting detection bias), none between throws."""
    from scipy.linalg import block_diag  # loaded with scipy.optimize by the fits already

    blocks = []
    for _, f in fits:
        c = f.param_cov[f.layout.times, f.layout.times]
        d = np.sqrt(np.maximum(np.diag(c), 1e-30))
        r = np.clip(c / np.outer(d, d), -1.0, 1.0)
        np.fill_diagonal(r, 1.0)
        blocks.append(r)
    return block_diag(*blocks)


@dataclass(frozen=True)
class Timed:
    """The throws fitted with every observation at its row's time, and what decided it."""

    rect: Rectification
    fits: list[tuple[Track, BounceFit]]
    drag: dict
    exposure: float
    choice: rs.Choice
    per_throw: list[rs.ThrowReadout]
    flicker: Flicker
    audio_track: object
    drag_t: np.ndarray
    """Each bounce time's share of the pooled drag constant's sigma (K,)."""
    common_lag_s: float
    """The detections' delay that every bounce shares (``FitConfig.common_lag_s``)."""

    def shared_time_errors(self) -> np.ndarray:
        """The parts (K, 4) of the bounce times' sigmas that all bounces share, one column
        per shared unknown: the readout's (each bounce's time per second of readout times
        the readout's sigma), the pooled drag constant's, the detections' common delay and
        the self-calibrated focal length's (each bounce's shift for f one sigma longer,
        :attr:`Rectification.lens_shift`; 0 with a camera file)."""
        # fit_at_readout refuses footage without a fitted throw: per_throw is never empty.
        readout = np.concatenate([p.slope[:, 0] for p in self.per_throw]) * self.choice.readout.sigma_s
        lens = np.zeros(len(readout))
        if self.rect.lens_shift is not None:
            lens = np.concatenate([d[:, 0] for d in self.rect.lens_shift])
        return np.column_stack([readout, self.drag_t, np.full(len(readout), self.common_lag_s),
                                lens])


def fit_at_readout(inp, fp, rect: Rectification, matched, fps: float,
                   warnings: list[str]) -> Timed:
    """Fit every throw at the stated readout, or at the middle of the physical range and then
    at the footage's estimate (annotate/readout.py); pool the drag; add the readout's
    uncertainty to every bounce. ``inp`` and ``fp`` are the pipeline's inputs and frame pass."""
    cfg, height = inp.cfg, inp.info.height
    assumed = inp.stated.readout_s if inp.stated is not None else rs.prior(1.0 / fps)[0]
    tracks = [tr.shifted_rows(assumed, height) for tr in split_throws(fp.obs, cfg.gap_s)]
    exposure = cfg.exposure_s
    if exposure is None:
        exposure = exposure_from_blur(tracks, rect.camera, {o.frame: o for o in fp.obs}, fps)
    flicker = measure_flicker(fp.rows.all(), np.asarray(fp.times), height, fp.rows.unclipped())
    # Under flickering light or a changing exposure the lit-side pull scatters more from
    # throw to throw (FitConfig.steady_light).
    fitcfg = FitConfig(ball_diameter_m=cfg.ball_diameter_m, exposure_s=exposure,
                       fit_drag=cfg.fit_drag,
                       steady_light=flicker.steady)
    rect, fits = fit_throws(tracks, rect, matched, fitcfg, inp.info.width, height, warnings)
    if not fits:
        raise BallNotFoundError(f"the ball was seen in {len(fp.obs)} frame(s) but no bounce "
                                "could be fitted", inp.video)
    audio_track = fp.audio_job.result() if fp.audio_job is not None else None
    choice = rs.choose_readout(
        fits, inp.stated, assumed, camera=rect.camera, cfg=fitcfg, height=height,
        frame_interval_s=1.0 / fps, audio_track=audio_track, flicker_r=flicker.candidates())
    warnings.extend(choice.notes)
    fits = rs.move_tracks(fits, choice.readout.readout_s - assumed, height,
                          not fitcfg.fit_drag, rect.camera, fitcfg)
    fits, drag, drag_t = pool_drag(fits, rect.camera, fitcfg)
    if drag["fitted"]:
        fitcfg = replace(fitcfg, fit_drag=False, drag_per_m=drag["drag_per_m"])
    fits, per_throw = rs.with_uncertainty(fits, choice.readout, camera=rect.camera,
                                          cfg=fitcfg, height=height)
    if rect.focal_shift_camera is not None:  # the focal length's sigma, through the fits
        with_lens, lens = lens_in_fits(fits, rect, fitcfg)
        note = lens_warning(fits, with_lens, rect)
        if note:
            warnings.append(note)
        fits, rect = with_lens, replace(rect, lens_shift=lens)
    # The camera the bounces were measured with (--save-camera) has the readout used.
    rect = replace(rect, camera=replace(rect.camera,
                                        rolling_shutter_readout_s=choice.readout.readout_s))
    return Timed(rect, fits, drag, exposure, choice, per_throw, flicker, audio_track, drag_t,
                 fitcfg.common_lag_s)
