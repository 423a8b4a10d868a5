"""Optional refinement of bounce times by the impact's sound (PyAV audio).

A bounce is a sharp sound. Its onset on the video's audio track, less the sound's travel
time from the contact point to the camera (``|x_b - C| / c``, the microphone taken at the
camera centre), is a second, independent measurement of the contact time. Each onset is
found near the video's bounce time as the first crossing of 20 % of the transient's peak
by the rectified, 0.25 ms-smoothed signal above the noise floor, interpolated between
samples.

The audio and video clocks of a real camera can differ by a constant (muxing offset): the
constant is estimated as the median audio-minus-video difference over all bounces and
reported (or taken as 0 when the container's sync is trusted); the per-bounce differences
about it are the disagreement. With an estimated offset the refined times are only as
good, on average, as the video's; what the sound adds is the per-bounce precision. The refined time is the
inverse-variance mean of the video time and the offset-corrected audio time, the audio's
variance being the robust scatter of the disagreements (less the video's own variance).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import av
import numpy as np
from numpy.typing import NDArray

from hitme.schemas import SHARED_TIME_COLUMN

SPEED_OF_SOUND_MPS = 343.0

ONSET_SIGMA_FLOOR_S = 0.1e-3
"""The least sigma an onset's time is given (4.8 samples at 48 kHz): its own scatter is far
below the video's and cannot be told apart from the disagreement."""


@dataclass(frozen=True)
class AudioTrack:
    """Mono samples (N,), the sample rate (Hz) and the time of sample 0 on the video clock."""

    samples: NDArray[np.float32]
    rate_hz: int
    t0_s: float


def read_audio(path: str | os.PathLike) -> AudioTrack | None:
    """The first audio stream of ``path`` as mono float32, or None when there is none."""
    with av.open(str(path)) as container:
        if not container.streams.audio:
            return None
        stream = container.streams.audio[0]
        chunks, t0 = [], None
        for frame in container.decode(stream):
            a = frame.to_ndarray().astype(np.float32)
            if a.ndim == 2 and frame.format.is_planar:
                a = a.mean(axis=0)
            elif a.ndim == 2:
                a = a.reshape(-1, len(frame.layout.channels)).mean(axis=1)
            if t0 is None and frame.pts is not None:
                t0 = float(frame.pts * frame.time_base)
            chunks.append(a.ravel())
        if not chunks:
            return None
        return AudioTrack(np.concatenate(chunks), int(stream.rate), t0 or 0.0)


