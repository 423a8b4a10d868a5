r"""A static camera's keyframes pooled: every keyframe's tag corners, one mean view.

Without a camera file the camera is calibrated from the tags (:mod:`annotate.rectification`).
The overhead camera does not move (:mod:`annotate.drift`), so the keyframes (one every
``--keyframe-every-s``) are repeated views of the same grid from the same pose: each
keyframe's corners are independent noisy observations of the *same* image points. Their
mean is the sufficient statistic of that model (a least-squares fit of the stacked
observations with one pose is the fit of the means, weighted by their counts), and it is
what is calibrated: one view with the detection noise of a keyframe divided by
:math:`\sqrt n`.

What pooling cannot do: repeated views from one pose add no geometric diversity, so the
near-degeneracy of the focal length of a near-overhead view stays (only the noise it is
measured against shrinks), and the part of each corner's error that is the same on every
keyframe (the rendering or printing of that tag, the lens beyond the model) is not averaged
at all. The calibration therefore takes its noise from the residuals of the *pooled*
corners, never from the per-keyframe noise divided by :math:`\sqrt n`.

Each later keyframe's corners are the first keyframe's tags refined on it
(:func:`hitme.tag_refinement.refine_corners`, the same edge-line fit the tag detector ends
with; a tag it cannot refine, covered by the ball or the thrower, is missing there). A
keyframe is pooled only if its tags lie where the first keyframe's do: a :math:`\chi^2` test
of the tags' mean displacements against the noise measured inside the tags (a camera that
moved, even below the drift monitor's tolerance, is not averaged across its move). A grid
tag the first keyframe did not find at all (the thrower standing on it) is looked for on the
later keyframes (:func:`missed_tags`, a full detection of only the missing ids, run only
when the first keyframe missed one) and added with its corners averaged over the pooled keyframes that
found it (:func:`add_missed_tags`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from annotate.corners import FRAME_QUAD_DECIMATE
from hitme.tag_refinement import refine_corners
from hitme.tags import TagDetections, detect_tags

MAX_KEYFRAMES = 8
"""Keyframes pooled at most (the first included): the random part of the corner noise is
then below 0.36 of a keyframe's, far below the part they share."""

MOVED_P_VALUE = 1e-3
"""A keyframe whose tags moved together (the F-test of an affine displacement field) with a
smaller p-value, by more than :data:`MOVED_MIN_PX`, is not pooled (the camera moved)."""

MOVED_MIN_PX = 0.02
"""A coherent displacement smaller than this (rms over the tags) is not a move worth
refusing: pooled, it shifts the mean corners by less than half their detection noise."""

GROSS_PX = 1.0
"""A tag of a keyframe more than this off the first keyframe's (the ball or the thrower over
it, a failed refinement) is left out of that keyframe."""


def keyframe_corners(y: NDArray[np.uint8], ref_corners_px: NDArray[np.float64],
                     family: str) -> NDArray[np.float64]:
    """The first keyframe's tags refined on keyframe ``y``: ``(N, 4, 2)`` px, NaN for a tag
    the refinement could not fit (it returns such a tag unchanged)."""
    ref = np.asarray(ref_corners_px, dtype=np.float64)
    out = refine_corners(y, ref, family)
    same = np.all(out == ref, axis=(1, 2))
    out[same] = np.nan
    return out


