"""The robust fit of one :class:`annotate.fit.FitProblem`: a soft-L1 solve, the trimming of
the frames that are no flight (beyond 4 sigma, before the release, a bad end), and plain
least squares on the rest (:func:`fit_robust`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from annotate.fit import FitProblem


@dataclass(frozen=True)
class Solution:
    """A solved :class:`FitProblem` on the inlier frames of its track.

    ``result`` is the last plain least-squares solve (its ``jac`` whitened by ``s_uv``,
    ``s_r``); ``inliers`` (N,) marks the frames of the whole track it used.
    """

    params: NDArray[np.float64]
    result: Any
    inliers: NDArray[np.bool_]
    s_uv: float
    s_r: float

    @property
    def chi2(self) -> float:
        return 2.0 * self.result.cost


TRIM_CENTRE_SIGMA = 4.0
"""A frame whose centre is further off the fit than this many noise levels is trimmed."""
TRIM_RADIUS_SIGMA = 5.0
"""A frame whose radius is further off the fit than this many noise levels is trimmed."""


def _robust_sigma(x: NDArray[np.float64], floor: float) -> float:
    return max(1.4826 * float(np.median(np.abs(x - np.median(x)))), floor)


def release_cut(inl: NDArray[np.bool_], run: int = 3) -> NDArray[np.bool_]:
    """Drop the frames before the flight starts: everything before the first run of
    ``run`` consecutive inliers (the thrower's hand moving the ball, a release blurred
    across an exposure). Later isolated outliers are left as they are."""
    ok = inl.astype(int)
    if len(ok) < run:
        return inl
    runs = np.convolve(ok, np.ones(run, dtype=int), mode="valid") == run
    first = int(np.argmax(runs)) if runs.any() else 0
    out = inl.copy()
    out[:first] = False
    return out


def fit_robust(problem: FitProblem, p0: NDArray[np.float64],
               keep: NDArray[np.bool_] | None = None) -> Solution:
    """Robust fit (soft-L1) of ``problem`` from ``p0``, trim, refit by plain least squares.

    The frames beyond 4 sigma in the centre or 5 sigma in the radius, and those before the
    first run of consistent frames, are trimmed; the noise levels are re-estimated from the
    inliers (Rayleigh median for the centre distance, MAD for the radius) up to 3 times.
    With ``keep`` (N,), the first solve is plain least squares on those frames instead of
    the soft-L1 on all: a start that has to explain them before any is trimmed.
    """
    track = problem.track
    # Fewer inliers than the parameters (less kappa) would leave the fit free: keep the
    # previous set then.
    min_frames = problem.full.size - 1
    s_uv, s_r = 1.0, 1.0
    if keep is None:
        inl = np.ones(len(track.t_s), dtype=bool)
        p, res = problem.on(track, s_uv, s_r).solve(p0, "soft_l1")
    else:
        inl = np.asarray(keep, dtype=bool)
        p, res = problem.on(track.subset(inl), s_uv, s_r).solve(p0, "linear")
    solved_linear = False
    for _ in range(3):
        uv, r = problem.predict(p)
        e_uv = np.linalg.norm(uv - track.uv_px, axis=1) / np.sqrt(2)
        e_r = r - track.r_px
        s_uv_i = max(float(np.median(e_uv[inl])) * np.sqrt(2) / 1.1774, 0.02)  # Rayleigh
        s_r_i = _robust_sigma(e_r[inl], 0.02)
        new = release_cut(_within(e_uv, e_r, s_uv_i, s_r_i))
        if new.sum() < min_frames:
            new = inl
        if solved_linear and np.array_equal(new, inl):
            break
        inl, s_uv, s_r = new, s_uv_i, s_r_i
        p, res = problem.on(track.subset(inl), s_uv, s_r).solve(p, "linear")
        solved_linear = True
    sol = Solution(p, res, inl, s_uv, s_r)
    return sol if keep is not None else _taking_back_the_tail(problem, sol)


TAIL_NOISE_RATIO = 1.2
"""How much larger a fit's noise levels may come out when it takes back frames trimmed at the
track's end (:func:`_taking_back_the_tail`): no more than their own scatter adds."""


def _taking_back_the_tail(problem: FitProblem, sol: Solution) -> Solution:
    """``sol``, or the fit that keeps more of the frames it trimmed at the track's end.

    The track's last frame may be no flight at all: the throw ends during its exposure or
    readout, or the ball is caught or leaves the view (phone seeds 25 and 28 of the rolling
    shutter benchmark: 12 px off the arc, its radius 6 px too large). With it in, a last
    bounce seen for three frames cannot be fitted, the whole arc after it is trimmed with it,
    and the bounce is lost. When three or more frames are trimmed at the end, the fit is
    solved once more from ``sol`` with all of them in but the last. It is kept only if it
    keeps every frame ``sol`` kept and more, the frames it takes back a run next to the last
    one kept, its noise levels at most ``TAIL_NOISE_RATIO`` times ``sol``'s, and every frame
    it takes back within ``sol``'s own trimming thresholds: frames are taken back only where
    they continue the flight as well as the rest fit it, never by widening the noise (a ball
    held still at the end, which no flight fits).
    """
    inl = sol.inliers
    kept = np.flatnonzero(inl)
    tail = len(inl) - 1 - int(kept[-1]) if len(kept) else 0
    if tail < 3:
        return sol
    keep = inl.copy()
    keep[len(inl) - tail:-1] = True
    other = fit_robust(problem, sol.params, keep=keep)
    back = np.flatnonzero(other.inliers & ~inl)
    # Only a run of frames next to the last one kept: frames deeper in the trimmed end that
    # happen to lie on the arc (a ball held still where the arc passes) are no flight.
    if (not len(back) or back[0] != kept[-1] + 1 or np.any(np.diff(back) != 1)
            or not other.inliers[inl].all()
            or other.s_uv > TAIL_NOISE_RATIO * sol.s_uv
            or other.s_r > TAIL_NOISE_RATIO * sol.s_r):
        return sol
    uv, r = problem.predict(other.params)
    e_uv = np.linalg.norm(uv[back] - problem.track.uv_px[back], axis=1) / np.sqrt(2)
    return other if _within(e_uv, r[back] - problem.track.r_px[back], sol.s_uv, sol.s_r).all() else sol


def _within(e_uv: NDArray[np.float64], e_r: NDArray[np.float64], s_uv: float,
            s_r: float) -> NDArray[np.bool_]:
    """The frames a fit keeps: centre error (per axis, ``e_uv``) within ``TRIM_CENTRE_SIGMA``
    of ``s_uv`` and radius error ``e_r`` within ``TRIM_RADIUS_SIGMA`` of ``s_r``."""
    return (e_uv < TRIM_CENTRE_SIGMA * s_uv) & (np.abs(e_r) < TRIM_RADIUS_SIGMA * s_r)
