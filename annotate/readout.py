r"""The rolling shutter's readout: given, or estimated with its sigma from the footage.

Every observation of the ball is at its row's time (``hitme.camera.row_time_s``):
:math:`t_i = \mathrm{PTS}_i + R\, v_i / H`, with :math:`v_i` the row of the ball's image centre.
When R is not given (a camera file without ``rolling_shutter_readout_s`` and no
``--readout``), each throw's fit carries R as one more parameter, so its solution
:math:`\hat\theta` and covariance give, to first order, the events at any other R:

.. math:: \hat\theta(R) = \hat\theta + \frac{\Sigma_{\theta R}}{\Sigma_{RR}} (R - \hat R),
    \qquad \Sigma_{\theta\theta|R} = \Sigma_{\theta\theta}
    - \frac{\Sigma_{\theta R}\Sigma_{R\theta}}{\Sigma_{RR}}  \tag{R1}

(the conditional of the fit's Gaussian). Three sources of R, each with its sigma:

- **ballistic fit**: the throws' :math:`\hat R` combined by inverse variance (the flights
  must cross rows for R to show; a throw that does not has a large :math:`\Sigma_{RR}`);
- **audio**: an impact sound is at the contact time on every row, the video time at
  :math:`R=\hat R_j` is off by :math:`s_k (R - \hat R_j)` with :math:`s_k =
  \Sigma_{tR}/\Sigma_{RR}` (about the bounce's row fraction), so the audio-minus-video
  disagreement is linear in :math:`s_k` with slope R and the clock offset as intercept
  (weighted least squares);
- **flicker bands**: :math:`R = H / (f P)` (:mod:`annotate.flicker`).

The estimate used is the one with the smallest sigma (all are reported). Where none determines
R better than the physical range does (:math:`0 \le R \le` one frame interval T), R is the
middle of that range with sigma half its width (:func:`prior`), and (R1) puts that uncertainty
into every bounce's sigma.
"""

# The module mirrors the equations: J Jacobian, A normal matrix (STYLE.md 6).
# ruff: noqa: N806

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from annotate.errors import AnnotateError
from hitme.camera import READOUT_KEY, check_readout_s

if TYPE_CHECKING:
    from annotate.fit import BounceFit
    from annotate.fitconfig import FitConfig
    from annotate.throws import Track
    from hitme.camera import CameraModel

SHIFT_S = 1e-3
"""Readout step of the finite difference of a throw's residuals (they are nearly linear in R)."""


@dataclass(frozen=True)
class Readout:
    """The readout used, its sigma and where it came from, and every candidate."""

    readout_s: float
    sigma_s: float
    source: str
    candidates: dict[str, tuple[float, float]] = field(default_factory=dict)

    def summary(self) -> dict:
        return {"readout_s": self.readout_s, "sigma_s": self.sigma_s, "source": self.source,
                "candidates": {k: {"readout_s": v[0], "sigma_s": v[1]}
                               for k, v in self.candidates.items()}}


def given(readout_s: float, source: str) -> Readout:
    """A readout stated by the user (camera file or option): exact."""
    return Readout(float(readout_s), 0.0, source, {source: (float(readout_s), 0.0)})


def combine(estimates: Sequence[tuple[float, float]]) -> tuple[float, float]:
    """Inverse-variance mean of ``(value, sigma)`` pairs (sigma > 0); NaN when none.

    Examples
    --------
    >>> [round(v, 6) for v in combine([(0.02, 0.002), (0.03, 0.002)])]
    [0.025, 0.001414]
    """
    e = np.array([(v, s) for v, s in estimates if np.isfinite(v) and s > 0 and np.isfinite(s)])
    if len(e) == 0:
        return float("nan"), float("nan")
    w = 1.0 / e[:, 1] ** 2
    return float(np.sum(w * e[:, 0]) / w.sum()), float(1.0 / np.sqrt(w.sum()))


