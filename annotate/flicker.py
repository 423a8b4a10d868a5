r"""Mains flicker and exposure steps, measured from the footage's brightness.

Each frame is reduced to its *row profile* :math:`b_k(v)`, the mean luma of row v (every
``ROW_STEP``-th row, every ``COLUMN_STEP``-th column: 65 000 additions per 1080p frame). The light of a
lamp on the mains, :math:`L(t) = 1 + m\cos(2\pi f t + \varphi)` (f = 100 or 120 Hz), integrated
over each row's exposure (simulate's (F1)) gives

.. math:: b_k(v) = B(v)\, g_k\, \bigl(1 + a \cos(2\pi f (t_k + R v / H) + \varphi)\bigr),
    \qquad a = m\,\mathrm{sinc}(f T),

with :math:`B` the scene, :math:`g_k` the camera's gain (auto-exposure steps) and R the
rolling shutter's readout. Dividing each profile by its own mean removes :math:`g_k`; dividing
by the median of its neighbours' normalised profiles removes :math:`B` (the phases of a beat
spread over a window of frames average the cosine out). What is left, :math:`r_k(v)`, is

- with a rolling shutter, a cosine down the image of period :math:`P = H/(fR)` rows (bands),
  whose phase at row 0 advances by :math:`2\pi f \Delta t` between frames: the period gives
  :math:`fR`, the phase's advance picks f among 100 and 120 Hz, and :math:`R = H/(fP)`;
- with a global shutter, a constant per frame that beats at :math:`f` aliased by the frame
  rate (120 Hz at 30 or 60 fps aliases to 0: invisible, and harmless).

Exposure steps are jumps of :math:`\log g_k` between consecutive frames far beyond the
frame-to-frame scatter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

COLUMN_STEP = 16
ROW_STEP = 2
MAINS_HZ = (100.0, 120.0)
WINDOW = 9
BEAT_WINDOW = 31
MIN_DEPTH = 0.01
STEP_MIN = 0.03
PERIOD_REL_FLOOR = 0.003
BAND_SAMPLE = 20
"""Frames whose strongest row cosine is looked for (the period is then refined on all)."""
STILL_BANDS = 0.1
"""Bands whose phase advances by less than this fraction of a cycle per frame stand still."""
STILL_MIN_CYCLES = 0.5
"""Fewest band cycles down the image a still-band period is looked for at."""
UNCLIPPED_LUMA = (16, 160)
"""Luma range of the first frame's pixels that stay clear of clipping in later frames (an
auto-exposure step of +1/3 stop and a 10 % band bring 160 to 220)."""
UNCLIPPED_MIN_PIXELS = 4
"""Fewest unclipped pixels a row needs in the second profile."""
STILL_BLOCKS = 8
"""Contiguous blocks of frames whose separate periods give a still-band period's sigma."""


class RowProfiles:
    """Every frame's row profile (:meth:`add`), and a second one over the pixels
    that stay clear of clipping.

    A pixel that clips in a bright band (white paper under a gain step) flattens the band
    where it clips, by an amount that varies down the image with the lighting, and so
    biases a band period that must come from a small variation (:func:`still_bands`: 3 %
    on the simulated action camera). The second profile is the mean over the pixels between
    UNCLIPPED_LUMA in the first frame (the same pixels in every frame, so the scene stays the
    same); NaN on rows with fewer than UNCLIPPED_MIN_PIXELS of them.
    """

    def __init__(self) -> None:
        self._all: list[NDArray[np.float32]] = []
        self._clear: list[NDArray[np.float32]] = []
        self._mask: NDArray[np.float32] | None = None
        self._count: NDArray[np.float32] | None = None

    def add(self, luma: NDArray[np.uint8]) -> None:
        """One frame ``(H, W)``: its row profile, the mean luma ``(H / ROW_STEP,)`` of every
        ROW_STEP-th row over every COLUMN_STEP-th column (a tenth of a millisecond per 1080p
        frame), and its mean over the unclipped pixels."""
        sub = luma[::ROW_STEP, ::COLUMN_STEP]
        self._all.append(sub.mean(axis=1, dtype=np.float32))
        if self._mask is None:
            lo, hi = UNCLIPPED_LUMA
            self._mask = ((sub >= lo) & (sub <= hi)).astype(np.float32)
            n = self._mask.sum(axis=1)
            self._count = np.where(n >= UNCLIPPED_MIN_PIXELS, n, np.nan).astype(np.float32)
        self._clear.append(np.einsum("ij,ij->i", sub, self._mask) / self._count)

    def all(self) -> NDArray[np.float64]:
        """``(N, H / ROW_STEP)``: every frame's row profile."""
        return np.asarray(self._all, dtype=np.float64)

    def unclipped(self) -> NDArray[np.float64]:
        """``(N, H / ROW_STEP)``: every frame's mean over the unclipped pixels (NaN rows)."""
        return np.asarray(self._clear, dtype=np.float64)


