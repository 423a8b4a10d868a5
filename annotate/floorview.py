"""Rectified views of the floor around a bounce, for a person to review it.

A bounce's floor point is under the ball's centre, and at contact that centre is D/2 above
the floor; so the view a person reviews a bounce in is the image resampled onto the
horizontal plane ``z = D/2`` (through the full camera model, lens distortion included): there
the ball at contact appears centred on its floor point, whatever the camera's tilt, and a
click on the ball's centre reads the floor point in metres directly. The printed grid lines
(at ``z = 0``) are drawn where the camera sees them, i.e. shifted by the parallax of that
height, exactly as they appear around the ball in the frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from annotate.ball import CHROMA_SITING_PX
from annotate.colour import bgr_from_ycbcr
from hitme.camera import CameraModel


@dataclass(frozen=True)
class FloorView:
    """A square window of the plane ``z = z_m``: centre (m), half side (m), resolution (m/px).

    The view's array has rows of increasing y (draw it with ``origin="lower"`` and
    :attr:`extent` so that axes read grid metres).

    Examples
    --------
    >>> v = FloorView(1.0, 2.0, half_m=0.1, m_per_px=0.01, z_m=0.085)
    >>> v.size_px, v.extent
    (20, (0.9, 1.1, 1.9, 2.1))
    """

    x_m: float
    y_m: float
    half_m: float = 0.3
    m_per_px: float = 0.002
    z_m: float = 0.085

    @property
    def size_px(self) -> int:
        return int(round(2 * self.half_m / self.m_per_px))

    @property
    def extent(self) -> tuple[float, float, float, float]:
        h = self.size_px * self.m_per_px / 2
        return (self.x_m - h, self.x_m + h, self.y_m - h, self.y_m + h)

    def points_m(self) -> NDArray[np.float64]:
        """Plane points ``(n, n, 3)`` at the centres of the view's pixels."""
        n = self.size_px
        x0, _, y0, _ = self.extent
        c = (np.arange(n) + 0.5) * self.m_per_px
        xx, yy = np.meshgrid(x0 + c, y0 + c)
        return np.dstack([xx, yy, np.full_like(xx, self.z_m)])

    def maps(self, camera: CameraModel) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """cv2.remap maps: the image pixel (u, v) each view pixel sees."""
        n = self.size_px
        px = camera.project(self.points_m().reshape(-1, 3)).reshape(n, n, 2)
        return px[..., 0].astype(np.float32), px[..., 1].astype(np.float32)


def view_bgr(y: NDArray[np.uint8], cb: NDArray[np.uint8], cr: NDArray[np.uint8],
             maps: tuple[NDArray[np.float32], NDArray[np.float32]]) -> NDArray[np.uint8]:
    """Resample a YUV 4:2:0 frame into a view (``maps`` from :meth:`FloorView.maps`), as BGR.

    Only the view's pixels are converted: the luma is sampled at the mapped pixels, the
    half-resolution chroma at the same points in chroma coordinates (sample (i, j) centred on
    luma ``2 (i, j) + CHROMA_SITING_PX``, as :mod:`annotate.ball` has it). View pixels outside
    the frame are black.
    """
    mu, mv = maps
    yy = cv2.remap(y, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    cu, cv_ = (mu - CHROMA_SITING_PX[0]) / 2.0, (mv - CHROMA_SITING_PX[1]) / 2.0
    cbv = cv2.remap(cb, cu, cv_, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    crv = cv2.remap(cr, cu, cv_, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    out = bgr_from_ycbcr(yy, cbv, crv)
    h, w = y.shape
    out[(mu < -0.5) | (mu > w - 0.5) | (mv < -0.5) | (mv > h - 0.5)] = 0
    return out


def grid_lines_in_view(camera: CameraModel, view: FloorView, size_m: float, cells: int,
                       samples: int = 50) -> list[NDArray[np.float64]]:
    """The printed grid lines (z = 0) that cross ``view``, where they appear on its plane.

    Each line is an ``(samples, 2)`` polyline in plane metres: floor points projected into
    the image and back onto the view's plane, so a tilted camera's parallax is drawn as seen.
    """
    x0, x1, y0, y1 = view.extent
    step = size_m / cells
    out = []
    pad = 0.5 * (x1 - x0)
    lo_x, hi_x = max(x0 - pad, 0.0), min(x1 + pad, size_m)
    lo_y, hi_y = max(y0 - pad, 0.0), min(y1 + pad, size_m)
    for k in range(cells + 1):
        c = k * step
        if lo_x <= c <= hi_x and lo_y < hi_y:
            s = np.linspace(lo_y, hi_y, samples)
            out.append(np.column_stack([np.full(samples, c), s, np.zeros(samples)]))
        if lo_y <= c <= hi_y and lo_x < hi_x:
            s = np.linspace(lo_x, hi_x, samples)
            out.append(np.column_stack([s, np.full(samples, c), np.zeros(samples)]))
    return [camera.pixels_to_plane(camera.project(p), view.z_m)[:, :2] for p in out]