@dataclass(frozen=True)
class PooledCorners:
    """The keyframes' corners pooled (:func:`pool_corners`).

    Attributes
    ----------
    corners_px : ndarray (N, 4, 2)
        Each tag's corners averaged over the keyframes that saw it.
    counts : ndarray (N,)
        Keyframes averaged per tag.
    pooled_t_s : tuple of float
        The keyframes pooled (the first always).
    not_pooled : tuple of dict
        The keyframes left out: ``t_s``, ``shift_px`` (the rms of the tags' coherent
        displacement; NaN when fewer than 8 tags were refined), ``p_value``.
    keyframe_noise_px : float
        The corner detection noise of one keyframe, px per coordinate, from the keyframes'
        differences (the part pooling averages; NaN with one keyframe).
    """

    corners_px: NDArray[np.float64]
    counts: NDArray[np.int64]
    pooled_t_s: tuple[float, ...]
    not_pooled: tuple[dict, ...]
    keyframe_noise_px: float

    def summary(self) -> dict:
        """The ``rectification.keyframes`` summary (docs/formats.md)."""
        n = float(np.mean(self.counts)) if len(self.counts) else 1.0
        return {
            "pooled": len(self.pooled_t_s),
            "pooled_t_s": list(self.pooled_t_s),
            "not_pooled": list(self.not_pooled),
            "keyframe_noise_px": self.keyframe_noise_px,
            "pooled_random_noise_px": float(self.keyframe_noise_px / np.sqrt(n)),
        }


def _affine_move(xy: NDArray[np.float64], d: NDArray[np.float64]) -> tuple[float, float]:
    """``(p-value, rms px)`` of the affine displacement field fitted to the tags' mean
    displacements ``d`` (T, 2) at their image positions ``xy`` (T, 2): the F-test of what
    the field's 6 parameters explain against what they leave."""
    from scipy.stats import f as f_dist

    scale = max(float(np.ptp(xy)), 1.0)
    a = np.column_stack([np.ones(len(xy)), (xy - xy.mean(axis=0)) / scale])
    coef, *_ = np.linalg.lstsq(a, d, rcond=None)
    fitted = a @ coef
    dof = 2 * (len(xy) - 3)
    left = float(np.sum((d - fitted) ** 2)) / dof
    explained = float(np.sum(fitted**2)) / 6.0
    p = float(f_dist.sf(explained / max(left, 1e-30), 6, dof))
    return p, float(np.sqrt(np.mean(np.sum(fitted**2, axis=1))))


def _compare(ref: NDArray[np.float64], c: NDArray[np.float64]):
    """One keyframe ``c`` against the first ``ref`` (both (N, 4, 2)): ``(tags kept, corner
    noise of the difference per coordinate, p-value of a move, its rms px)``.

    A camera that moved displaces every tag alike, smoothly over the image; the detection
    noise does not: the tags' mean displacements are tested for an affine field
    (:func:`_affine_move`). The noise is the rms of each tag's four corner differences less
    their mean (scaled by 4/3 for the mean removed; not a median: the differences are a
    mixture of nearly identical corners, where the video coder copied the static floor, and
    independent ones).
    """
    diff = c - ref
    ok = np.all(np.isfinite(diff), axis=(1, 2))
    if ok.sum() >= 8:
        centre = np.median(diff[ok], axis=(0, 1))
        ok[ok] = np.max(np.abs(diff[ok] - centre), axis=(1, 2)) <= GROSS_PX
    if ok.sum() < 8:
        return ok, float("nan"), 0.0, float("nan")
    d = diff[ok].mean(axis=1)
    sigma = float(np.sqrt(np.mean((diff[ok] - d[:, None]) ** 2) * 4.0 / 3.0))
    return ok, sigma, *_affine_move(ref[ok].mean(axis=1), d)


