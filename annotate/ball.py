r"""Find the ball in each overhead frame: background model, colour, shape, sub-pixel centre.

The detector works in the chroma planes of the decoded YUV 4:2:0 frame (half resolution,
no colour conversion). A pixel's *ball score* is how far its chroma has moved, relative
to a per-pixel background model, toward the ball's colour:

.. math::

    s = \hat u \cdot \big( (C_b, C_r) - (C_b, C_r)_{bg} \big), \qquad
    \hat u = \frac{(C_b, C_r)_{ball} - (128, 128)}{\lVert \cdot \rVert}

A shadow darkens the floor but moves its chroma toward grey, not toward the ball's
colour, so it scores zero or less: *the shadow is not the ball*. Skin scores far lower
than a saturated ball. The background is a running average, updated every few frames
outside the ball's window, so a ball held still at the start is absorbed and re-found as
soon as it moves.

Sub-pixel centre and radius come from a *soft mask* :math:`w = \mathrm{clip}((s - s_{lo}) /
(s_{hi} - s_{lo}), 0, 1)` with the two levels set relative to the blob's own peak score, so
shading across the ball (its lit side scores higher) does not pull the centroid. The
centroid of a motion-blurred ball is the mean of its positions over the exposure; the
blob's covariance has the disc's :math:`r^2/4` across the blur and :math:`r^2/4 + \ell^2/12`
along it (blur length :math:`\ell`), so the radius is :math:`2\sqrt{\lambda_{min}}` and the
blur length is :math:`\sqrt{12(\lambda_{max} - \lambda_{min})}`.

The centre is then refined by fitting an image model of the blurred, shaded ball to the
score in the same window (:mod:`annotate.ballfit`: the clipped mask cuts the ball's soft,
compressed chroma edge at heights that depend on its shading, the floor and the blur; the
model follows that edge). The radius, the blur and the raw matte's covariance stay the
mask's.

Chroma sample (i, j) of a 4:2:0 frame (i the column) lies at luma (2i + 0.5, 2j + 0.5) when
the chroma is sited at the centre of its 2 x 2 luma block, as swscale writes it and the
simulator's footage has it (``CHROMA_SITING_PX``, pinned by a test that encodes a known disc
through PyAV), and at luma (2i, 2j + 0.5) when it is sited left, horizontally co-sited with
the even luma columns (MPEG-2, and H.264's and HEVC's default, ``chroma_sample_loc_type``
0: what most camera encoders write). Read the one way, footage of the other puts every
centre half a luma pixel off in u (``BallConfig.chroma_siting``, ``annotate bounces
--chroma-siting``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np
from numpy.typing import NDArray

from annotate import ballfit
from annotate.colour import YELLOW_CBCR, saturated_fraction
from hitme.video import Frame

CHROMA_SITINGS: dict[str, tuple[float, float]] = {"center": (0.5, 0.5), "left": (0.0, 0.5)}
"""Luma position (u, v) of chroma sample (0, 0) for each siting: chroma (i, j) is at luma
``(2i, 2j) +`` it."""

CHROMA_SITING_PX = CHROMA_SITINGS["center"]
"""The default siting's: chroma (i, j) at luma (2i + 0.5, 2j + 0.5)."""

LUMA_MATCH_SIGMA = 0.75
"""Gaussian blur, in chroma samples, that gives the luma of the chromaticity ratio the chroma
planes' softer edges (:func:`matched_luma`)."""

LUMA_MATCH_PAD = 2
"""Half-width of that blur's kernel, chroma samples (about 3 sigma)."""