@dataclass(frozen=True)
class Flicker:
    """What the brightness says.

    Attributes
    ----------
    frequency_hz : float or None
        100 or 120 (None: no flicker detected).
    depth : float
        Amplitude a of the recorded modulation (the lamp's depth times sinc(f T)).
    bands : bool
        Whether it draws bands (a rolling shutter), with their period in rows.
    period_rows, sigma_period_rows : float
    readout_s, sigma_readout_s : float
        :math:`R = H / (f P)` and its sigma (NaN without bands, or with bands that stand
        still).
    steps : tuple of (frame, ratio)
        Exposure steps: the frame at which the brightness changed and by what factor.
    still : bool
        The bands stand still between frames (their period then comes from how they vary
        over the whole video, :func:`still_bands`).
    aliases : tuple of (frequency_hz, readout_s)
        Bands that stand still do not say which mains frequency drew them: the readouts the
        other still frequencies would give (within one frame interval), for the caller to
        choose among with another estimate.
    measured : bool
        False for footage too short to look for flicker (fewer than ``2 WINDOW`` frames):
        not known to be steady.
    """

    frequency_hz: float | None
    depth: float
    bands: bool
    period_rows: float
    sigma_period_rows: float
    readout_s: float
    sigma_readout_s: float
    steps: tuple[tuple[int, float], ...]
    aliases: tuple[tuple[float, float], ...] = ()
    still: bool = False
    measured: bool = True

    @property
    def steady(self) -> bool:
        """The footage was long enough to look for flicker, and neither flicker nor an
        exposure step was found: the light and the exposure hold (``FitConfig.steady_light``)."""
        return self.measured and self.frequency_hz is None and not self.steps

    def candidates(self) -> list[tuple[float, float]]:
        """Every readout ``(R, sigma)`` the bands allow: the one found first, then its aliases
        (the same relative sigma); empty without a readout."""
        if not np.isfinite(self.readout_s):
            return []
        rel = self.sigma_readout_s / self.readout_s
        return [(self.readout_s, self.sigma_readout_s)] + [(r, rel * r) for _, r in self.aliases]

    def summary(self) -> dict:
        return {"frequency_hz": self.frequency_hz, "depth": round(self.depth, 4),
                "bands": self.bands,
                "band_period_rows": None if not self.bands else round(self.period_rows, 2),
                "bands_still": self.still,
                "aliases": [{"frequency_hz": f, "readout_s": r} for f, r in self.aliases],
                "exposure_steps": [{"frame": k, "ratio": round(r, 4)} for k, r in self.steps],
                "steady": self.steady}


def exposure_steps(level: NDArray[np.float64]) -> tuple[tuple[int, float], ...]:
    """Frames ``k`` where ``log level`` jumps from frame k - 1 far beyond its scatter."""
    d = np.diff(np.log(level))
    if len(d) < 5:
        return ()
    scatter = 1.4826 * float(np.median(np.abs(d - np.median(d))))
    hits = np.flatnonzero(np.abs(d) > max(STEP_MIN, 8 * scatter))
    return tuple((int(k + 1), float(np.exp(d[k]))) for k in hits)