def pool_corners(ref_corners_px: NDArray[np.float64], t0_s: float,
                 later: Sequence[tuple[float, NDArray[np.float64]]],
                 max_keyframes: int = MAX_KEYFRAMES) -> PooledCorners:
    """Pool the first keyframe's corners with the later keyframes' (module docstring).

    Parameters
    ----------
    ref_corners_px : ndarray (N, 4, 2)
        The first keyframe's tag corners.
    t0_s : float
        Its time.
    later : sequence of (t_s, ndarray (N, 4, 2))
        Later keyframes' corners of the same tags (NaN where missing, :func:`keyframe_corners`).
    max_keyframes : int
        Pool at most this many (the first included), the earliest.
    """
    ref = np.asarray(ref_corners_px, dtype=np.float64)
    total = ref.copy()
    counts = np.ones(len(ref), dtype=np.int64)
    pooled, left, noise = [float(t0_s)], [], []
    for t_s, c in later:
        if len(pooled) >= max_keyframes:
            break
        c = np.asarray(c, dtype=np.float64)
        ok, sigma, p, shift = _compare(ref, c)
        if not np.isfinite(shift) or (p < MOVED_P_VALUE and shift > MOVED_MIN_PX):
            left.append({"t_s": float(t_s), "shift_px": shift,  # NaN: null in --json
                         "p_value": p})
            continue
        total[ok] += c[ok]
        counts[ok] += 1
        pooled.append(float(t_s))
        noise.append(sigma / np.sqrt(2.0))  # the difference of two keyframes' noise
    return PooledCorners(total / counts[:, None, None], counts, tuple(pooled), tuple(left),
                         float(np.median(noise)) if noise else float("nan"))


def missed_tags(y: NDArray[np.uint8], first_ids: NDArray[np.int64], grid_ids: NDArray[np.int64],
                family: str, backend: str = "apriltag") -> TagDetections:
    """The grid's tags the first keyframe did not find, detected on keyframe ``y`` (empty
    when it found them all: no detection is run then).

    A tag hidden on the first keyframe (the thrower standing on it, the ball over it) is
    still one the calibration can use once it is seen (:func:`add_missed_tags`).
    """
    missing = np.setdiff1d(np.asarray(grid_ids), np.asarray(first_ids))
    if len(missing) == 0:
        return TagDetections.empty()
    return detect_tags(y, family, expected_ids=missing, backend=backend,
                       quad_decimate=FRAME_QUAD_DECIMATE)


def add_missed_tags(first: TagDetections, corners_px: NDArray[np.float64],
                    later: Sequence[TagDetections]) -> tuple[TagDetections, tuple[int, ...]]:
    """The first keyframe's tags (their pooled ``corners_px``) and the ones only later
    keyframes found, each of those averaged over the keyframes that found it; and the ids
    added, sorted.

    ``later`` are :func:`missed_tags` of the keyframes that were pooled (a camera that moved
    is not averaged across its move). As for the pooled tags, a detection more than
    :data:`GROSS_PX` from the median of that tag's is left out, and so is an id a keyframe
    found twice, and a tag none of whose detections is within it of their median is not
    added. A tag is added with the first keyframe's conventions: its decision margin
    the smallest seen, its bits corrected the most.
    """
    have = set(first.ids.tolist())
    seen: dict[int, list[tuple]] = {}
    for det in later:
        ids, counts = np.unique(det.ids, return_counts=True)
        once = set(ids[counts == 1].tolist())
        for i, c, m, h in zip(det.ids.tolist(), det.corners_px, det.decision_margin,
                              det.hamming.tolist(), strict=True):
            if i not in have and i in once:
                seen.setdefault(i, []).append((c, m, h))
    for i, found in seen.items():
        median = np.median([c for c, _, _ in found], axis=0)
        seen[i] = [f for f in found if np.abs(f[0] - median).max() <= GROSS_PX]
    # Two keyframes that disagree by more than 2 GROSS_PX leave none near their median:
    # such a tag has no consistent place and is not added.
    seen = {i: found for i, found in seen.items() if found}
    added = tuple(sorted(seen))
    corners_px = np.asarray(corners_px, np.float64)
    if not added:
        return replace(first, corners_px=corners_px), ()
    return TagDetections(
        np.concatenate([first.ids, np.array(added, dtype=np.int64)]),
        np.concatenate([corners_px, [np.mean([c for c, _, _ in seen[i]], axis=0)
                                     for i in added]]),
        np.concatenate([first.decision_margin, [min(m for _, m, _ in seen[i]) for i in added]]),
        np.concatenate([first.hamming, np.array([max(h for _, _, h in seen[i]) for i in added],
                                                dtype=np.int64)]),
    ), added