def onset_near(track: AudioTrack, t_s: float, window_s: float = 0.05) -> float:
    """Onset time (video clock) of the strongest transient within ``window_s`` of ``t_s``."""
    sr = track.rate_hz
    i0 = int((t_s - window_s - track.t0_s) * sr)
    i1 = int((t_s + window_s - track.t0_s) * sr)
    if i0 < 0 or i1 > len(track.samples) or i1 - i0 < 32:
        return float("nan")
    seg = np.abs(track.samples[i0:i1].astype(np.float64))
    k = max(int(0.00025 * sr), 1)
    env = np.convolve(seg, np.ones(k) / k, mode="same")
    peak_i = int(np.argmax(env))
    floor = float(np.median(env[: max(peak_i // 2, 8)]))
    peak = float(env[peak_i])
    if peak < 5.0 * max(floor, 1e-6):
        return float("nan")
    level = floor + 0.2 * (peak - floor)
    above = np.flatnonzero(env[:peak_i + 1] < level)
    j = int(above[-1]) if len(above) else 0  # last sample below the level before the peak
    frac = (level - env[j]) / max(env[j + 1] - env[j], 1e-12)
    return track.t0_s + (i0 + j + frac - (k - 1) / 2) / sr


@dataclass(frozen=True)
class AudioRefinement:
    """Per bounce: audio time (K,), disagreement (K,) about the offset, refined time (K,),
    its sigma (K,); and the estimated audio-video offset and audio sigma."""

    t_audio_s: NDArray[np.float64]
    disagreement_s: NDArray[np.float64]
    t_refined_s: NDArray[np.float64]
    sigma_refined_s: NDArray[np.float64]
    offset_s: float
    sigma_audio_s: float
    video_weight: NDArray[np.float64]
    """Each refined time's weight on its video time, ``w_v / (w_v + w_a)`` (K,)."""
    sigma_offset_s: float = 0.0
    """The estimated offset's sigma (0 when it was given)."""


def refine_times(track: AudioTrack, t_video_s, sigma_video_s, contact_g, camera_centre_g,
                 offset_s: float | None = None, correlation=None, common_s=None,
                 ) -> AudioRefinement | None:
    """Combine the video bounce times (K,) with the impact onsets; None if too few onsets.

    ``offset_s`` is the audio-minus-video clock offset; None estimates it from the bounces.
    ``correlation`` (K, K) is the correlation of the video times' independent errors (a
    throw's bounces share its fit's; default: none): the offset's uncertainty counts the
    bounces as the effective number of independent ones it implies. ``common_s`` (K, m) are
    the parts of the video sigmas that every bounce shares, one column per shared unknown
    (the rolling shutter's readout, the pooled drag constant, the detections' common delay,
    a self-calibrated focal length: each bounce's time per unit of the unknown times its
    sigma): they do not average out of the offset, which carries what its median takes of
    them (:func:`median_loading`) into every refined time. An onset that
    disagrees with its video time by more than 3 video sigmas plus 1 ms is some other sound
    and is not used.
    """
    t_v = np.asarray(t_video_s, dtype=np.float64)
    s_v = np.asarray(sigma_video_s, dtype=np.float64)
    delay = np.linalg.norm(np.asarray(contact_g) - np.asarray(camera_centre_g), axis=1)
    delay = delay / SPEED_OF_SOUND_MPS
    t_a = np.array([onset_near(track, t + d) for t, d in zip(t_v, delay, strict=True)]) - delay
    ok = np.isfinite(t_a)
    if ok.sum() < 3:
        return None
    diff = t_a - t_v
    estimated = offset_s is None
    offset = float(np.median(diff[ok])) if estimated else float(offset_s)
    dis = diff - offset
    ok &= np.abs(np.nan_to_num(dis, nan=np.inf)) < 3.0 * s_v + 1e-3
    if ok.sum() < 3:
        return None
    if estimated:
        offset = float(np.median(diff[ok]))
        dis = diff - offset
    mad = 1.4826 * float(np.median(np.abs(dis[ok])))
    common = np.zeros((len(t_v), 0)) if common_s is None else np.asarray(common_s, np.float64)
    common = common.reshape(len(t_v), -1)
    s_ind2 = np.maximum(s_v**2 - np.sum(common**2, axis=1), 0.0)
    # The audio sigma is bounded below (ONSET_SIGMA_FLOOR_S). What the video adds to the
    # disagreement is its independent part and the shared parts' spread about what an
    # estimated offset took of them (their loadings).
    shared = (median_loading(common[ok], np.sqrt(s_ind2[ok] + ONSET_SIGMA_FLOOR_S**2)) if estimated
              else np.zeros(common.shape[1]))
    spread = np.sum((common - shared) ** 2, axis=1)
    var_a = max(mad**2 - float(np.median((s_ind2 + spread)[ok])), ONSET_SIGMA_FLOOR_S**2)
    w_v, w_a = 1.0 / s_v**2, np.where(ok, 1.0 / var_a, 0.0)
    t_ac = np.where(ok, t_a - offset, 0.0)
    t_r = (w_v * t_v + w_a * t_ac) / (w_v + w_a)
    w = w_v / (w_v + w_a)
    # The offset is estimated from the same bounces: its error adds to every refined time.
    s_off2 = _median_variance(s_ind2 + spread + var_a, mad, correlation, ok) if estimated else 0.0
    k = w[:, None] * common + np.where(ok, 1.0 - w, 0.0)[:, None] * shared
    var_r = (w**2 * s_ind2 + np.where(ok, (1.0 - w) ** 2 * (var_a + s_off2), 0.0)
             + np.sum(k**2, axis=1))
    s_r = np.sqrt(var_r)
    t_a = np.where(ok, t_a, np.nan)
    return AudioRefinement(t_a, np.where(ok, dis, np.nan), t_r, s_r, offset,
                           float(np.sqrt(var_a)), w,
                           float(np.sqrt(s_off2 + np.sum(shared**2))) if estimated else 0.0)


def median_loading(common: NDArray, sigma: NDArray) -> NDArray:
    """How far the median of the disagreements moves when the video times move by each column
    of ``common`` (n, m) (one shared unknown at one sigma), each disagreement normal about the
    offset with its own ``sigma`` (n,): the estimated offset's loading on each, carried into
    every refined time.

    The population median's shift m solves ``sum_i Phi((m - c_i) / sigma_i) = n / 2``: for
    shifts small beside the sigmas the 1/sigma-weighted mean of the column, for large ones the
    column's median. The difference matters for a column of mixed signs, such as a focal
    length's (a three-bounce throw's first bounce early, the later two late): its mean
    understates the shift a median takes by up to three times when the shifts dominate. The
    realised disagreements are not used: a median's response to a shift of about their own
    spread jumps with which bounce sits in the middle (on the near-overhead scenes a one-sigma
    step either way gave loadings of opposite signs on half of the sessions).
    """
    from scipy.optimize import brentq
    from scipy.special import erf

    c_all = np.asarray(common, dtype=np.float64).reshape(len(sigma), -1)
    s = np.maximum(np.asarray(sigma, dtype=np.float64), 1e-12)
    out = np.zeros(c_all.shape[1])
    for j, c in enumerate(c_all.T):
        if np.ptp(c) == 0.0:  # alike on every bounce: the bracket below would be empty
            out[j] = c[0]
            continue

        def excess(m: float, c: NDArray = c) -> float:
            # sum(Phi) - n/2 as a sum of erf: odd, so a flipped column gives the mirrored
            # excess to the last bit, and saturating at +-1 alike on either side
            return float(np.sum(erf((m - c) / (np.sqrt(2.0) * s))))

        # Where the shifts are many sigmas apart Phi saturates, and with an even count the
        # excess is 0 over the whole gap between the middle two: the median is then its
        # middle (found from both ends, by the excess's sign alone), as a sample median's is.
        # Any root inside it would do for the equation, but not flip with the column.
        lo, hi = float(c.min()), float(c.max())
        first = brentq(lambda m: 1.0 if excess(m) >= 0 else -1.0, lo, hi, xtol=1e-12)
        last = brentq(lambda m: 1.0 if excess(m) > 0 else -1.0, lo, hi, xtol=1e-12)
        out[j] = 0.5 * (first + last)
    return out


def _median_variance(var_d: NDArray, mad: float, correlation, used: NDArray[np.bool_]) -> float:
    """The variance of the median of the ``used`` disagreements, each normal of variance
    ``var_d`` about the offset: ``1 / (4 n f(0)^2)`` with ``f(0)`` their mixture's density at
    the centre, the mean of ``1 / sqrt(2 pi var_d)``; at least the robust spread's
    ``(pi / 2) MAD^2 / n`` (the large-sample formula is overconfident for a handful of very
    unequal sigmas); ``n`` the effective number of independent ones (:func:`effective_count`).
    """
    density = float(np.mean(1.0 / np.sqrt(var_d[used])))
    return (np.pi / 2) * max(1.0 / density**2, mad**2) / effective_count(correlation, used)


def effective_count(correlation, used: NDArray[np.bool_]) -> float:
    """Kish's effective number of independent values among the ``used`` ones for their mean,
    ``n^2 / sum(R)`` over the correlation ``R`` of their errors (n when None): one per throw
    when its bounces' errors are one, n when they are independent."""
    n = int(np.sum(used))
    if correlation is None:
        return float(n)
    r = np.asarray(correlation, np.float64)[np.ix_(used, used)]
    return float(n**2 / max(float(r.sum()), float(n)))


def refine_table(table: dict, track: AudioTrack | None, camera_centre_g, trust_sync: bool,
                 warnings: list[str], correlation=None, common_s=None) -> dict:
    """Refine the times of a bounce table (columns, changed in place) by the impact onsets of
    ``track``; the audio summary. ``trust_sync`` takes the container's clocks as synchronous;
    ``correlation`` (K, K) and ``common_s`` (K, m): how the video times' errors are shared
    (:func:`refine_times`)."""
    if track is None or len(table["t_s"]) == 0:
        return {"used": False}
    t_video, sigma_video = table["t_s"], table["sigma_t_s"]
    contact = np.column_stack([table["x_m"], table["y_m"], np.zeros(len(t_video))])
    ref = refine_times(track, t_video, sigma_video, contact, camera_centre_g,
                       offset_s=0.0 if trust_sync else None, correlation=correlation,
                       common_s=common_s)
    if ref is None:
        warnings.append("the audio track has too few clear impact sounds; times from video only")
        return {"used": False}
    table["t_video_s"] = t_video
    table["sigma_t_video_s"] = sigma_video
    table["t_audio_s"] = ref.t_audio_s
    table["audio_minus_video_s"] = ref.t_audio_s - t_video
    table["t_s"] = ref.t_refined_s
    # The refined time mixes the video time (weight w = w_v / (w_v + w_a)) with an audio onset
    # and an offset independent of x and y, so cov(t, x) is w times the video one and the
    # correlation scales by w sigma_video / sigma_refined <= sqrt(w) <= 1: the bounce's
    # covariance stays positive semi-definite (sigma_refined carries the offset's error, so
    # it can exceed w sigma_video by much; scaling by sigma_refined / sigma_video could not).
    shrink = np.minimum(ref.video_weight * sigma_video / ref.sigma_refined_s, 1.0)
    for col in ("corr_tx", "corr_ty"):
        table[col] = table[col] * shrink
    table["sigma_t_s"] = ref.sigma_refined_s
    if not trust_sync:
        # The estimated offset's error (with the shared video parts it took on: loadings),
        # in every refined time by 1 - w; at most the time's own sigma, which the shared parts'
        # loadings of either sign can make smaller than the offset's share alone.
        table[SHARED_TIME_COLUMN] = np.minimum((1.0 - ref.video_weight) * ref.sigma_offset_s,
                                               ref.sigma_refined_s)
    return {"used": True, "offset_s": ref.offset_s, "offset_estimated": not trust_sync,
            "sigma_audio_s": ref.sigma_audio_s, "sigma_offset_s": ref.sigma_offset_s,
            "disagreement_rms_s": float(np.sqrt(np.nanmean(ref.disagreement_s**2)))}