def _window_sum(v: NDArray[np.float64], half: int) -> NDArray[np.float64]:
    """Sums of the rows of ``v`` ``(N, ...)`` over each row's window of ``half`` rows either
    side (cut short at the ends)."""
    n = len(v)
    c = np.concatenate([np.zeros((1, *v.shape[1:])), np.cumsum(v, axis=0)])
    return c[np.clip(np.arange(n) + half + 1, 0, n)] - c[np.clip(np.arange(n) - half, 0, n)]


def normalised_ratios(profiles: NDArray[np.float64]) -> NDArray[np.float64]:
    """``r_k(v)``: each profile over its mean, over the median of its neighbours ``(N, H)``."""
    p = profiles / profiles.mean(axis=1, keepdims=True)
    # A running mean, not a median: the beat's phases cycle, and their mean is what cancels.
    half = WINDOW // 2
    return p / (_window_sum(p, half) / _window_sum(np.ones((len(p), 1)), half))


def _over_trend(level: NDArray[np.float64]) -> NDArray[np.float64]:
    """Each frame's level over the running median of ``WINDOW`` frames about it, less 1 (a
    median follows exposure steps without smearing them)."""
    half = WINDOW // 2
    padded = np.pad(level, half, constant_values=np.nan)
    trend = np.nanmedian(np.lib.stride_tricks.sliding_window_view(padded, WINDOW), axis=1)
    return level / trend - 1.0


def _band_fit(ratio: NDArray[np.float64]) -> tuple[float, float, complex]:
    """Period (rows), amplitude and complex phasor at row 0 of the strongest row cosine."""
    h = len(ratio)
    x = ratio - ratio.mean()
    spec = np.fft.rfft(x * np.hanning(h), n=4 * h)
    freqs = np.fft.rfftfreq(4 * h)
    lo = np.searchsorted(freqs, 1.0 / h)  # at least one period in the image
    k = lo + int(np.argmax(np.abs(spec[lo:])))
    nu = float(freqs[k])
    v = np.arange(h)
    basis = np.column_stack([np.cos(2 * np.pi * nu * v), np.sin(2 * np.pi * nu * v),
                             np.ones(h)])
    c, *_ = np.linalg.lstsq(basis, ratio, rcond=None)
    return 1.0 / nu, float(np.hypot(c[0], c[1])), complex(c[0], -c[1])


def _refine_period(ratios: NDArray[np.float64], period0: float) -> float:
    """The common row period maximising the summed band power of ``ratios`` ``(N, H)``."""
    from scipy.optimize import minimize_scalar

    h = ratios.shape[1]
    v = np.arange(h)
    x = ratios - ratios.mean(axis=1, keepdims=True)

    def power(nu):
        e = np.exp(-2j * np.pi * nu * v)
        return -float(np.sum(np.abs(x @ e) ** 2))

    nu0 = 1.0 / period0
    res = minimize_scalar(power, bounds=(nu0 * 0.9, nu0 * 1.1), method="bounded",
                          options={"xatol": 1e-7 * nu0})
    return 1.0 / float(res.x)


def _phasors(ratios: NDArray[np.float64], period: float) -> NDArray[np.complex128]:
    """Each frame's band phasor ``a exp(i psi)`` at row 0 for the given period."""
    h = ratios.shape[1]
    v = np.arange(h)
    x = ratios - ratios.mean(axis=1, keepdims=True)
    return 2.0 * (x @ np.exp(-2j * np.pi * v / period)) / h


def _best_frequency(phase_series: NDArray[np.complex128], t_s: NDArray[np.float64]):
    """The mains harmonic whose phase advance explains the series; its coherence 0..1."""
    unit = phase_series / np.maximum(np.abs(phase_series), 1e-12)
    scores = [abs(np.mean(unit * np.exp(-2j * np.pi * f * t_s))) for f in MAINS_HZ]
    k = int(np.argmax(scores))
    return MAINS_HZ[k], float(scores[k])


