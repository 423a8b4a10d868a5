r"""The robust least-squares fit of a throw's bounce events, and their covariance.

Fit: all parameters :math:`p` (:class:`annotate.layout.ParamLayout`) by nonlinear least
squares (``scipy.optimize.least_squares``, trust-region reflective with box bounds) on the
whitened residuals of centre and radius of every frame (the forward model:
:mod:`annotate.trajectory`), first with a soft-L1 loss, then trimming frames beyond 4 sigma
(the hand, occlusions, the release) and refitting with plain least squares; the per-frame
sigmas are re-estimated from the inliers (robust). The covariance is :math:`(J^T J)^{-1}` at
the solution, inflated for the residuals' correlation and a centroid bias the fit cannot
see (:func:`covariance`).

A :class:`FitProblem` is one such problem: the frames, the camera, the settings, the noise
levels that whiten the residuals and the layout of the solver's (free) parameter vector.
Which bounces a throw has is decided above it, in :mod:`annotate.selection`.
"""

# The module mirrors the equations: K bounces, J Jacobian, B bias response (STYLE.md 6).
# ruff: noqa: N803, N806

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from annotate.allowances import lit_allowance
from annotate.fitconfig import FitConfig
from annotate.layout import ParamLayout
from annotate.throws import Track
from annotate.trajectory import predict, predict_jacobian, trajectory
from hitme.camera import CameraModel

if TYPE_CHECKING:
    from annotate.robust import Solution

MAX_SPEED_MPS = 15.0
"""Bound on each component of the incoming / outgoing velocity, m/s."""

LOCAL_BIAS_HEIGHT_M = 0.25
"""Frames whose centre is less than this above its contact height carry a bounce's own
centroid bias (:func:`bias_patterns`)."""


