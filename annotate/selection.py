"""Which bounces a throw has: the candidates, a missed bounce added, spurious ones pruned.

:func:`fit_throw` starts from the candidate contacts of the rough heights
(:mod:`annotate.initial`), fits them (:func:`annotate.robust.fit_robust`), then compares models
by chi^2 (docs/annotate.md, "Spurious and missed contacts"):

- :func:`add_missed_bounce`: a free end arc that has to go through the floor to reach the
  last (or first) frames has a bounce there; it is inserted and kept if chi^2 drops by more
  than ``min_removal_chi2``;
- :func:`prune_spurious_bounce`: a candidate whose fitted velocity barely changes is tested
  by merging its two flights into one; if chi^2 rises by less than ``min_removal_chi2`` it
  was not a bounce. Two contacts closer than a real flight are one.
"""

# Symbols of the model: K bounces (STYLE.md 6).
# ruff: noqa: N806

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from annotate.errors import BallNotFoundError
from annotate.fit import BounceFit, FitProblem, bounce_fit
from annotate.fitconfig import FitConfig
from annotate.initial import initial_bounces, initial_params
from annotate.layout import ParamLayout
from annotate.robust import Solution, fit_robust
from annotate.throws import Track, usable_frames
from annotate.trajectory import trajectory, velocity_at
from hitme.camera import CameraModel

MIN_FLIGHT_S = 0.1
"""Two contacts closer than this are one bounce (a 17 cm ball bouncing 1 cm high: 0.09 s)."""

SURE_BOUNCE_DV_MPS = 1.5
"""Velocity change at a contact, m/s, above which it is not tested for being spurious."""

UNTIMED_BOUNCE_S = 0.01
"""A contact the fit cannot time better than this (sigma, white noise) is tested as well,
whatever its velocity change: a run of biased detections can draw a kink the fit turns into
two short hops (a real-looking velocity change at a time it cannot pin down)."""

_FLOOR_TOL_M = 0.02
"""How far below the contact height a free arc must dip to have missed a bounce."""

_RESTITUTION_GUESS = 0.7
"""Vertical speed ratio out / in of an inserted bounce's starting point."""

INSERT_STARTS = 4
"""Starting times tried for an inserted bounce: where the free arc crosses the floor and up
to three frame intervals toward the bounce before it (after it, for one inserted first). The
arc was fitted over the frames beyond the missed bounce too, so it crosses late: on the hd
benchmark's seed 4 a last bounce with three frames after it started 50 ms late and, with one
start, stayed 57 ms off with those frames trimmed."""


def fit_throw(track: Track, camera: CameraModel, cfg: FitConfig,
              start: BounceFit | None = None) -> BounceFit:
    """Detect and fit the bounces of one throw.

    Parameters
    ----------
    track : Track
    camera : CameraModel
    cfg : FitConfig
    start : BounceFit, optional
        A previous fit of the same track: keep its bounces and refit them
        (:func:`refit_throw`).

    Raises
    ------
    BallNotFoundError
        No bounce in the track, or too few observations for its parameters.
    """
    if start is not None:
        return refit_throw(track, camera, cfg, start)
    track, _, kept = usable_frames(track)
    idx = initial_bounces(track, camera, cfg)
    if not idx:
        raise BallNotFoundError("no bounce found in the ball's track")
    params = initial_params(track, idx, camera, cfg)
    K = len(idx)
    if len(track.t_s) < ParamLayout(K).size:
        raise BallNotFoundError("too few ball detections to fit the bounces")
    problem = FitProblem(track, camera, cfg, K)
    sol = fit_robust(problem, params)
    # A bounce the rough heights missed (typically the last one, seen for a few frames
    # only): the free arc before the first or after the last bounce then dips below the
    # floor to reach the frames beyond it. Insert a bounce there and keep it if it pays.
    for _ in range(4):
        more = add_missed_bounce(problem, sol)
        if more is None:
            break
        problem, sol = more
    notes: list[str] = []
    removal_dchi2 = np.full(problem.n_bounces, np.inf)
    while problem.n_bounces > 1:
        fewer, removal_dchi2, note = prune_spurious_bounce(problem, sol)
        if fewer is None:
            break
        notes.append(note)
        problem, sol = fewer
        removal_dchi2 = np.full(problem.n_bounces, np.inf)
    if problem.n_bounces == 1:
        removal_dchi2 = np.array([np.inf])
    conf = np.clip(np.asarray(removal_dchi2, dtype=float) / 200.0, 0.0, 1.0)
    conf = np.where(np.isfinite(conf), conf, 1.0)
    return bounce_fit(problem, sol, kept, conf, notes)