def _basis(v: NDArray[np.float64], nu: float) -> NDArray[np.float64]:
    """Orthonormal columns spanning an offset and a cosine of ``nu`` cycles per row at rows v."""
    q, _ = np.linalg.qr(np.column_stack([np.ones_like(v), np.cos(2 * np.pi * nu * v),
                                         np.sin(2 * np.pi * nu * v)]))
    return q


def _rss(x: NDArray[np.float64], v: NDArray[np.float64], nu: float,
         total: float | None = None) -> float:
    """Residual sum of squares of every row of ``x`` ``(N, len(v))`` fitted by its own offset
    and cosine of ``nu`` cycles per row (least squares, shared frequency); ``total`` is
    ``sum(x**2)`` when the caller has it."""
    if total is None:
        total = float(np.sum(x * x))
    return float(total - np.sum((x @ _basis(v, nu)) ** 2))


def _ls_period(x: NDArray[np.float64], v: NDArray[np.float64], lo: float, hi: float,
               step: float) -> float:
    """The row frequency (cycles per row) in ``[lo, hi]`` minimising :func:`_rss`: a scan
    at ``step``, refined by bounded minimisation."""
    from scipy.optimize import minimize_scalar

    total = float(np.sum(x * x))
    grid = np.arange(lo, hi, step)
    # The scan's bases side by side: one matrix product for all of them (one per frequency
    # is as many small products, each split over the BLAS threads: 5x the CPU time).
    proj = x @ np.concatenate([_basis(v, nu) for nu in grid], axis=1)
    k = int(np.argmin(total - np.einsum("ij,ij->j", proj, proj).reshape(-1, 3).sum(axis=1)))
    a, b = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
    res = minimize_scalar(lambda nu: _rss(x, v, nu, total), bounds=(a, b), method="bounded",
                          options={"xatol": step * 1e-4})
    return float(res.x)


def still_frequencies(dt_s: float) -> list[float]:
    """The mains frequencies whose bands advance by at most STILL_BANDS cycles per frame."""
    out = []
    for f in MAINS_HZ:
        adv = (f * dt_s) % 1.0
        if min(adv, 1.0 - adv) <= STILL_BANDS:
            out.append(f)
    return out


