"""The sizes of the detection-bias allowances that depend on the throw
(:func:`annotate.fit.bias_patterns` takes them), one function each."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from annotate.fitconfig import FitConfig
from annotate.throws import Track

UNKNOWN_SATURATED = 0.35
"""A throw's saturated share where its detections do not carry one (``Track.saturated``
None or NaN: :func:`lit_allowance`): about twice the presets' mean (0.13-0.18, their
auto-exposure steps; hd 0.06), so that a track of unknown provenance is not taken for an
unclipped one."""


def lit_pull(cfg: FitConfig, cos: float | NDArray, share: float | NDArray) -> float | NDArray:
    """The expected pull along the lit side, px: ``L - g cos + k f`` (:func:`lit_allowance`;
    ``cos`` of the angle from the lit direction to the throw's image motion, ``share`` its
    saturated share; arrays broadcast)."""
    return cfg.lit_bias_px - cfg.trail_bias_px * cos + cfg.saturation_bias_px * share


def lit_allowance(track: Track, cfg: FitConfig) -> float:
    r"""The allowance (px) for a throw's constant detection bias along the ball's lit side.

    Three pulls add along it, each measured per throw against the exact image of the ball
    (``benchmarks/detection_truth.py``, ``lit_model``): the shaded ball's own pull toward
    its lit side, ``lit_bias_px`` (L); the codec's trailing, ``trail_bias_px`` (g: a P-frame
    keeps a little of the ball where it was, so the detection lags behind it along its
    image motion, by the same amount across the lit side too); and the clipped lit side of
    a saturated ball, ``saturation_bias_px`` (k) per unit of the throw's mean saturated
    share f (``BallObservation.saturated``). With :math:`\cos\theta` between the lit
    direction and the throw's image motion (first frame to last), the expected pull is

    .. math:: b = L - g \cos\theta + k f

    and what the three leave, from throw to throw and scene to scene, is ``lit_scatter_px``
    (s), or ``steady_lit_scatter_px`` for footage under steady light at a fixed exposure
    (``steady_light``: no flicker and no exposure step found, :mod:`annotate.flicker`). The
    allowance is :math:`\sqrt{b^2 + s^2}`: the rms of the throw's bias, uncorrected (a GUM
    type B term that keeps the mean pull within it rather than subtracting a pull measured
    on simulated footage). A ball lit on its leading side has its pulls cancel (b 0.11 px on
    the hd footage, cos +0.68 and a share of 0.06; 0.06 px were it lit straight ahead); lit
    on its trailing side they add (0.33 px under the turned light, cos -0.94). A throw
    without a motion direction (:meth:`Track.motion_direction`) or a lit direction takes
    cos 0."""
    lit, move = track.lit_direction(), track.motion_direction()
    cos = float(lit @ move) if lit is not None and move is not None else 0.0
    share = track.saturated_share()
    b = lit_pull(cfg, cos, UNKNOWN_SATURATED if share is None else share)
    scatter = cfg.steady_lit_scatter_px if cfg.steady_light else cfg.lit_scatter_px
    return float(np.hypot(b, scatter))