def matched_luma(y: NDArray[np.uint8], bg_luma: NDArray, window):
    """The frame's and the background's luma over the chroma ``window``, at chroma resolution
    and blurred as the chroma is: ``(frame, background)``, float32.

    A 4:2:0 video's chroma planes are filtered down to half resolution and compressed
    harder than the luma (H.264 quantises chroma more coarsely), so the ball's chroma edge is
    wider than its luma edge. In the ratio chroma / luma a sharp luma edge under a soft
    chroma edge draws a rim that depends on the floor's brightness and the ball's shading
    there, which the motion blur stretches along the flight. Measured on the simulated
    1080p footage (CRF 23, 1/60 s blur): the centre's per-frame scatter about the exact image
    of the ball falls from 0.27 / 0.52 px (u / v) to about 0.19 / 0.35 px. The background's
    luma (``bg_luma``, chroma resolution, the whole frame) is blurred the same way, so a
    floor edge (the paper's border, a tag) stays out of the ratio. Both are blurred with
    their surroundings (``LUMA_MATCH_PAD`` samples, clipped by the image's border).
    """
    xa, ya, xb, yb = window
    h, w = bg_luma.shape
    pad = LUMA_MATCH_PAD
    x0, y0, x1, y1 = max(xa - pad, 0), max(ya - pad, 0), min(xb + pad, w), min(yb + pad, h)
    inner = np.s_[ya - y0:yb - y0, xa - x0:xb - x0]
    # INTER_AREA halving of the luma is the mean of each chroma sample's 2 x 2 block.
    y2 = cv2.resize(y[2 * y0:2 * y1, 2 * x0:2 * x1].astype(np.float32), (x1 - x0, y1 - y0),
                    interpolation=cv2.INTER_AREA)
    ksize = (2 * pad + 1, 2 * pad + 1)
    frame = cv2.GaussianBlur(y2, ksize, LUMA_MATCH_SIGMA)[inner]
    bg = cv2.GaussianBlur(np.ascontiguousarray(bg_luma[y0:y1, x0:x1], np.float32), ksize,
                          LUMA_MATCH_SIGMA)[inner]
    return frame, bg


@dataclass(frozen=True)
class BallConfig:
    """Ball detector settings.

    Attributes
    ----------
    ball_cbcr : (float, float)
        The ball's chroma (Cb, Cr); yellow by default.
    min_score : float
        Chroma shift toward the ball colour, in code values, that a pixel needs to be a
        candidate.
    radius_px : float or None
        Expected image radius at floor contact, pixels (from the camera), to reject blobs
        far too small or too large; None accepts any blob of at least ``min_area_px``.
    background_every : int
        Update the background every this many frames.
    background_rate : float
        Running-average weight of each update.
    min_area_px : float
        Smallest blob, luma px^2.
    fit_model : bool
        Refine the soft mask's centre by fitting the image model of the blurred, shaded ball
        to the chroma score (:mod:`annotate.ballfit`); False: the moments alone.
    chroma_siting : str
        Where the video's chroma samples lie, a key of ``CHROMA_SITINGS``: ``"center"`` (of
        each 2 x 2 luma block) or ``"left"`` (co-sited with the even luma columns).

    Raises
    ------
    ValueError
        ``chroma_siting`` is not one of them.
    """

    ball_cbcr: tuple[float, float] = YELLOW_CBCR
    min_score: float = 30.0
    radius_px: float | None = None
    background_every: int = 15
    background_rate: float = 0.2
    min_area_px: float = 12.0
    fit_model: bool = True
    chroma_siting: str = "center"

    def __post_init__(self) -> None:
        if self.chroma_siting not in CHROMA_SITINGS:
            raise ValueError(f"chroma_siting must be one of {', '.join(CHROMA_SITINGS)}, "
                             f"got {self.chroma_siting!r}")

    @property
    def siting_px(self) -> tuple[float, float]:
        """Luma position of chroma sample (0, 0) (``CHROMA_SITINGS``)."""
        return CHROMA_SITINGS[self.chroma_siting]