def still_bands(prof: NDArray[np.float64], t: NDArray[np.float64], height: int,
                steps: tuple) -> Flicker | None:
    r"""Bands that (nearly) stand still: their period from how they vary over the video.

    A running mean removes still bands with the scene. But the bands' phase at row 0,
    :math:`\psi_k`, still varies between frames — frame-time jitter, a mains frequency a
    little off the frame rate's multiple (120 Hz at 59.94 fps drifts by 0.12 Hz) — while the
    scene does not. So each log profile minus the video's mean log profile is
    :math:`a\,\mathrm{Re}[e^{i\nu v}(e^{i\psi_k} - \overline{e^{i\psi}})]`: a cosine of exactly
    the bands' period whatever the phases, the scene gone. Its period is the least-squares
    one shared by all frames; its sigma the scatter of the periods of STILL_BLOCKS contiguous
    blocks of frames over :math:`\sqrt{n}`, floored at PERIOD_REL_FLOOR. Which mains
    frequency drew still bands the footage cannot say (every still frequency is
    ``aliases``); only readouts within one frame interval are kept. None when what varies is
    not a band (bands truly frozen, or none), or is bands whose phase advances as a moving
    frequency's would (those are :func:`_moving_bands`').
    """
    dt_s = float(np.median(np.diff(t)))
    freqs = still_frequencies(dt_s)
    rows = np.all(np.isfinite(prof), axis=0) & np.all(prof > 0, axis=0)
    if not freqs or len(prof) < STILL_BLOCKS * 4 or rows.sum() < 16:
        return None
    v = np.flatnonzero(rows).astype(np.float64)
    lp = np.log(prof[:, rows])
    lp -= lp.mean(axis=1, keepdims=True)
    x = lp - lp.mean(axis=0)
    h = prof.shape[1]
    hi = max(freqs) * dt_s * 1.05 / h
    if hi <= STILL_MIN_CYCLES / h:
        return None
    nu = _ls_period(x, v, STILL_MIN_CYCLES / h, hi, 0.02 / h)
    ph = 2.0 * (x @ np.exp(-2j * np.pi * nu * v)) / len(v)
    centred = x - x.mean(axis=1, keepdims=True)
    explained = 1.0 - _rss(x, v, nu) / max(float(np.sum(centred**2)), 1e-30)
    depth = float(np.sqrt(np.mean(np.abs(ph) ** 2)))
    unit = ph / np.maximum(np.abs(ph), 1e-12)
    if depth < MIN_DEPTH or explained < 0.5 or any(
            abs(np.mean(unit * np.exp(-2j * np.pi * f * t))) > 0.7
            for f in MAINS_HZ if f not in freqs):
        return None
    blocks = np.array([_ls_period(b, v, nu * 0.9, nu * 1.1, 0.02 * nu)
                       for b in np.array_split(x, STILL_BLOCKS)])
    rel = float(np.hypot(np.std(blocks, ddof=1) / np.sqrt(len(blocks)) / nu,
                         PERIOD_REL_FLOOR))
    p_rows = height / h / nu
    found = [(f, height / (f * p_rows)) for f in freqs if height / (f * p_rows) <= 1.02 * dt_s]
    if not found or rel > 0.1:
        return None
    (f, readout), aliases = found[0], tuple(found[1:])
    return Flicker(f, depth, True, p_rows, rel * p_rows, readout, rel * readout, steps,
                   aliases, still=True)


def _beat_fit(x: NDArray[np.float64], t: NDArray[np.float64]) -> tuple[float, complex] | None:
    """Each frame's level beating at f aliased by the frame rate (a global shutter's flicker):
    ``(f, c)`` with the beat ``Re(c exp(2 pi i f t))`` in ``x``, the level over its running
    median (:func:`_over_trend`), or None when no mains frequency stands out of the noise."""
    phasors = [2 * np.mean(x * np.exp(-2j * np.pi * f * t)) for f in MAINS_HZ]
    k = int(np.argmax(np.abs(phasors)))
    noise = 2 * float(np.std(x)) / np.sqrt(len(x))
    if abs(phasors[k]) > max(MIN_DEPTH, 4 * noise):
        return MAINS_HZ[k], complex(phasors[k])
    return None


def _beat(beat: tuple[float, complex] | None, steps: tuple) -> Flicker | None:
    """Global shutter: the flicker is the frames' beat (:func:`_beat_fit`)."""
    if beat is None:
        return None
    return Flicker(beat[0], abs(beat[1]), False, np.nan, np.nan, np.nan, np.nan, steps)


