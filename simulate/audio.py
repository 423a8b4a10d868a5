"""Impact sound: one transient per bounce, as a camera's microphone hears it.

The sound of bounce ``b`` reaches a camera ``|x_b - c| / c_sound`` after the contact and is
recorded on the camera's clock (``+ clock_offset_s``); the track starts at the camera clock's
zero. Each transient is a sum of damped sinusoids (a hollow ball's low thump and two
overtones) evaluated analytically from its exact onset (so the onset is sub-sample exact),
with an amplitude proportional to the impact's vertical speed, over a faint noise floor.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from simulate.config import AudioConfig
from simulate.physics import Bounce

# (frequency Hz, decay time s, relative amplitude)
MODES = ((160.0, 0.030, 1.0), (430.0, 0.015, 0.5), (1250.0, 0.006, 0.3))
REFERENCE_SPEED_MPS = 6.0


def onset_times(bounces: tuple[Bounce, ...], mic_g: NDArray, cfg: AudioConfig,
                clock_offset_s: float) -> NDArray[np.float64]:
    """Arrival time of each bounce's sound on the camera clock, seconds."""
    dist = np.array([np.linalg.norm(b.contact_m - mic_g) for b in bounces])
    t = np.array([b.t_s for b in bounces])
    return t + dist / cfg.speed_of_sound_mps + clock_offset_s


def impact_track(bounces: tuple[Bounce, ...], mic_g: NDArray, cfg: AudioConfig,
                 clock_offset_s: float, duration_s: float,
                 rng: np.random.Generator) -> NDArray[np.float32]:
    """The mono track ``(N,)`` in [-1, 1] at ``cfg.sample_rate_hz``.

    Examples
    --------
    >>> track = impact_track((), np.zeros(3), AudioConfig(noise=0.0), 0.0, 0.01,
    ...                      np.random.default_rng(0))
    >>> track.shape, float(abs(track).max())
    ((480,), 0.0)
    """
    sr = cfg.sample_rate_hz
    n = int(np.ceil(duration_s * sr))
    t = np.arange(n) / sr
    track = cfg.noise * rng.standard_normal(n)
    onsets = onset_times(bounces, mic_g, cfg, clock_offset_s) if bounces else np.zeros(0)
    norm = sum(a for _, _, a in MODES)
    for b, t0 in zip(bounces, onsets, strict=True):
        amp = cfg.volume * min(1.0, abs(b.velocity_in_mps[2]) / REFERENCE_SPEED_MPS) / norm
        i0 = int(np.ceil(t0 * sr))
        i1 = min(n, i0 + int(0.25 * sr))
        if i0 >= n or i1 <= 0:
            continue
        i0 = max(i0, 0)
        tau = t[i0:i1] - t0
        wave = sum(a * np.exp(-tau / d) * np.sin(2 * np.pi * f * tau) for f, d, a in MODES)
        track[i0:i1] += amp * wave
    return np.clip(track, -1.0, 1.0).astype(np.float32)