def from_audio(disagreement_s: NDArray, slope: NDArray, sigma_s: NDArray
               ) -> tuple[float, float, float]:
    """R, its sigma and the clock offset from audio-minus-video times linear in ``slope``.

    ``disagreement_s`` (K,) is audio minus video at the fits' own R; ``slope`` (K,) each
    bounce time's sensitivity to R; ``sigma_s`` (K,) each disagreement's sigma. The sigma is
    scaled up by the fit's reduced chi^2 when that exceeds 1. NaN with fewer than 3 bounces
    or no spread of rows.
    """
    y, s, sig = (np.asarray(a, dtype=np.float64) for a in (disagreement_s, slope, sigma_s))
    ok = np.isfinite(y) & np.isfinite(s) & (sig > 0)
    if ok.sum() < 3 or np.ptp(s[ok]) < 0.05:
        return float("nan"), float("nan"), float("nan")
    A = np.column_stack([np.ones(ok.sum()), s[ok]]) / sig[ok, None]
    b = y[ok] / sig[ok]
    coef, *_ = np.linalg.lstsq(A, b, rcond=None)
    cov = np.linalg.inv(A.T @ A)
    chi2 = float(np.sum((A @ coef - b) ** 2)) / max(ok.sum() - 2, 1)
    return float(coef[1]), float(np.sqrt(cov[1, 1] * max(chi2, 1.0))), float(coef[0])


def prior(frame_interval_s: float) -> tuple[float, float]:
    """The physical range 0 .. one frame interval T as a value and sigma: its middle, and
    half its width.

    Half the width, not a uniform's T / sqrt(12): real cameras sit at the range's ends, a
    global shutter at 0 and a sensor read out over the whole frame interval near T, and at
    T / sqrt(12) an end is 1.73 sigma from the middle, so a global-shutter camera's times came
    out late by 1.6-1.8 of their sigma (the actioncamglobal benchmark with the readout
    unknown: 6 of 10 sessions undetermined, video-only t 88.3 % within 2 sigma at rms z 1.42).
    At half the width either end is 1 sigma away, and a readout in the middle of the range is
    1.7 times as sure as it says.
    """
    return 0.5 * frame_interval_s, 0.5 * frame_interval_s


def informative(sigma_s: float, frame_interval_s: float) -> bool:
    """Whether an estimate's sigma says more than the physical range does: below the standard
    deviation of a readout spread evenly over it, T / sqrt(12)."""
    return bool(sigma_s < frame_interval_s / np.sqrt(12.0))


def choose(candidates: dict[str, tuple[float, float]], frame_interval_s: float) -> Readout:
    """The candidate with the smallest sigma, or the prior when none is :func:`informative`."""
    p = prior(frame_interval_s)
    usable = {k: v for k, v in candidates.items() if np.isfinite(v[0]) and np.isfinite(v[1])
              and v[1] > 0}
    best = min(usable, key=lambda k: usable[k][1], default=None)
    if best is None or not informative(usable[best][1], frame_interval_s):
        return Readout(p[0], p[1], "undetermined (0 to one frame)", dict(candidates))
    r, s = usable[best]
    return Readout(float(np.clip(r, 0.0, frame_interval_s)), s, best, dict(candidates))


@dataclass(frozen=True)
class ThrowReadout:
    """What one throw's fit (made at the readout ``assumed_s``) says about the readout.

    ``readout_s``, ``sigma_s``: its own estimate (one Gauss-Newton step in R from the fit's
    solution, (R1)); ``slope`` ``(K, 3)``: each bounce's (t, x, y) per second of readout.
    """

    assumed_s: float
    readout_s: float
    sigma_s: float
    slope: NDArray[np.float64]