def _moving_bands(ratios: NDArray[np.float64], t: NDArray[np.float64], height: int,
                  steps: tuple) -> Flicker | None:
    """Bands that move between frames: their period, and f from their phase's advance."""
    scale = height / ratios.shape[1]
    sample = ratios[:: max(1, len(ratios) // BAND_SAMPLE)]
    fits = np.array([_band_fit(r)[:2] for r in sample])
    period0 = float(np.median(fits[:, 0]))
    rel_spread = float(np.median(np.abs(fits[:, 0] / period0 - 1)))
    if not (np.median(fits[:, 1]) > MIN_DEPTH and rel_spread < 0.02):
        return None
    period = _refine_period(ratios, period0)
    ph = _phasors(ratios, period)
    f, coherence = _best_frequency(ph, t)
    advance = (f * float(np.median(np.diff(t)))) % 1.0
    # Bands that (nearly) stand still are removed with the scene by the running mean; what
    # is left is biased: :func:`still_bands` measures those.
    if coherence <= 0.7 or min(advance, 1.0 - advance) <= STILL_BANDS:
        return None
    # Its sigma from the scatter of four independent quarters of the video.
    quarters = np.array([_refine_period(q, period)
                         for q in np.array_split(ratios, 4) if len(q)])
    s_p = float(np.std(quarters, ddof=1)) / np.sqrt(len(quarters))
    p_rows = period * scale
    readout = height / (f * p_rows)
    # The scene's own row structure leaks into the fit: a floor on the relative sigma
    # (0.15-0.17 % errors measured on simulated phone and 320x240 footage).
    rel = float(np.hypot(s_p / period, PERIOD_REL_FLOOR))
    return Flicker(f, float(np.median(np.abs(ph))), True, p_rows, rel * p_rows,
                   readout, readout * rel, steps)


def _local_beat(x: NDArray[np.float64], t: NDArray[np.float64], f: float) -> NDArray:
    """The beat ``1 + a_k cos(2 pi f t_k) + b_k sin(2 pi f t_k)`` fitted by least squares (with
    a constant) over the ``BEAT_WINDOW`` frames about each frame, to ``x``, the level over its
    running median (:func:`_over_trend`): clipping flattens the beat where the picture is
    bright, so its depth changes with the exposure."""
    basis = np.column_stack([np.cos(2 * np.pi * f * t), np.sin(2 * np.pi * f * t),
                             np.ones(len(t))])
    half = BEAT_WINDOW // 2
    gram = _window_sum(basis[:, :, None] * basis[:, None, :], half) + 1e-9 * np.eye(3)
    coef = np.linalg.solve(gram, _window_sum(basis * x[:, None], half)[..., None])[..., 0]
    # x = (L / trend)(1 + a cos + b sin) - 1: the constant is L / trend - 1.
    return 1.0 + (coef[:, 0] * basis[:, 0] + coef[:, 1] * basis[:, 1]) / (1.0 + coef[:, 2])


def _beat_and_steps(level: NDArray[np.float64], t: NDArray[np.float64]):
    """The frames' beat (:func:`_beat_fit`) and the exposure steps, found with the beat
    divided out (:func:`_local_beat`): a global shutter's beat under mains light swamps the
    frame-to-frame scatter that steps are told from."""
    x = _over_trend(level)
    beat = _beat_fit(x, t)
    if beat is None:
        return None, exposure_steps(level)
    return beat, exposure_steps(level / _local_beat(x, t, beat[0]))


def measure_flicker(profiles: NDArray, t_s: NDArray, height: int,
                    unclipped: NDArray | None = None) -> Flicker:
    """Flicker (bands that move, bands that stand still, or a beat) and exposure steps from
    the row profiles ``(N, H)``.

    ``t_s`` ``(N,)`` are the frames' timestamps; ``height`` the image height H (the profiles
    may be of a subsampled image: their rows are scaled to H); ``unclipped`` ``(N, H)`` the
    profiles over the pixels clear of clipping (:class:`RowProfiles`), which still bands are
    measured from (default ``profiles``).
    """
    prof = np.asarray(profiles, dtype=np.float64)
    t = np.asarray(t_s, dtype=np.float64)
    level = prof.mean(axis=1)
    if len(prof) < 2 * WINDOW:
        steps = exposure_steps(level)
        return Flicker(None, 0.0, False, np.nan, np.nan, np.nan, np.nan, steps, measured=False)
    beat, steps = _beat_and_steps(level, t)
    found = (_moving_bands(normalised_ratios(prof), t, height, steps)
             or still_bands(prof if unclipped is None else np.asarray(unclipped, np.float64),
                            t, height, steps)
             or _beat(beat, steps))
    return found or Flicker(None, 0.0, False, np.nan, np.nan, np.nan, np.nan, steps)