def refit_throw(track: Track, camera: CameraModel, cfg: FitConfig,
                start: BounceFit) -> BounceFit:
    """Refit the bounces of ``start`` on the same track (with the drag constant of ``cfg``
    when ``cfg.fit_drag`` is false), from its solution, inliers and noise levels."""
    track, _, kept = usable_frames(track)
    problem = FitProblem(track, camera, cfg, len(start.t_s))
    p0 = start.params.copy()
    if not cfg.fit_drag:
        p0[problem.full.kappa] = cfg.drag_per_m
    inl, s_uv, s_r = start.inliers[kept], start.sigma_px, start.sigma_r_px
    p, res = problem.on(track.subset(inl), s_uv, s_r).solve(p0, "linear")
    return bounce_fit(problem, Solution(p, res, inl, s_uv, s_r), kept, start.confidence,
                      list(start.notes), scale_confidence=False)


def add_missed_bounce(problem: FitProblem,
                      sol: Solution) -> tuple[FitProblem, Solution] | None:
    """One more bounce where a free end arc goes through the floor, or where the track ends
    in frames the fit trimmed, if it pays.

    The bounce is started at each of :func:`_insert_starts` until a fit keeps every frame
    beyond the bounce next to the new one (one that left it late trims some: hd seed 4); of
    their fits the one that keeps the most frames, then has the least chi^2, is the
    candidate. Returns the problem with K + 1 bounces and its solution when chi^2 (on the
    new fit's inliers) drops by more than ``min_removal_chi2``, else None.
    """
    bigger = problem.with_bounces(problem.n_bounces + 1)
    starts, last = _insert_starts(problem, sol)
    fits: list[Solution] = []
    for trial in starts:
        fits.append(fit_robust(bigger, trial))
        if _keeps_the_new_arc(bigger, fits[-1], last):
            break  # a start that trims nothing around the new bounce: the others cost time
    if not fits:
        return None
    sol2 = max(fits, key=_rank)
    if not _keeps_the_new_arc(bigger, sol2, last):
        # Every start lost frames of the new arc to the soft-L1 stage, which can settle on a
        # bounce late enough to trim them (hd seed 4: three frames after a last bounce, all
        # four starts 57 ms late with two trimmed, or right with none, as the model's
        # numerics fell). The first start, the best guess, is solved once more with those
        # frames in (and those the fits kept) before anything is trimmed.
        keep = sol2.inliers | _new_arc(bigger, starts[0], last)
        sol2 = max([sol2, fit_robust(bigger, starts[0], keep=keep)], key=_rank)
    chi_old = problem.on(problem.track.subset(sol2.inliers), sol2.s_uv, sol2.s_r).chi2(sol.params)
    if chi_old - sol2.chi2 < problem.cfg.min_removal_chi2:
        return None
    return bigger, sol2


def _rank(sol: Solution) -> tuple[int, float]:
    """How a fit of an inserted bounce ranks: the most frames kept, then the least chi^2."""
    return int(sol.inliers.sum()), -sol.chi2


def _keeps_the_new_arc(problem: FitProblem, sol: Solution, last: bool) -> bool:
    """Whether ``sol`` keeps every frame around its inserted bounce, the ``last`` one or the
    first: those beyond the bounce next to it (all of them with one bounce)."""
    return bool(sol.inliers[_new_arc(problem, sol.params, last)].all())


def _new_arc(problem: FitProblem, params: NDArray[np.float64], last: bool) -> NDArray[np.bool_]:
    """The frames (N,) beyond the bounce next to the inserted one (``last``, else first),
    all of them with one bounce."""
    times = params[problem.full.times]
    t = problem.track.t_s
    if len(times) < 2:
        return np.ones(len(t), dtype=bool)
    return t > times[-2] if last else t < times[1]