def throw_readout(track: Track, fit: BounceFit, camera: CameraModel, cfg: FitConfig,
                  height: int, assumed_s: float) -> ThrowReadout:
    r"""The readout's information in one fitted throw, by augmenting its solution with R.

    With the whitened residuals r, their Jacobian J by the fit's parameters and g by R (a
    central difference of the observation times ``t_i + dR v_i / H``), the normal equations of
    the fit with R free give :math:`\Sigma_{RR} = 1 / (g^T g - g^T J A^{-1} J^T g)`,
    :math:`A = J^T J`, the step :math:`\Delta R = -\Sigma_{RR}\, g^T (r - J A^{-1} J^T r)` and the
    events' slope :math:`-A^{-1} J^T g`; :math:`\Sigma_{RR}` is inflated by the centre
    residuals' correlation (plain batch means, :func:`annotate.fit.correlation_inflation`).
    Unlike the fit's own covariance it does not take the bias patterns' images out first
    (:func:`annotate.fit.white_inflation`), although their shifts are added as well: measured,
    with them taken out the global-shutter action camera's readout, estimated where none is
    stated, was within 2 sigma on 9 of 10 seeds instead of 10 and its video-only times 86.7 %
    within 2 sigma instead of 91.7 % (rms z 1.46), the estimate's own bias there (5 ms for a
    true 0) being covered by that extra width.
    """
    from annotate.fit import FitProblem, bias_patterns, correlation_inflation

    sub = track.subset(fit.inliers)
    problem = FitProblem(sub, camera, cfg, len(fit.t_s), fit.sigma_px, fit.sigma_r_px)
    x = problem.free.from_full(fit.params)
    r = problem.residuals(x)
    J = problem.jacobian(x)
    plus = problem.on(sub.shifted_rows(SHIFT_S, height)).residuals(x)
    minus = problem.on(sub.shifted_rows(-SHIFT_S, height)).residuals(x)
    g = (plus - minus) / (2 * SHIFT_S)
    A = J.T @ J
    try:
        A_inv_b = np.linalg.solve(A, J.T @ g)
        A_inv_r = np.linalg.solve(A, J.T @ r)
    except np.linalg.LinAlgError:
        return ThrowReadout(assumed_s, float("nan"), float("inf"),
                            np.zeros((len(fit.t_s), 3)))
    info = float(g @ g - (J.T @ g) @ A_inv_b)
    if info <= 0:
        return ThrowReadout(assumed_s, float("nan"), float("inf"),
                            np.zeros((len(fit.t_s), 3)))
    s_rr = 1.0 / info
    step = -s_rr * float(g @ (r - J @ A_inv_r))
    n = len(sub.t_s)
    uv_res = r[: 2 * n].reshape(n, 2)
    inflation = correlation_inflation(uv_res)
    # The centroid-bias patterns the fit cannot see move R as they move the events
    # (annotate.fit._bias_covariance): R's shift by each, as by the residuals above.
    B = bias_patterns(problem, fit.params, fit.sigma_px)
    shifts = s_rr * (g @ (B - J @ np.linalg.solve(A, J.T @ B)))
    slope_free = -A_inv_b
    slope = np.array([slope_free[problem.free.event(k)] for k in range(len(fit.t_s))])
    return ThrowReadout(assumed_s, assumed_s + step,
                        float(np.sqrt(s_rr * inflation + float(shifts @ shifts))), slope)


def stated(option_s: float | None, camera: CameraModel | None,
           frame_interval_s: float) -> Readout | None:
    """The readout the user gave (``--readout`` first, then the camera file), checked
    against the video's frame interval; None when neither states one.

    Raises
    ------
    AnnotateError
        A readout longer than a frame, naming ``--readout`` or the camera file.
    """
    if option_s is not None:
        try:
            return given(check_readout_s(option_s, frame_interval_s), "--readout")
        except ValueError as exc:
            raise AnnotateError(str(exc).replace(READOUT_KEY, "the readout"),
                                "--readout") from None
    if camera is not None and camera.rolling_shutter_readout_s is not None:
        try:
            value = check_readout_s(camera.rolling_shutter_readout_s, frame_interval_s)
        except ValueError as exc:
            raise AnnotateError(str(exc), camera.source) from None
        return given(value, "camera file")
    return None


def condition(theta: NDArray, cov: NDArray, r_index: int, readout_s: float,
              sigma_s: float) -> tuple[NDArray, NDArray]:
    """(R1): the parameters and covariance at ``readout_s`` (with its sigma) from a fit that
    estimated R itself (at ``theta[r_index]`` with ``cov``); R's entry is dropped.
    """
    keep = np.arange(len(theta)) != r_index
    c_tr = cov[keep, r_index]
    c_rr = cov[r_index, r_index]
    gain = c_tr / c_rr
    th = theta[keep] + gain * (readout_s - theta[r_index])
    cv = cov[np.ix_(keep, keep)] - np.outer(gain, c_tr) + np.outer(gain, gain) * sigma_s**2
    return th, cv


def from_audio_onsets(audio_track, t_video_s: NDArray, sigma_video_s: NDArray,
                      slope_t: NDArray, contact_g: NDArray, camera_centre_g: NDArray,
                      ) -> tuple[float, float]:
    """R and its sigma from the impact sounds: their disagreement with the video times is
    the clock offset plus ``slope_t (R - assumed)`` (``annotate.audio`` finds the onsets).

    Returns the change of readout from the one the video times were fitted at, and its
    sigma; NaN when fewer than 4 clear onsets remain (:func:`audio_line`).
    """
    from annotate.audio import SPEED_OF_SOUND_MPS, onset_near

    delay = np.linalg.norm(np.asarray(contact_g) - np.asarray(camera_centre_g), axis=1)
    delay = delay / SPEED_OF_SOUND_MPS
    t_a = np.array([onset_near(audio_track, t + d) for t, d in
                    zip(t_video_s, delay, strict=True)]) - delay
    return audio_line(t_a - np.asarray(t_video_s), slope_t, sigma_video_s)