@dataclass(frozen=True)
class BallObservation:
    """The ball in one frame, in luma pixel coordinates (OpenCV convention).

    Attributes
    ----------
    frame : int
    t_s : float
    u_px, v_px : float
        Soft-mask centroid.
    radius_px : float
        ``2 sqrt(lambda_min)`` of the blob covariance.
    blur_px : float
        Blur length along the major axis.
    area_px : float
        Soft-mask area (luma pixels).
    roundness : float
        Soft-mask area over the area of a blurred disc of the measured radius and blur
        (1 for an unoccluded ball; a hand over the ball lowers it).
    peak_score : float
    cov_uu_px2, cov_uv_px2, cov_vv_px2 : float
        Second moments of the raw (unclipped) matte, luma px^2: the disc's r^2/4 plus the
        motion blur's l^2/12 along the motion (used to measure the exposure).
    shade_u, shade_v : float
        The fitted shading's gradient over its level at the centre (:class:`annotate.ballfit.
        DiscFit`): points to the ball's lit side in the image, where the detected centre is
        pulled (:func:`annotate.fit.bias_patterns`); NaN without the model fit.
    saturated : float
        The share of the ball's soft mask whose colour is at the sensor's top in some channel
        (:func:`annotate.colour.saturated_fraction`): a camera that brightens the scene clips
        the ball's lit side, which pulls the centre further toward it
        (:func:`annotate.allowances.lit_allowance`); NaN where not measured.
    """

    frame: int
    t_s: float
    u_px: float
    v_px: float
    radius_px: float
    blur_px: float
    area_px: float
    roundness: float
    peak_score: float
    cov_uu_px2: float = float("nan")
    cov_uv_px2: float = float("nan")
    cov_vv_px2: float = float("nan")
    shade_u: float = float("nan")
    shade_v: float = float("nan")
    saturated: float = float("nan")


def _percentile90(x: NDArray) -> float:
    """``np.percentile(x, 90)`` (linear interpolation) by a partial sort: several times faster on the
    few hundred pixels of a blob, where np.percentile's generality is most of its cost."""
    x = np.asarray(x, dtype=np.float64).ravel()
    pos = 0.9 * (x.size - 1)
    lo = int(pos)
    hi = min(lo + 1, x.size - 1)
    part = np.partition(x, [lo, hi])
    return float(part[lo] + (part[hi] - part[lo]) * (pos - lo))


def _covers(score, xa: int, ya: int, xb: int, yb: int) -> bool:
    """Whether the score window ``(s, sx, sy)`` holds the chroma window [xa, xb) x [ya, yb)."""
    s, sx, sy = score
    return sx <= xa and sy <= ya and xb <= sx + s.shape[1] and yb <= sy + s.shape[0]


def _observation(frame: Frame, window, wgt, raw, m00: float, peak: float,
                 siting: tuple[float, float]) -> BallObservation:
    """The detection from the soft mask's moments (centre, radius, blur) and the raw
    matte's covariance, in luma pixels (chroma sample (0, 0) at luma ``siting``)."""
    xa, ya, xb, yb = window
    ii = np.arange(xa, xb, dtype=np.float64)[None, :]
    jj = np.arange(ya, yb, dtype=np.float64)[:, None]
    ci = float((wgt * ii).sum() / m00)
    cj = float((wgt * jj).sum() / m00)
    di, dj = ii - ci, jj - cj
    cov = np.array([
        [(wgt * di * di).sum(), (wgt * di * dj).sum()],
        [(wgt * di * dj).sum(), (wgt * dj * dj).sum()],
    ]) / m00
    # Eigenvalues of the symmetric 2x2 in closed form (eigvalsh's LAPACK call costs more
    # than the rest of these moments).
    mid = 0.5 * (cov[0, 0] + cov[1, 1])
    dev = np.hypot(0.5 * (cov[0, 0] - cov[1, 1]), cov[0, 1])
    lam = (mid - dev, mid + dev)
    r00 = float(raw.sum())
    ri, rj = (raw * ii).sum() / r00, (raw * jj).sum() / r00
    raw_cov = 4.0 * np.array([(raw * (ii - ri) ** 2).sum(), (raw * (ii - ri) * (jj - rj)).sum(),
                              (raw * (jj - rj) ** 2).sum()]) / r00
    # Chroma -> luma pixels: scale 2, offset by the chroma siting.
    r = 2.0 * 2.0 * np.sqrt(max(lam[0], 1e-6))
    blur = 2.0 * np.sqrt(max(12.0 * (lam[1] - lam[0]), 0.0))
    area = 4.0 * m00
    expected = np.pi * r * r + 2.0 * r * blur
    return BallObservation(
        frame.index, frame.t_s, 2.0 * ci + siting[0], 2.0 * cj + siting[1],
        float(r), float(blur), area, float(area / expected) if expected > 0 else 0.0, peak,
        *map(float, raw_cov),
    )


