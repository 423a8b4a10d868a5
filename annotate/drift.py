"""The camera must not move: the tags re-measured on keyframes, by phase correlation.

The first keyframe's tags are the reference; on each later keyframe (every
``--keyframe-every-s`` seconds) patches around up to 12 of them are located again, and a
median shift above ``--max-drift-px`` is an error (:class:`annotate.errors.CameraMovedError`),
not a silently wrong annotation.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from annotate.errors import CameraMovedError


class DriftMonitor:
    """Re-measure the tags every few seconds and fail when the camera moved.

    The tags found on the first keyframe are the reference. On each later keyframe a patch
    around each of up to ``max_tags`` tags (spread over the image) is located again by phase
    correlation against the reference frame (sub-pixel, ~0.05 px on rendered footage); the
    keyframe's drift is the median of the tags' shifts, so a tag covered by the ball or the
    thrower does not count. Millimetres follow from the tags' size in the image.

    Parameters
    ----------
    ref_y : ndarray (H, W) uint8
        The reference keyframe's luma.
    corners_px : ndarray (N, 4, 2)
        Its tag corners.
    max_drift_px : float
    mm_per_px : float
    """

    def __init__(self, t_s: float, ref_y: NDArray[np.uint8], corners_px: NDArray[np.float64],
                 max_drift_px: float, mm_per_px: float, max_tags: int = 12,
                 source: str = "video") -> None:
        self.max_drift_px = max_drift_px
        self.mm_per_px = mm_per_px
        self.source = source
        h, w = ref_y.shape
        boxes = []
        for c in np.asarray(corners_px, dtype=np.float64):
            lo, hi = c.min(axis=0), c.max(axis=0)
            side = int(2 ** np.ceil(np.log2(max(hi - lo).max() * 1.5 + 8)))
            cx, cy = (lo + hi) / 2
            x0, y0 = int(round(cx)) - side // 2, int(round(cy)) - side // 2
            if x0 >= 0 and y0 >= 0 and x0 + side <= w and y0 + side <= h:
                boxes.append((x0, y0, side))
        if len(boxes) > max_tags:
            # spread: take tags evenly along the order of their position
            order = np.lexsort(([b[0] for b in boxes], [b[1] for b in boxes]))
            boxes = [boxes[i] for i in order[np.linspace(0, len(boxes) - 1, max_tags).astype(int)]]
        self.boxes = boxes
        self.ref = [ref_y[y0:y0 + s, x0:x0 + s].astype(np.float32) for x0, y0, s in boxes]
        self.windows = {s: cv2.createHanningWindow((s, s), cv2.CV_32F) for _, _, s in boxes}
        self.per_keyframe = [{"t_s": t_s, "tags": len(boxes), "drift_px": 0.0}]

    def measure(self, t_s: float, y: NDArray[np.uint8]) -> float:
        """Drift of keyframe ``y`` against the reference, px; raises CameraMovedError."""
        shifts = []
        for (x0, y0, s), ref in zip(self.boxes, self.ref, strict=True):
            cur = y[y0:y0 + s, x0:x0 + s].astype(np.float32)
            (dx, dy), response = cv2.phaseCorrelate(ref, cur, self.windows[s])
            if response > 0.2:
                shifts.append(float(np.hypot(dx, dy)))
        drift = float(np.median(shifts)) if len(shifts) >= max(1, len(self.boxes) // 3) \
            else float("inf")
        self.per_keyframe.append({"t_s": t_s, "tags": len(shifts), "drift_px": drift})
        if drift > self.max_drift_px:
            what = (f"tags shifted by {drift:.1f} px ({drift * self.mm_per_px:.1f} mm)"
                    if np.isfinite(drift) else "the tags are no longer where they were")
            raise CameraMovedError(
                f"the camera moved: {what} at t = {t_s:.2f} s (tolerance "
                f"{self.max_drift_px:g} px); annotate each static segment separately",
                self.source,
            )
        return drift

    def summary(self) -> dict:
        d = [k["drift_px"] for k in self.per_keyframe]
        mx = float(max(d)) if d else 0.0
        return {"keyframes": len(self.per_keyframe), "max_px": mx,
                "max_mm": mx * self.mm_per_px, "per_keyframe": self.per_keyframe}