def _insert_starts(problem: FitProblem,
                   sol: Solution) -> tuple[list[NDArray[np.float64]], bool]:
    """Starting parameters for one more bounce (``INSERT_STARTS`` at most), best guess first,
    and whether it is inserted last (else first).

    Where a free end arc goes through the floor (:func:`_floor_crossing`): there and up to
    three frame intervals toward the bounce before it. Else, where the track ends in two or
    more frames the fit trimmed after its last bounce: between each two of the last inlier
    and those frames. The arc fitted without them may stay above the floor to the end
    (phoneglobal seed 12 of the benchmark: 10 cm up at the last frame, 70 ms after the
    bounce it missed), and the trimmed frames are where the ball bounced.
    """
    t_s = problem.track.t_s
    step = float(np.median(np.diff(t_s))) if len(t_s) > 1 else 0.0
    starts, after = [], True
    for k in range(INSERT_STARTS):
        crossing = _floor_crossing(problem, sol.params, k * step)
        if crossing is None:
            break
        trial, after = crossing
        starts.append(trial)
    if starts:
        return starts, after
    last = problem.full.unpack(sol.params)[0][-1, 0]
    kept = np.flatnonzero(sol.inliers)
    if not len(kept) or t_s[kept[-1]] <= last or len(t_s) - 1 - kept[-1] < 2:
        return [], True
    ends = t_s[kept[-1]:]
    mids = 0.5 * (ends[:-1] + ends[1:])
    return [_with_bounce(problem, sol.params, float(tc), after=True)
            for tc in mids[:INSERT_STARTS]], True


def _with_bounce(problem: FitProblem, p: NDArray[np.float64], tc: float,
                 after: bool) -> NDArray[np.float64]:
    """Parameters with one more bounce at ``tc`` on the free arc after the last bounce
    (``after``) or before the first: at the arc's floor position then, its vertical speed
    turned by ``_RESTITUTION_GUESS``."""
    lay, cfg = problem.full, problem.cfg
    ev, v_in, v_out, kap, rho = lay.unpack(p)
    more = ParamLayout(lay.n_bounces + 1)
    xc = trajectory(p, lay, np.array([tc]), cfg)[0]
    v = velocity_at(p, lay, tc, cfg)
    if after:
        vout = np.array([v[0], v[1], -_RESTITUTION_GUESS * v[2]])
        return more.pack(np.r_[ev.ravel(), tc, xc[0], xc[1]], v_in, vout, kap, rho)
    vin = np.array([v[0], v[1], -v[2] / _RESTITUTION_GUESS])
    return more.pack(np.r_[tc, xc[0], xc[1], ev.ravel()], vin, v_out, kap, rho)


def _floor_crossing(problem: FitProblem, p: NDArray[np.float64], early_s: float = 0.0,
                    ) -> tuple[NDArray[np.float64], bool] | None:
    """Parameters with one more bounce where a free end arc goes through the floor, and
    whether it is the last (else the first), or None; ``early_s`` earlier than the crossing
    (toward the bounce it follows; later for an arc before the first bounce), at least
    0.02 s from that bounce."""
    lay, cfg, t_s = problem.full, problem.cfg, problem.track.t_s
    ev = lay.unpack(p)[0]
    h = cfg.contact_height_m
    t_post = t_s[t_s > ev[-1, 0]]
    if len(t_post) >= 2:
        tt = np.linspace(ev[-1, 0] + 0.02, t_post[-1], 200)
        z = trajectory(p, lay, tt, cfg)[:, 2]
        below = np.flatnonzero(z < h - _FLOOR_TOL_M)
        if len(below):
            # The crossing of z = h on the way down, before the first deep point.
            j = below[0]
            up = np.flatnonzero(z[:j] >= h)
            i = up[-1] if len(up) else max(j - 1, 0)
            return _with_bounce(problem, p, max(tt[i] - early_s, tt[0]), after=True), True
    t_pre = t_s[t_s < ev[0, 0]]
    if len(t_pre) >= 2:
        tt = np.linspace(t_pre[0], ev[0, 0] - 0.02, 200)
        z = trajectory(p, lay, tt, cfg)[:, 2]
        below = np.flatnonzero(z < h - _FLOOR_TOL_M)
        if len(below):
            j = below[-1]
            up = np.flatnonzero(z[j:] >= h)
            i = j + up[0] if len(up) else min(j + 1, len(tt) - 1)
            return _with_bounce(problem, p, min(tt[i] + early_s, tt[-1]), after=False), False
    return None