def audio_line(y: NDArray, slope_t: NDArray, sigma_s: NDArray) -> tuple[float, float]:
    """The change of readout and its sigma from audio-minus-video times ``y`` (K,) linear in
    ``slope_t`` (:func:`from_audio`), the onsets of other sounds left out: those more than 4
    robust sigmas off a robust line (Siegel's repeated medians), then off the least-squares
    line of the rest. A least-squares line alone can be pulled toward one such onset at an
    extreme row far enough to pass (hd benchmark seed 6 without its camera file: an onset
    10 ms off the others, kept or dropped as the video times moved by 0.1 ms, which moved the
    readout from -0.2 +- 1.8 ms to -4.5 +- 4.4 ms). NaN with fewer than 4 onsets."""
    from scipy.stats import siegelslopes

    y, slope_t = np.asarray(y, dtype=np.float64), np.asarray(slope_t, dtype=np.float64)
    sig = np.maximum(np.asarray(sigma_s, dtype=np.float64), 1e-4)
    ok = np.isfinite(y)
    if ok.sum() < 4 or np.ptp(slope_t[ok]) < 0.05:
        return float("nan"), float("nan")
    dr, off = siegelslopes(y[ok], slope_t[ok])
    for _ in range(2):
        res = y - off - slope_t * dr
        mad = 1.4826 * float(np.median(np.abs(res[ok])))
        keep = ok & (np.abs(np.nan_to_num(res, nan=np.inf)) < 4 * max(mad, 2e-4))
        if keep.sum() < 4:
            return float("nan"), float("nan")
        ok = keep
        dr, s_dr, off = from_audio(np.where(ok, y, np.nan), slope_t, sig)
        if not np.isfinite(dr):
            return float("nan"), float("nan")
    return dr, s_dr


def readout_note(stated_r: Readout, footage: Readout) -> str | None:
    """The warning when a stated readout and the footage's estimate disagree by > 3 sigma."""
    if not np.isfinite(footage.readout_s) or footage.sigma_s <= 0:
        return None
    if abs(stated_r.readout_s - footage.readout_s) <= 3 * footage.sigma_s:
        return None
    return (f"the {stated_r.source} says the readout is {1e3 * stated_r.readout_s:.2f} ms but "
            f"the footage says {1e3 * footage.readout_s:.2f} ± {1e3 * footage.sigma_s:.2f} ms "
            f"({footage.source})")


def global_shutter_note(footage: Readout) -> str | None:
    """The hint when no readout was stated and the footage's own estimate cannot tell a
    rolling shutter from a global one (0 within 3 sigma of it, as a stated readout's check
    asks: :func:`readout_note`).

    On a global shutter the estimate, which cannot go below 0, leaves the times late by up to
    its value (the hd benchmark without a camera file: +0.73 ms on average, one session +2.2
    ms at a 3.0 +- 1.4 ms estimate), within their sigma but avoidable by stating it.
    """
    if not np.isfinite(footage.readout_s) or footage.sigma_s <= 0:
        return None
    if footage.readout_s > 3 * footage.sigma_s:
        return None
    r, s = 1e3 * footage.readout_s, 1e3 * footage.sigma_s
    return (f"the footage's readout, {r:.2f} ± {s:.2f} ms ({footage.source}), cannot tell a "
            "rolling shutter from a global one: if the camera has a global shutter, state "
            f"--readout 0 (the times then move earlier, by up to {r:.2f} ms, and sigma_t "
            "shrinks)")


def shift_fit(fit: BounceFit, tr: ThrowReadout, readout: Readout) -> BounceFit:
    """(R1) on a throw's events: moved from its assumed readout to ``readout``, the readout's
    variance added to theirs (0 for a stated one)."""
    from dataclasses import replace

    d = readout.readout_s - tr.assumed_s
    ev = np.column_stack([fit.t_s, fit.xy_m]) + tr.slope * d
    cov = fit.covariance + np.einsum("ki,kj->kij", tr.slope, tr.slope) * readout.sigma_s**2
    return replace(fit, t_s=ev[:, 0].copy(), xy_m=ev[:, 1:].copy(), covariance=cov)


