"""Colour on the decoded frame's terms: BT.601 limited-range Y, Cb, Cr (what H.264 stores)
against 8-bit RGB, and where the ball's colour reaches the sensor's top."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from hitme.video import Frame


def cbcr_from_rgb(r: float, g: float, b: float) -> tuple[float, float]:
    """BT.601 limited-range chroma (Cb, Cr) of an 8-bit RGB colour (what H.264 stores).

    Examples
    --------
    >>> [round(c) for c in cbcr_from_rgb(230, 200, 40)]
    [53, 153]
    >>> [round(c) for c in cbcr_from_rgb(128, 128, 128)]
    [128, 128]
    """
    y = 0.299 * r + 0.587 * g + 0.114 * b
    return 128.0 + 0.564 * (b - y) * 224 / 255, 128.0 + 0.713 * (r - y) * 224 / 255


def bgr_from_ycbcr(y: NDArray, cb: NDArray, cr: NDArray) -> NDArray[np.uint8]:
    """8-bit BGR of BT.601 limited-range Y, Cb, Cr arrays of one shape (the inverse of
    :func:`cbcr_from_rgb`'s colour model, for showing decoded frames).

    Examples
    --------
    >>> bgr_from_ycbcr(np.array([126.0]), np.array([128.0]), np.array([128.0])).tolist()
    [[128, 128, 128]]
    """
    yy = (np.asarray(y, np.float32) - 16.0) * 1.164
    u = np.asarray(cb, np.float32) - 128.0
    v = np.asarray(cr, np.float32) - 128.0
    bgr = np.stack([yy + 2.017 * u, yy - 0.392 * u - 0.813 * v, yy + 1.596 * v], axis=-1)
    return np.clip(bgr + 0.5, 0, 255).astype(np.uint8)


YELLOW_CBCR = cbcr_from_rgb(230, 200, 40)
"""Chroma of a saturated yellow ball (sRGB 230, 200, 40)."""


SATURATED_LEVEL = 250
"""An 8-bit RGB channel at or above this is at the sensor's top (clipped, or about to be):
:func:`saturated_fraction`."""


def saturated_fraction(frame: Frame, window, wgt: NDArray) -> float:
    """The share of the soft mask ``wgt`` (weights of the chroma ``window``'s samples) whose
    BT.601 colour has a channel at ``SATURATED_LEVEL`` or more (the luma averaged over each
    chroma sample's 2 x 2 block; :func:`bgr_from_ycbcr`); NaN for an empty mask.

    A clipped channel flattens the ball's shading where it is brightest. On the simulated
    footage an auto-exposure step of +1/3 stop clips about two thirds of the yellow ball, and
    a throw's centre is pulled toward the lit side by about 0.85 px per unit of this share
    (``benchmarks/detection_truth.py``; ``FitConfig.saturation_bias_px``). It is allowed for,
    not undone: leaving the clipped samples out of the model fit (a scratch run) halved the
    pull but raised the per-frame scatter by half. Full-range (JPEG-range) footage read as
    limited-range comes out brighter here, so its share errs high: a larger allowance, never
    a smaller one.
    """
    xa, ya, xb, yb = window
    if xb <= xa or yb <= ya:
        return float("nan")
    y2 = cv2.resize(frame.y[2 * ya:2 * yb, 2 * xa:2 * xb], (xb - xa, yb - ya),
                    interpolation=cv2.INTER_AREA)
    bgr = bgr_from_ycbcr(y2, frame.cb[ya:yb, xa:xb], frame.cr[ya:yb, xa:xb])
    top = (bgr >= SATURATED_LEVEL).any(axis=-1)
    total = float(wgt.sum())
    return float((wgt * top).sum()) / total if total > 0 else float("nan")


__all__ = ["SATURATED_LEVEL", "YELLOW_CBCR", "bgr_from_ycbcr", "cbcr_from_rgb",
           "saturated_fraction"]
