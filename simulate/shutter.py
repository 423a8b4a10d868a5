r"""When each row of a frame sees the scene, and how much light it gets: rolling shutter,
mains flicker, auto-exposure steps.

Row times (the convention of ``docs/formats.md``, :func:`hitme.camera.row_time_s`).
A frame's timestamp is the centre of row 0's exposure; row v (pixel-centre rows, 0 at the
top) is exposed over

.. math:: [t_v - T/2,\ t_v + T/2], \qquad t_v = t + R\,v / H,

with R the readout (``readout_s``; 0: global shutter), H the image height and T the exposure.

Flicker. A lamp on the mains modulates its light at twice the mains frequency f (100 Hz on a
50 Hz grid, 120 Hz on a 60 Hz one). With depth m (IEEE 1789's modulation
:math:`(L_{max} - L_{min}) / (L_{max} + L_{min})`) and phase φ the light is
:math:`L(t) = 1 + m \cos(2\pi f t + \varphi)`, and a row integrating it over its exposure
receives the mean

.. math:: \bar L_v = 1 + m\,\mathrm{sinc}(f T)\,\cos(2\pi f t_v + \varphi),
    \qquad \mathrm{sinc}(x) = \frac{\sin \pi x}{\pi x},   \tag{F1}

so an exposure of a whole number of periods (T = k / f) cancels it, an instantaneous one sees
all of it. Through a rolling shutter (F1) is a cosine down the image: bands of
:math:`H / (f R)` rows (F2), which move by :math:`H (f / \mathrm{fps} \bmod 1) / (f R)` rows per
frame; with a global shutter the whole frame brightens and darkens from frame to frame (a
beat at :math:`|f - k\,\mathrm{fps}|`). The light multiplies the whole scene (floor and ball
alike); the ball's blur instants are weighted equally (the light's variation within one
exposure is not correlated with the ball's position: at 10 % depth and a 4 ms exposure the
weighted centroid moves by < 0.01 px).

Auto exposure. ``ae_steps`` times, at random frames, the camera changes its brightness by
:math:`2^{\pm s}` (``ae_step_stops``), alternately through the analogue gain and the exposure
time (which also changes the blur and the flicker's sinc), kept within one stop of the start.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hitme.camera import row_time_s
from simulate.config import CameraConfig

MIN_EXPOSURE_S = 2.5e-4


@dataclass(frozen=True)
class Light:
    """The lamps' modulation: ``L(t) = 1 + depth cos(2 pi f t + phase)`` (truth clock)."""

    flicker_hz: float = 0.0
    depth: float = 0.0
    phase_rad: float = 0.0

    @property
    def steady(self) -> bool:
        return self.flicker_hz <= 0 or self.depth <= 0

    def mean_over(self, t_centre_s: NDArray, exposure_s: float) -> NDArray[np.float64]:
        """Mean light over exposures of length ``exposure_s`` centred on ``t_centre_s`` (F1).

        Examples
        --------
        >>> light = Light(100.0, 0.1, 0.0)
        >>> round(float(light.mean_over(np.array([0.0]), 0.0)[0]), 12)    # all of it
        1.1
        >>> round(float(light.mean_over(np.array([0.0]), 0.02)[0]), 12)   # 2 periods: none
        1.0
        """
        t = np.asarray(t_centre_s, dtype=np.float64)
        if self.steady:
            return np.ones_like(t)
        f = self.flicker_hz
        return 1.0 + self.depth * np.sinc(f * exposure_s) * np.cos(2 * np.pi * f * t
                                                                     + self.phase_rad)


def light_of(cam: CameraConfig, rng: np.random.Generator) -> Light:
    """The camera's light; the phase is drawn from ``rng`` (recorded in ``scene.json``)."""
    if cam.flicker_hz <= 0 or cam.flicker_depth <= 0:
        return Light()
    return Light(cam.flicker_hz, cam.flicker_depth, float(rng.uniform(0.0, 2 * np.pi)))


def row_light(light: Light, t_frame_s: float, exposure_s: float, readout_s: float,
              height: int) -> NDArray[np.float32]:
    """Each row's mean light ``(H,)`` for the frame at ``t_frame_s`` (truth clock), (F1)."""
    rows = np.arange(height, dtype=np.float64)
    return light.mean_over(row_time_s(t_frame_s, rows, readout_s, height),
                           exposure_s).astype(np.float32)


def band_period_rows(flicker_hz: float, readout_s: float, height: int) -> float:
    """Rows per flicker band through a rolling shutter, ``H / (f R)`` (F2).

    Examples
    --------
    >>> band_period_rows(100.0, 0.03, 1080)
    360.0
    """
    return float(height) / (flicker_hz * readout_s)


@dataclass(frozen=True)
class ExposurePlan:
    """Each frame's exposure time and analogue gain (auto exposure), ``(N,)`` each.

    ``brightness`` is the frame's light sensitivity relative to the configured exposure
    (gain x exposure / configured exposure); ``steps`` the frames at which it changed.
    """

    exposure_s: NDArray[np.float64]
    gain: NDArray[np.float64]
    brightness: NDArray[np.float64]
    steps: tuple[int, ...]


def exposure_plan(cam: CameraConfig, n_frames: int, rng: np.random.Generator) -> ExposurePlan:
    """The auto-exposure steps of one camera over ``n_frames`` frames (module docstring).

    Examples
    --------
    >>> plan = exposure_plan(CameraConfig(), 5, np.random.default_rng(0))
    >>> plan.gain.tolist(), plan.steps
    ([1.0, 1.0, 1.0, 1.0, 1.0], ())
    """
    exposure = np.full(n_frames, cam.exposure_s)
    gain = np.ones(n_frames)
    steps: list[int] = []
    if cam.ae_steps > 0 and n_frames > 2:
        at = np.sort(rng.choice(np.arange(1, n_frames), size=min(cam.ae_steps, n_frames - 1),
                                replace=False))
        stops_g, stops_e = 0.0, 0.0
        for k, frame in enumerate(at):
            use_exposure = k % 2 == 1 and cam.exposure_s > 0
            level = stops_g + stops_e
            sign = -np.sign(level) if abs(level) >= 1 - 1e-9 else rng.choice([-1.0, 1.0])
            delta = sign * cam.ae_step_stops
            if use_exposure and MIN_EXPOSURE_S <= cam.exposure_s * 2 ** (stops_e + delta) \
                    <= 1.0 / cam.fps:
                stops_e += delta
            else:
                stops_g += delta
            exposure[frame:] = cam.exposure_s * 2**stops_e
            gain[frame:] = 2**stops_g
            steps.append(int(frame))
    rel = exposure / cam.exposure_s if cam.exposure_s > 0 else np.ones(n_frames)
    return ExposurePlan(exposure, gain, gain * rel, tuple(steps))


def frame_light_gain(light: Light, plan: ExposurePlan, k: int, t_frame_s: float,
                     readout_s: float, height: int) -> NDArray[np.float32] | None:
    """The multiplier ``(H,)`` of frame k's rows (flicker x auto exposure); None when 1."""
    if light.steady and plan.brightness[k] == 1.0:
        return None
    rows = row_light(light, t_frame_s, float(plan.exposure_s[k]), readout_s, height)
    return rows * np.float32(plan.brightness[k])