def pick_alias(aliases: Sequence[tuple[float, float]], other: tuple[float, float]
               ) -> tuple[tuple[float, float], str]:
    """Among still bands' readouts (one per mains frequency that could have drawn them), the
    one nearest ``other`` (the ballistic fit and audio combined) in sigmas; with ``other``
    NaN, their mixture (mean, and sigma covering them all). The second value says which."""
    a = np.array(aliases, dtype=np.float64)
    if len(a) == 1:
        return (float(a[0, 0]), float(a[0, 1])), ""
    mixture = ((float(a[:, 0].mean()), float(np.hypot(np.std(a[:, 0]), a[:, 1].max()))),
               " (aliases unresolved)")
    if not np.isfinite(other[0]):
        return mixture
    z = np.abs(a[:, 0] - other[0]) / np.hypot(a[:, 1], other[1])
    order = np.argsort(z)
    if z[order[1]] - z[order[0]] < 3.0:  # the other estimate cannot tell them apart
        return mixture
    k = int(order[0])
    return (float(a[k, 0]), float(a[k, 1])), " (alias chosen by the ballistic fit or audio)"


def footage_readout(per_throw: Sequence[ThrowReadout],
                    flicker_r: Sequence[tuple[float, float]] | None,
                    audio_r: tuple[float, float] | None, frame_interval_s: float) -> Readout:
    """The footage's own estimate: the best of the ballistic fit, flicker bands and audio.

    ``flicker_r`` are the readouts the bands allow (:meth:`annotate.flicker.Flicker.candidates`:
    more than one when bands stand still and several mains frequencies could draw them).
    """
    candidates = {"ballistic fit": combine([(t.readout_s, t.sigma_s) for t in per_throw])}
    if audio_r is not None:
        candidates["audio"] = audio_r
    if flicker_r:
        others = [v for v in candidates.values() if informative(v[1], frame_interval_s)]
        value, how = pick_alias(flicker_r, combine(others))
        candidates["flicker bands" + how] = value
    return choose(candidates, frame_interval_s)


def budget_row(detection: NDArray, camera_xy: NDArray, lens_xy: NDArray, slope: NDArray,
               readout_sigma_s: float, audio_sigma_s: float | None,
               lens_var_t: float = 0.0) -> dict:
    """One bounce's uncertainty budget: sigma of t, x, y by source (GUM-style components).

    ``detection`` (3, 3): the fit's covariance (ball detection noise, its correlation and bias);
    ``camera_xy`` (2, 2): the pose's; ``lens_xy`` (2, 2) and ``lens_var_t`` (s^2): the
    intrinsics'; ``slope`` (3,): the events per second of readout.
    """
    def sd(v):
        return float(np.sqrt(max(v, 0.0)))

    rows = {
        "detection": (sd(detection[0, 0]), sd(detection[1, 1]), sd(detection[2, 2])),
        "camera pose": (0.0, sd(camera_xy[0, 0]), sd(camera_xy[1, 1])),
        "lens model": (sd(lens_var_t), sd(lens_xy[0, 0]), sd(lens_xy[1, 1])),
        "readout": tuple(float(abs(s) * readout_sigma_s) for s in slope),
    }
    if audio_sigma_s is not None:
        rows["audio"] = (float(audio_sigma_s), 0.0, 0.0)
    return {name: {"sigma_t_s": v[0], "sigma_x_m": v[1], "sigma_y_m": v[2]}
            for name, v in rows.items()}


@dataclass(frozen=True)
class Choice:
    """The readout to use (stated, or the footage's), the footage's own estimate, notes."""

    readout: Readout
    footage: Readout
    notes: tuple[str, ...]