def _time_sigmas(problem: FitProblem, sol) -> NDArray[np.float64]:
    """Each contact time's sigma (K,) from the last solve's whitened Jacobian, white noise."""
    J = np.asarray(sol.result.jac, dtype=np.float64)
    cov = np.linalg.pinv(J.T @ J)
    idx = [problem.free.event_indices(k)[0] for k in range(problem.n_bounces)]
    return np.sqrt(np.maximum(np.diag(cov)[idx], 0.0))


def _suspects(problem: FitProblem, sol) -> tuple[NDArray, set[int]]:
    """Pairs of contacts too close for a flight (their first indices) and every contact to
    test: those of close pairs, those whose velocity barely changes and those the fit cannot
    time (UNTIMED_BOUNCE_S)."""
    lay, cfg, p = problem.full, problem.cfg, sol.params
    ev = lay.unpack(p).events
    untimed = _time_sigmas(problem, sol) > UNTIMED_BOUNCE_S
    close = np.flatnonzero(np.diff(ev[:, 0]) < MIN_FLIGHT_S)
    suspects = set(close.tolist()) | set((close + 1).tolist())
    for k in range(lay.n_bounces):
        # A real bounce reverses the vertical velocity by metres per second; only a
        # contact whose fitted velocity barely changes needs the (costly) merge test.
        jump = np.linalg.norm(velocity_at(p, lay, ev[k, 0] + 1e-4, cfg)
                              - velocity_at(p, lay, ev[k, 0] - 1e-4, cfg))
        if jump < SURE_BOUNCE_DV_MPS or untimed[k]:
            suspects.add(k)
    return close, suspects


def _merged(problem: FitProblem, p: NDArray[np.float64], k: int) -> NDArray[np.float64]:
    """The parameters without bounce ``k``: its two flights as one (an end arc takes the
    velocity the fit had beside the next bounce)."""
    lay, cfg = problem.full, problem.cfg
    ev, vi, vo, kap, rho = lay.unpack(p)
    K = lay.n_bounces
    if k == 0:
        vi = velocity_at(p, lay, ev[1, 0] - 1e-4, cfg)
    if k == K - 1:
        vo = velocity_at(p, lay, ev[K - 2, 0] + 1e-4, cfg)
    return ParamLayout(K - 1).pack(np.delete(ev, k, axis=0), vi, vo, kap, rho)


def prune_spurious_bounce(problem: FitProblem, sol: Solution):
    """Test the suspect contacts by merging flights; drop the one that explains least.

    Returns ``(fewer, removal_dchi2, note)``: ``fewer`` is ``(problem, solution)`` with one
    bounce less, or None when every contact pays for itself; ``removal_dchi2`` (K,) is the
    chi^2 rise of removing each contact (inf where not tested).
    """
    K, cfg = problem.n_bounces, problem.cfg
    close, suspects = _suspects(problem, sol)
    on_inliers = problem.on(problem.track.subset(sol.inliers), sol.s_uv, sol.s_r)
    smaller = on_inliers.with_bounces(K - 1)
    trials: list[tuple[float, NDArray | None]] = []
    for k in range(K):
        if k not in suspects:
            trials.append((np.inf, None))
            continue
        p2, res2 = smaller.solve(_merged(problem, sol.params, k), "linear", 15)
        trials.append((2.0 * res2.cost - sol.chi2, p2))
    d = np.array([t[0] for t in trials])
    k = int(np.argmin(d))
    if len(close):  # two contacts closer than any real flight: one is spurious
        j = int(close[0])
        k = j if d[j] <= d[j + 1] else j + 1
    if not (d[k] < cfg.min_removal_chi2 or len(close)):
        return None, d, ""
    note = (f"dropped a spurious bounce candidate near t = "
            f"{problem.full.unpack(sol.params).events[k, 0]:.3f} s")
    fewer = problem.with_bounces(K - 1)
    return (fewer, fit_robust(fewer, trials[k][1])), d, note