def _major_axis(uu: float, uv: float, vv: float) -> tuple[float, float]:
    """Unit eigenvector of the larger eigenvalue of the symmetric ``[[uu, uv], [uv, vv]]``,
    in closed form (eigh's LAPACK call costs more than the rest of the start); (0, 1) when
    the two are equal, (0, 0) when the matrix is not finite. Its sign is arbitrary, as
    eigh's is: the blurred disc is the same with the blur vector reversed."""
    if not all(map(math.isfinite, (uu, uv, vv))):
        return 0.0, 0.0
    lam = 0.5 * (uu + vv) + math.hypot(0.5 * (uu - vv), uv)
    x, y = (lam - vv, uv) if uu >= vv else (uv, lam - uu)
    norm = math.hypot(x, y)
    return (x / norm, y / norm) if norm > 0 else (0.0, 1.0)


def _model_fitted(obs: BallObservation, score: NDArray, window,
                  siting: tuple[float, float]) -> BallObservation:
    """``obs`` with the centre of the image model fitted to the chroma score
    (:func:`annotate.ballfit.fit_disc`), started from the moments; ``obs`` unchanged when
    the fit fails.

    The radius stays the moments': the fitted one scatters less (0.8 % against 1.2 % of the
    exact one on the simulated 1080p footage) but grows with the blur length (0.971 of the
    exact radius below 8 px of blur, 0.976 at 8-16 px, 0.982 above: the blur vector also takes
    up the off-axis sphere's elliptical outline), so it reads the ball higher while it falls
    fast than while it rises. The bounce times took that for a time lag (video-only RMS 1.28
    against 1.16 ms refitted with the moments' radius), and the readout estimated from the
    ballistic fit for a time lag along the image rows (7.6 +- 3.1 ms for a global shutter on
    one seed).
    """
    # The blur's direction: the raw matte's major axis.
    du, dv = _major_axis(obs.cov_uu_px2, obs.cov_uv_px2, obs.cov_vv_px2)
    blur = max(obs.blur_px, 0.5)
    start = (obs.u_px, obs.v_px, obs.radius_px, blur * du, blur * dv)
    origin = (2.0 * window[0] + siting[0], 2.0 * window[1] + siting[1])
    fit = ballfit.fit_disc(score, origin, start)
    if not fit.ok:
        return obs
    return replace(obs, u_px=fit.u_px, v_px=fit.v_px, shade_u=fit.shade_u, shade_v=fit.shade_v)