def choose_readout(fits: list, stated_r: Readout | None, assumed_s: float, *, camera, cfg,
                   height: int, frame_interval_s: float, flicker_r, audio_track) -> Choice:
    """The footage's estimate of the readout (ballistic fit, flicker bands, audio), and the
    readout to use: the stated one if any (with a note when they disagree by > 3 sigma).

    ``fits`` ``[(track, BounceFit)]`` were fitted with the observations at their row times for
    ``assumed_s``; ``cfg`` is the :class:`FitConfig` of those fits.
    """
    per = [throw_readout(tr, f, camera, cfg, height, assumed_s) for tr, f in fits]
    audio_r = None
    if audio_track is not None:
        t = np.concatenate([f.t_s for _, f in fits])
        s = np.concatenate([np.sqrt(f.covariance[:, 0, 0]) for _, f in fits])
        slope = np.concatenate([p.slope[:, 0] for p in per])
        xy = np.concatenate([f.xy_m for _, f in fits])
        dr, s_dr = from_audio_onsets(audio_track, t, s, slope,
                                     np.column_stack([xy, np.zeros(len(xy))]), camera.centre_g())
        if np.isfinite(dr):
            audio_r = (assumed_s + dr, s_dr)
    footage = footage_readout(per, flicker_r, audio_r, frame_interval_s)
    if stated_r is None:
        hint = global_shutter_note(footage)
        return Choice(footage, footage, (hint,) if hint else ())
    note = readout_note(stated_r, footage)
    return Choice(stated_r, footage, (note,) if note else ())


def move_tracks(fits: list, change_s: float, height: int, refit, camera, cfg) -> list:
    """The throws' observations moved to the row times of a readout ``change_s`` away; with
    ``refit`` the throws are refitted there (else the caller refits them)."""
    from annotate import selection

    if change_s == 0:
        return fits
    moved = [(tr.shifted_rows(change_s, height), f) for tr, f in fits]
    if not refit:
        return moved
    return [(tr, selection.fit_throw(tr, camera, cfg, start=f)) for tr, f in moved]


def with_uncertainty(fits: list, readout: Readout, *, camera, cfg, height: int):
    """The fits (made at ``readout``) with its uncertainty in their covariances, (R1); and
    each throw's :class:`ThrowReadout` (its slopes, for the budget)."""
    if readout.sigma_s == 0:  # stated: nothing to add, and no slope in the budget
        per = [ThrowReadout(readout.readout_s, readout.readout_s, 0.0,
                            np.zeros((len(f.t_s), 3))) for _, f in fits]
        return fits, per
    per = [throw_readout(tr, f, camera, cfg, height, readout.readout_s) for tr, f in fits]
    return [(tr, shift_fit(f, p, readout)) for (tr, f), p in zip(fits, per, strict=True)], per


def budget(fits: list, per_throw: Sequence[ThrowReadout], rect, readout: Readout,
           contact_height_m: float, audio: dict) -> list[dict]:
    """Every bounce's uncertainty budget (:func:`budget_row`), in the table's order.

    The detection term is the fit's covariance without the readout's part; the camera's
    (``annotate.rectification.floor_covariance``) is split into the pose's and the focal
    length's (the lens model's: the only intrinsic the tags leave uncertain).
    """
    from annotate.rectification import floor_covariance

    audio_sigma = audio.get("sigma_audio_s") if audio.get("used") else None
    out = []
    lens_cov = rect.lens_covariance
    for n, ((_, fit), per) in enumerate(zip(fits, per_throw, strict=True), start=1):
        total_xy = floor_covariance(rect, fit.xy_m, contact_height_m)
        lens = np.zeros_like(total_xy)
        lens_t = np.zeros(len(fit.t_s))
        c = None if lens_cov is None else lens_cov[n - 1]
        if c is not None:  # carried through the fit: in its covariance
            lens_t = c[:, 0, 0]
            total_xy = total_xy + c[:, 1:, 1:]
            lens = c[:, 1:, 1:]
        elif rect.focal_shift_camera is not None:
            pts = np.column_stack([fit.xy_m, np.full(len(fit.xy_m), contact_height_m)])
            px = rect.camera.project(pts)
            d = (rect.focal_shift_camera.pixels_to_plane(px, contact_height_m)[:, :2]
                 - rect.camera.pixels_to_plane(px, contact_height_m)[:, :2])
            lens = np.einsum("ki,kj->kij", d, d)
        for k in range(len(fit.t_s)):
            slope = per.slope[k]
            detection = fit.covariance[k] - np.outer(slope, slope) * readout.sigma_s**2
            if c is not None:
                detection = detection - c[k]
            row = budget_row(detection, total_xy[k] - lens[k], lens[k], slope, readout.sigma_s,
                             audio_sigma, lens_t[k])
            out.append({"throw": n, "bounce": k + 1, "sources": row})
    return out