@dataclass(frozen=True)
class FitProblem:
    """One least-squares problem: fit the events of ``n_bounces`` bounces to ``track``.

    Attributes
    ----------
    track : Track
        The frames fitted.
    camera : CameraModel
    cfg : FitConfig
    n_bounces : int
    s_uv, s_r : float
        Noise levels, px, that whiten the centre and radius residuals.
    """

    track: Track
    camera: CameraModel
    cfg: FitConfig
    n_bounces: int
    s_uv: float = 1.0
    s_r: float = 1.0
    full: ParamLayout = field(init=False, repr=False, compare=False)
    """Layout of the full parameter vector (what the forward model takes)."""
    free: ParamLayout = field(init=False, repr=False, compare=False)
    """Layout of the solver's vector: kappa left out when ``cfg.fit_drag`` is false."""
    _last: tuple | None = field(init=False, repr=False, compare=False, default=None)
    """The full vector the model was last evaluated at and what it gave, ``(q, (uv, r, Juv,
    Jr))``, read-only (Jacobians None when not asked for): scipy asks for the Jacobian at the
    point whose residuals it has just taken, and the covariance for the image at the solution
    twice. One tuple, replaced whole."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "full", ParamLayout(self.n_bounces))
        object.__setattr__(self, "free", ParamLayout(self.n_bounces, self.cfg.fit_drag))

    def on(self, track: Track, s_uv: float | None = None, s_r: float | None = None) -> FitProblem:
        """The same problem on other frames (and noise levels)."""
        return replace(self, track=track, s_uv=self.s_uv if s_uv is None else s_uv,
                       s_r=self.s_r if s_r is None else s_r)

    def with_bounces(self, n_bounces: int) -> FitProblem:
        return replace(self, n_bounces=n_bounces)

    def _image(self, q: NDArray[np.float64], jacobian: bool = False,
               ) -> tuple[NDArray, NDArray, NDArray | None, NDArray | None]:
        """The model at the full vector ``q``: (uv, r, Juv, Jr), read-only, the Jacobians None
        unless ``jacobian``; from :attr:`_last` when it was there last."""
        last = self._last
        if last is not None and np.array_equal(last[0], q) and (
                last[1][2] is not None or not jacobian):
            return last[1]
        if jacobian:
            out = predict_jacobian(q, self.full, self.track.t_s, self.camera, self.cfg)
        else:
            out = (*predict(q, self.full, self.track.t_s, self.camera, self.cfg), None, None)
        for a in out:
            if a is not None:
                a.setflags(write=False)
        object.__setattr__(self, "_last", (np.array(q, dtype=np.float64), out))
        return out

    def _whitened(self, uv: NDArray[np.float64], r: NDArray[np.float64]) -> NDArray[np.float64]:
        """Residuals (3N,) of the image ``uv``, ``r``, whitened by the noise levels."""
        return np.concatenate([((uv - self.track.uv_px) / self.s_uv).ravel(),
                               (r - self.track.r_px) / self.s_r])

    def residuals(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Whitened residuals (3N,): u, v of every frame, then every radius."""
        return self._whitened(*self._image(self.free.to_full(x, self.cfg.drag_per_m))[:2])

    def _residuals_for_solver(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """:meth:`residuals`, the Jacobian computed beside them: scipy asks for it at most
        points it takes the residuals of (365 of 447 on the hd benchmark's seeds 1-3), and
        the two together cost 2.25 evaluations of the image alone, against 3.25 apart."""
        q = self.free.to_full(x, self.cfg.drag_per_m)
        return self._whitened(*self._image(q, jacobian=True)[:2])

    def jacobian(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Derivatives (3N, P) of :meth:`residuals` by the free parameters."""
        _, _, Juv, Jr = self._image(self.free.to_full(x, self.cfg.drag_per_m), jacobian=True)
        J = np.concatenate([Juv.reshape(-1, Juv.shape[-1]) / self.s_uv, Jr / self.s_r])
        return J if self.cfg.fit_drag else np.delete(J, self.full.kappa, axis=1)

    def chi2(self, params: NDArray[np.float64]) -> float:
        """Sum of the squared whitened residuals at the full vector ``params``."""
        r = self.residuals(self.free.from_full(params))
        return float(r @ r)

    def predict(self, params: NDArray[np.float64]):
        """Predicted centres (N, 2) and radii (N,) of the frames at the full vector."""
        return self._image(np.asarray(params, dtype=np.float64))[:2]

    def solve(self, p0: NDArray[np.float64], loss: str,
              max_nfev: int = 200) -> tuple[NDArray[np.float64], Any]:
        """Least squares from the full vector ``p0``: ``(full solution, OptimizeResult)``."""
        # Imported here, not at the top: scipy.optimize takes a quarter of a second to import,
        # and only the fit needs it.
        from scipy.optimize import least_squares

        lay = self.free
        x0 = lay.from_full(p0)
        # Keep the bounces ordered and apart: bounds on times around the initial guess.
        lb = np.full(len(x0), -np.inf)
        ub = np.full(len(x0), np.inf)
        t0 = x0[lay.times]
        lb[lay.times] = t0 - 0.2
        ub[lay.times] = t0 + 0.2
        lb[lay.velocities] = -MAX_SPEED_MPS
        ub[lay.velocities] = MAX_SPEED_MPS
        if lay.fit_drag:
            lb[lay.kappa], ub[lay.kappa] = -0.05, 0.3
        lb[lay.rho], ub[lay.rho] = 0.5, 2.0
        x0 = np.clip(x0, lb + 1e-9, ub - 1e-9)
        scale = np.ones(len(x0))
        scale[lay.rho] = 0.01
        scale[lay.events] = 0.01
        res = least_squares(
            self._residuals_for_solver, x0, jac=self.jacobian, loss=loss,
            f_scale=3.0, x_scale=scale, bounds=(lb, ub), method="trf", max_nfev=max_nfev,
            ftol=1e-5, xtol=1e-6, gtol=1e-8,
        )
        return lay.to_full(res.x, self.cfg.drag_per_m), res


def correlation_inflation(e: NDArray[np.float64], m: int = 6) -> float:
    """Variance inflation of residuals ``e`` (N, 2) by correlation; 1 for white noise.

    Batch means over blocks of ``m`` frames, floored by the lag-1 value ``(1+rho)/(1-rho)``.

    References
    ----------
    .. [1] Flegal, J. M. and Jones, G. L., "Batch means and spectral variance estimators in
       Markov chain Monte Carlo", Annals of Statistics 38(2), 2010.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> round(correlation_inflation(rng.normal(size=(600, 2))), 1) <= 1.2
    True
    >>> slow = np.repeat(rng.normal(size=(100, 2)), 6, axis=0) + rng.normal(size=(600, 2))
    >>> correlation_inflation(slow) > 2.5
    True
    """
    n = len(e)
    if n < 2 * m:
        return 1.0
    out = []
    for i in range(e.shape[1]):
        x = e[:, i] - e[:, i].mean()
        v = float(x @ x) / n
        if v <= 0:
            continue
        rho = float(np.clip((x[:-1] @ x[1:]) / (n - 1) / v, 0.0, 0.8))
        nb = n // m
        means = x[: nb * m].reshape(nb, m).mean(axis=1)
        batch = m * float(np.mean(means**2)) / v
        out.append(max((1 + rho) / (1 - rho), batch))
    return float(np.clip(np.mean(out), 1.0, 10.0)) if out else 1.0


def height_pattern(z: NDArray[np.float64]) -> NDArray[np.float64]:
    """The shape (N,) of a bias growing with the ball's height ``z`` over a throw: 0 at its
    lowest frame, rms 1 (:func:`bias_patterns`; ``benchmarks/detection_truth.py`` measures
    the sizes of the same shape)."""
    hgt = (z - z.min()) / max(np.ptp(z), 1e-6)
    return hgt / max(np.sqrt(np.mean(hgt**2)), 1e-6)


def bias_patterns(problem: FitProblem, params: NDArray[np.float64], s_uv: float,
                  s_r: float | None = None) -> NDArray[np.float64]:
    """Whitened detection-bias patterns (3N, M) the fit cannot see (:func:`_bias_covariance`;
    the detections' delay is not one of them, :func:`lag_covariance`).

    Centre patterns of a constant over the throw: along the ball's lit side in the image
    (:meth:`annotate.throws.Track.lit_direction`, the session's mean shading gradient; the
    pull follows the lights) :func:`annotate.allowances.lit_allowance` and across it
    ``across_lit_bias_px``, or, for a track without shading gradients, ``detector_bias_px``
    in u and in v; of
    ``height_bias_px`` (growing with height) and ``local_bias_px`` (each contact's low
    frames), u and v each; radius patterns, a fraction of the predicted radius, of
    ``radius_bias`` (growing with height: a constant ratio is rho) and ``local_radius_bias``
    (each contact's low frames). ``s_r`` whitens the radius rows (default: the problem's).
    Patterns of size 0 are left out.
    """
    track, cfg = problem.track, problem.cfg
    s_r = problem.s_r if s_r is None else s_r
    n = len(track.t_s)
    z = trajectory(params, problem.full, track.t_s, cfg)[:, 2]
    grow = height_pattern(z)
    tb = params[problem.full.times]
    nearest = np.argmin(np.abs(track.t_s[:, None] - tb[None, :]), axis=1)
    low = z - cfg.contact_height_m < LOCAL_BIAS_HEIGHT_M
    # Each contact's own: the frames low over the floor nearest to it.
    contacts = [(low & (nearest == k)).astype(float) for k in range(len(tb))]
    # Each centre pattern: its size, its shape over the frames and its image direction.
    axes = (np.array([1.0, 0.0]), np.array([0.0, 1.0]))
    lit = track.lit_direction()
    if lit is None:
        centre = [(cfg.detector_bias_px, np.ones(n), e) for e in axes]
    else:
        across = np.array([-lit[1], lit[0]])
        centre = [(lit_allowance(track, cfg), np.ones(n), lit),
                  (cfg.across_lit_bias_px, np.ones(n), across)]
    centre += [(cfg.height_bias_px, grow, e) for e in axes]
    centre += [(cfg.local_bias_px, c, e) for c in contacts for e in axes]
    patterns = []
    for size, shape, e in centre:
        if size > 0:
            b = np.zeros(3 * n)
            b[0:2 * n:2] = size * e[0] * shape / s_uv
            b[1:2 * n:2] = size * e[1] * shape / s_uv
            patterns.append(b)
    radius = [(cfg.radius_bias, grow)] + [(cfg.local_radius_bias, c) for c in contacts]
    if cfg.radius_bias > 0 or cfg.local_radius_bias > 0:
        _, r = problem.predict(params)
        for size, shape in radius:
            if size > 0:
                b = np.zeros(3 * n)
                b[2 * n:] = size * shape * r / s_r
                patterns.append(b)
    return np.array(patterns).reshape(-1, 3 * n).T


def lag_covariance(problem: FitProblem) -> NDArray[np.float64]:
    """Covariance (P, P) of the full parameters from the detections' delay,
    ``detection_lag_s`` on each bounce time, independent from bounce to bounce.

    Observations that all show the ball a lag late are the track translated in time, which
    the fit follows by moving every bounce time by the lag and nothing else (so it is no
    pattern of :func:`bias_patterns`: its image lies in the Jacobian's span). Measured, the
    delay does not move a throw's bounces alike, though: on the hd benchmark footage the
    detections trail the ball by 0.36 ms per throw on average (sd 0.28 ms), yet the video
    bounce times are late by only 0.11 ms and their errors are uncorrelated between the
    bounces of a throw (mean product of pairs over the mean square: -0.13, 150 pairs), while
    a throw-wide term made them fully correlated: the delay mixes with each contact's own
    pulls, which move each bounce differently. So the term is ``lag^2`` on each bounce time
    alone. As one block per throw it made the consecutive bounces' time differences too
    sure (88 % within 2 sigma) and the audio offset, averaged over the throws as if their
    bounces were one, too unsure (refined times' rms z 0.79 on hd, 0.58 on the phone).
    """
    cov = np.zeros((problem.full.size, problem.full.size))
    t = np.arange(problem.full.size)[problem.full.times]
    cov[t, t] = problem.cfg.detection_lag_s**2
    return cov


def _bias_covariance(B: NDArray[np.float64]) -> NDArray[np.float64]:
    """Covariance (P, P) of the parameters from detection biases the fit cannot see.

    ``B`` (P, M) is each pattern's shift of the parameters, ``(J^T J)^-1 J^T b`` (the fit's
    response to a bias b in its observations). The ball's shading, its shadow, the motion
    blur and the video's chroma compression pull the detected centre and radius by a
    fraction of a pixel, in a way that changes slowly along the track; each pattern of
    :func:`bias_patterns` is one such independent bias at its rms size (GUM type B: the sizes
    are measured on the simulator against the exact image of the ball,
    ``benchmarks/detection_truth.py``; :class:`annotate.fitconfig.FitConfig`), so the
    covariance is ``B B^T``. Each contact's own patterns make the errors of consecutive
    bounces less alike than the throw-wide patterns alone say.
    """
    return B @ B.T


def white_inflation(J: NDArray[np.float64], patterns: NDArray[np.float64],
                    e: NDArray[np.float64], n: int,
                    shifts: NDArray[np.float64] | None = None) -> tuple[float, float]:
    """:func:`correlation_inflation` of the centre and of the radius residuals, with the bias
    patterns taken out.

    The residuals ``e`` (3N,) of a fit (Jacobian ``J``, whitened as ``patterns`` (3N, M)) hold
    what the fit left of any bias: ``(I - H) b`` with ``H`` the fit's hat matrix. Such a bias,
    slowly varying, also raises the batch means, so it would be counted twice, once as
    correlated noise and once by its own pattern in :func:`_bias_covariance`. The residuals'
    least-squares component along each pattern's image ``(I - H) b`` is removed first; what is
    left is the correlated noise the inflation is for. Centre and radius get a factor each:
    the matte's radius errors are correlated from frame to frame differently from its
    centre's (blur, compression of the outline). ``shifts`` (P, M), the fit's response
    ``(J^T J)^-1 J^T b`` to each pattern, when the caller has it already.
    """
    e = np.asarray(e, dtype=float)
    if patterns.shape[1]:
        if shifts is None:
            shifts = np.linalg.lstsq(J, patterns, rcond=None)[0]
        R = patterns - J @ shifts
        e = e - R @ np.linalg.lstsq(R, e, rcond=None)[0]
    return correlation_inflation(e[: 2 * n].reshape(n, 2)), correlation_inflation(e[2 * n:, None])


def covariance(problem: FitProblem, params: NDArray[np.float64], res):
    """The parameters' covariance: the fit's sandwich, each residual type re-whitened by its
    own RMS at the solution and inflated for its frame-to-frame correlation, plus the
    detection biases it cannot see (:func:`bias_patterns`, :func:`lag_covariance`).

    ``problem`` is the one ``res`` solved (its frames and noise levels). Centre and radius
    residuals get separate noise levels (the radius model is the cruder), so an imperfect
    radius model widens the radius weights, not every error bar. Returns the covariance of
    the full parameters (P, P) (kappa's row and column zero when it was fixed) and the new
    centre and radius noise levels.
    """
    track = problem.track
    uv, r = problem.predict(params)
    n = len(track.t_s)
    dof = max(3 * n - len(res.x), 1) / (3 * n)
    s_uv_new = max(float(np.sqrt(np.mean((uv - track.uv_px) ** 2) / dof)), 1e-3)
    s_r_new = max(float(np.sqrt(np.mean((r - track.r_px) ** 2) / dof)), 1e-3)
    # Neighbouring frames' errors are correlated (blur, compression, the background model, a
    # shading bias that drifts with height): the variance of anything fitted from them is
    # larger than white noise would give. The factor is estimated by batch means: blocks of
    # m consecutive residuals have means whose variance is m times the white-noise value
    # times the factor (the lag-1 estimate (1 + rho) / (1 - rho) is its short-range floor).
    J = np.array(res.jac, dtype=np.float64, copy=True)
    J[: 2 * n] *= problem.s_uv / s_uv_new
    J[2 * n :] *= problem.s_r / s_r_new
    patterns = bias_patterns(problem, params, s_uv_new, s_r_new)
    e = np.concatenate([((uv - track.uv_px) / s_uv_new).ravel(), (r - track.r_px) / s_r_new])
    shifts = np.linalg.lstsq(J, patterns, rcond=None)[0]  # (P, M): each pattern's shift
    infl_uv, infl_r = white_inflation(J, patterns, e, n, shifts)
    JTJ = J.T @ J
    try:
        A_inv = np.linalg.inv(JTJ)
    except np.linalg.LinAlgError:
        A_inv = np.linalg.pinv(JTJ)
    # The sandwich A^-1 J^T S J A^-1 of the (unchanged) fit, S the residuals' variance: each
    # type's own inflation (equal factors give the inflated (J^T J)^-1).
    Jc, Jr = J[: 2 * n], J[2 * n :]
    cov = A_inv @ (infl_uv * (Jc.T @ Jc) + infl_r * (Jr.T @ Jr)) @ A_inv
    if patterns.shape[1]:
        cov = cov + _bias_covariance(shifts)
    if not problem.cfg.fit_drag:
        i = problem.full.kappa
        cov = np.insert(np.insert(cov, i, 0.0, axis=0), i, 0.0, axis=1)
    return cov + lag_covariance(problem), s_uv_new, s_r_new


@dataclass(frozen=True)
class BounceFit:
    """The fitted bounce events of one throw.

    Attributes
    ----------
    t_s : ndarray (K,)
    xy_m : ndarray (K, 2)
        Floor contact points (under the centre).
    covariance : ndarray (K, 3, 3)
        Of (t, x, y) per bounce, from the image observations alone.
    frame : ndarray (K,)
        Nearest frame to each bounce.
    confidence : ndarray (K,)
    params : ndarray
        The full parameter vector (:attr:`layout`); ``param_cov`` its covariance.
    inliers : ndarray of bool (N,)
    sigma_px, sigma_r_px : float
        Per-frame centre / radius noise estimated from the inliers.
    drag_per_m : float
    release_t_s : float
    chi2 : float
    """

    t_s: NDArray[np.float64]
    xy_m: NDArray[np.float64]
    covariance: NDArray[np.float64]
    frame: NDArray[np.int64]
    confidence: NDArray[np.float64]
    params: NDArray[np.float64]
    param_cov: NDArray[np.float64]
    inliers: NDArray[np.bool_]
    sigma_px: float
    sigma_r_px: float
    drag_per_m: float
    release_t_s: float
    chi2: float
    notes: list[str] = field(default_factory=list)

    @property
    def layout(self) -> ParamLayout:
        """Layout of :attr:`params` and :attr:`param_cov`."""
        return ParamLayout(len(self.t_s))


def bounce_fit(problem: FitProblem, sol: Solution, kept: NDArray[np.bool_], confidence,
               notes: list[str], scale_confidence: bool = True) -> BounceFit:
    """The :class:`BounceFit` of a solution of ``problem`` (on its usable frames).

    ``kept`` (over the throw's frames) marks the usable ones; the confidence is scaled by
    the fraction of inliers unless ``scale_confidence`` is false (a refit keeps its own).
    """
    track, K = problem.track, problem.n_bounces
    inl = sol.inliers
    cov, s_uv, s_r = covariance(problem.on(track.subset(inl), sol.s_uv, sol.s_r), sol.params,
                                sol.result)
    ev, _, _, kap, _ = problem.full.unpack(sol.params)
    covs = np.array([cov[problem.full.event(k), problem.full.event(k)] for k in range(K)])
    frames = np.array([int(track.frame[np.argmin(np.abs(track.t_s - t))]) for t in ev[:, 0]])
    conf = np.asarray(confidence, dtype=float) * (inl.mean() if scale_confidence else 1.0)
    pre = inl & (track.t_s < ev[0, 0])
    release = float(track.t_s[pre][0]) if pre.any() else float("nan")
    full = np.zeros(len(kept), dtype=bool)
    full[kept] = inl
    return BounceFit(
        ev[:, 0].copy(), ev[:, 1:].copy(), covs, frames, conf, sol.params, cov, full, s_uv, s_r,
        kap, release, sol.chi2, notes,
    )