class BallDetector:
    """Stateful per-frame detector (the background model is its state).

    Examples
    --------
    >>> import numpy as np
    >>> from hitme.video import Frame
    >>> h, w = 120, 160
    >>> y = np.full((h, w), 200, np.uint8)
    >>> cb = np.full((h // 2, w // 2), 128, np.uint8)
    >>> cr = cb.copy()
    >>> det = BallDetector(BallConfig())
    >>> det.detect(Frame.from_planes(0, 0.0, y, cb, cr)) is None
    True
    >>> jj, ii = np.mgrid[0:h // 2, 0:w // 2]
    >>> disc = (ii - 40.0) ** 2 + (jj - 30.0) ** 2 < 8.0 ** 2
    >>> cb2, cr2 = cb.copy(), cr.copy()
    >>> cb2[disc], cr2[disc] = 43, 156
    >>> obs = det.detect(Frame.from_planes(1, 0.033, y, cb2, cr2))
    >>> round(obs.u_px, 1), round(obs.v_px, 1)   # chroma (40, 30) -> luma (80.5, 60.5)
    (80.5, 60.5)
    """

    def __init__(self, config: BallConfig) -> None:
        self.config = config
        d = np.asarray(config.ball_cbcr, dtype=np.float64) - 128.0
        n = float(np.linalg.norm(d))
        if n < 10:
            raise ValueError("ball_cbcr is too close to grey to be told from the floor")
        self._u = (d / n).astype(np.float32)
        self._bg: NDArray[np.float32] | None = None  # (h, w, 2) Cb, Cr
        self._count = 0
        self._last: BallObservation | None = None

    def _chromaticity(self, cb, cr, y):
        """Ball-direction chromaticity: ``u . (Cb - 128, Cr - 128) / (Y - 16)``."""
        c = (np.asarray(cb, np.float32) - 128.0) * self._u[0]
        c += (np.asarray(cr, np.float32) - 128.0) * self._u[1]
        return c / np.maximum(np.asarray(y, np.float32) - 16.0, 8.0)

    def _score(self, cb, cr, bg):
        s = (cb.astype(np.float32) - bg[..., 0]) * self._u[0]
        s += (cr.astype(np.float32) - bg[..., 1]) * self._u[1]
        return s

    def detect(self, frame: Frame) -> BallObservation | None:
        """Update the background with ``frame`` and return the ball in it, or None."""
        if self._bg is None:
            self._bg = self._planes(frame).astype(np.float32)
            self._count = 1
            return None
        obs, window = None, None
        if self._last is not None and frame.t_s - self._last.t_s < 0.1:
            obs, window = self._search_near(frame, self._last)
        if obs is None:
            obs, window = self._search_all(frame, step=4 if self._last is None else 2)
        self._last = obs if obs is not None else self._last
        if obs is None and self._last is not None and frame.t_s - self._last.t_s >= 0.1:
            self._last = None
        self._update_background(frame, window)
        return obs

    def _blobs(self, s: NDArray[np.float32], scale: float):
        """Connected components of ``s > min_score``; (stats, areas in luma px, ok mask)."""
        cfg = self.config
        _, mask = cv2.threshold(s, cfg.min_score, 255, cv2.THRESH_BINARY)
        mask = mask.astype(np.uint8)
        if not cv2.countNonZero(mask):
            # Most whole-frame searches (no ball in view) end here, before the labelling.
            return np.zeros((0, 5), np.int32), np.zeros(0), np.zeros(0, bool)
        n, _, stats, _ = cv2.connectedComponentsWithStats(mask, 8)
        areas = stats[1:, cv2.CC_STAT_AREA].astype(np.float64) * scale
        ok = areas >= cfg.min_area_px
        if cfg.radius_px is not None:
            a0 = np.pi * cfg.radius_px**2
            ok &= (areas > 0.15 * a0) & (areas < 8.0 * a0)
        return stats[1:], areas, ok

    def _search_all(self, frame: Frame, step: int):
        """Coarse search of the whole frame on every ``step``-th chroma sample."""
        cb, cr, bg = frame.cb, frame.cr, self._bg
        s = self._score(cb[::step, ::step], cr[::step, ::step], bg[::step, ::step])
        stats, areas, ok = self._blobs(s, 4.0 * step * step)
        if not ok.any():
            return None, None
        k = int(np.argmax(np.where(ok, areas, -1.0)))
        x, y, w, h = stats[k, :4]
        return self._refine(frame, step * x, step * y, step * w + step, step * h + step)

    def _search_near(self, frame: Frame, last: BallObservation):
        """Search a window around the ball's last position (chroma coordinates)."""
        hc, wc = frame.cb.shape
        r = max(last.radius_px, 4.0) / 2 + last.blur_px / 2
        half = int(2 * r + 16)
        su, sv = self.config.siting_px
        ci, cj = int(round((last.u_px - su) / 2)), int(round((last.v_px - sv) / 2))
        xa, xb = max(ci - half, 0), min(ci + half, wc)
        ya, yb = max(cj - half, 0), min(cj + half, hc)
        if xb - xa < 4 or yb - ya < 4:
            return None, None
        s = self._score(frame.cb[ya:yb, xa:xb], frame.cr[ya:yb, xa:xb], self._bg[ya:yb, xa:xb])
        stats, areas, ok = self._blobs(s, 4.0)
        if not ok.any():
            return None, None
        k = int(np.argmax(np.where(ok, areas, -1.0)))
        x, y, w, h = stats[k, :4]
        return self._refine(frame, xa + x, ya + y, w, h, score=(s, xa, ya))

    @staticmethod
    def _planes(frame: Frame) -> NDArray[np.uint8]:
        """(h, w, 3) uint8: Cb, Cr and the luma averaged to chroma resolution."""
        h, w = frame.cb.shape
        y2 = cv2.resize(frame.y[: 2 * h, : 2 * w], (w, h), interpolation=cv2.INTER_AREA)
        return cv2.merge([frame.cb, frame.cr, y2])

    def _refine(self, frame: Frame, x0: int, y0: int, w: int, h: int, score=None):
        """Soft-mask moments in a window around a coarse blob (chroma coordinates).

        ``score`` is an optional ``(s, xa, ya)``: the ball score already computed on a window
        whose top-left chroma sample is ``(xa, ya)``, reused when it covers this window.
        Returns ``(observation or None, window)``.
        """
        cfg = self.config
        hc, wc = frame.cb.shape
        pad = max(4, (w + h) // 4)
        xa, xb = max(x0 - pad, 0), min(x0 + w + pad, wc)
        ya, yb = max(y0 - pad, 0), min(y0 + h + pad, hc)
        bg = self._bg[ya:yb, xa:xb]
        if score is not None and _covers(score, xa, ya, xb, yb):
            s0, sx, sy = score
            s = s0[ya - sy:yb - sy, xa - sx:xb - sx]
        else:
            s = self._score(frame.cb[ya:yb, xa:xb], frame.cr[ya:yb, xa:xb], bg)
        window = (xa, ya, xb, yb)
        core = s > cfg.min_score
        if core.sum() < 2:
            return None, window
        mattes = self._mattes(frame, window, bg, core)
        if mattes is None:
            return None, window
        wgt, raw = mattes
        m00 = float(wgt.sum())
        if m00 < 2.0:
            return None, window
        obs = _observation(frame, window, wgt, raw, m00, _percentile90(s[core]), cfg.siting_px)
        obs = replace(obs, saturated=saturated_fraction(frame, window, wgt))
        if cfg.fit_model:
            obs = _model_fitted(obs, s, window, cfg.siting_px)
        return obs, window

    def _mattes(self, frame: Frame, window, bg, core):
        """The ball's soft mask (weights in [0, 1]) and raw matte in ``window``, or None.

        Alpha matte in chromaticity (chroma over luma): a shaded ball and a shadowed floor
        keep their chromaticity, so the dark side of the ball weighs as much as the lit side
        and the shadow stays out; each pixel's own background is used, so a ball half over
        beige paper and half over white is weighted evenly. The luma of the ratio is blurred
        to the chroma's sharpness first (:func:`matched_luma`).
        """
        xa, ya, xb, yb = window
        cb, cr = frame.cb[ya:yb, xa:xb], frame.cr[ya:yb, xa:xb]
        y_c, bg_y = matched_luma(frame.y, self._bg[..., 2], window)
        q = self._chromaticity(cb, cr, y_c)
        q_bg = self._chromaticity(bg[..., 0], bg[..., 1], bg_y)
        s_q = q - q_bg
        ref = _percentile90(s_q[core])
        if ref <= 0:
            return None
        alpha = s_q / ref
        lo, hi = 0.3, 0.7
        # Keep only the component that holds the core, so a neighbour does not leak in.
        n, labels = cv2.connectedComponents((alpha > lo).astype(np.uint8), connectivity=8)
        main = 1
        if n > 2:
            counts = np.bincount(labels.ravel(), weights=core.ravel().astype(float))
            counts[0] = 0
            main = int(np.argmax(counts))
            alpha = np.where(labels == main, alpha, lo)
        wgt = np.clip((alpha - lo) / (hi - lo), 0.0, 1.0)
        # The raw matte (unclipped) keeps the motion blur's variance l^2 / 12 along the
        # motion, which the clipped mask removes; its moments measure the exposure.
        near = cv2.dilate((labels == main).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        raw = np.where(near, np.clip(s_q / ref, 0.0, 1.0), 0.0)
        return wgt, raw

    def _update_background(self, frame: Frame, window) -> None:
        cfg = self.config
        self._count += 1
        if self._count % cfg.background_every:
            return
        # accumulateWeighted takes the uint8 planes as they are (no float copy of the frame).
        cur = self._planes(frame)
        if window is None:
            cv2.accumulateWeighted(cur, self._bg, cfg.background_rate)
            return
        xa, ya, xb, yb = window
        # Grow the excluded window by its own size: the blurred ball and the hand near it.
        gx, gy = (xb - xa) // 2, (yb - ya) // 2
        hc, wc = frame.cb.shape
        excl = np.s_[max(ya - gy, 0):min(yb + gy, hc), max(xa - gx, 0):min(xb + gx, wc)]
        # Same as a masked update, but the unmasked one is several times faster: update
        # everything, then put the excluded window back.
        kept = self._bg[excl].copy()
        cv2.accumulateWeighted(cur, self._bg, cfg.background_rate)
        self._bg[excl] = kept
