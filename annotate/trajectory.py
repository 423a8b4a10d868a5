r"""The forward model of the bounce fit: parameters -> ball centre -> image, and its Jacobian.

Flight
------
A throw with bounces :math:`k = 1..K` at events :math:`(t_k, x_k, y_k)` has its ball centre
at :math:`\vec b_k = (x_k, y_k, D/2)` at each contact. Between two bounces the flight is fixed
by the two events (eq. 10, :func:`hitme.ballistics.flight_position`)

.. math::

    \vec x(t) = \vec b_k + (t - t_k)\,\vec v_0 - \tfrac{g}{2}(t - t_k)^2 \vec e_z
    + \kappa\,\vec\delta_k(t - t_k), \qquad
    \vec v_0 = \frac{\vec b_{k+1} - \vec b_k}{\tau_k} + \frac{g\tau_k}{2}\vec e_z,

where :math:`\vec\delta_k` is the first-order effect of quadratic air drag
(:math:`\ddot{\vec x} = -g\vec e_z - \kappa\lVert\dot{\vec x}\rVert\dot{\vec x}`) with both
ends held: :math:`\ddot{\vec\delta} = -\lVert\vec v\rVert\vec v`,
:math:`\vec\delta(0) = \vec\delta(\tau_k) = 0` (:func:`hitme.drag.drag_offsets`). With
:math:`\kappa = 0` this is eq. 10 exactly; the second-order term is
:math:`O((\kappa v \tau)^2)`, 0.2% of the drag effect for a 17 cm ball. Before the first
bounce and after the last the ball is a free arc from the bounce with its own incoming /
outgoing velocity (3 parameters each). The parameter vector is laid out by
:class:`annotate.layout.ParamLayout`.

Observation
-----------
Frame :math:`i` (timestamp = middle of its exposure :math:`e`) sees the mean over the
exposure of the image of the sphere (:meth:`hitme.camera.CameraModel.sphere_image`), its
radius scaled by the detector's own :math:`\rho`: Simpson's rule over the exposure, the
outline's shape at its middle (:func:`image_over_exposure`).
"""

# The module mirrors the equations above: K bounces, X points, J Jacobian (STYLE.md 6).
# ruff: noqa: N803, N806

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from annotate.fitconfig import FitConfig, check_exposure_samples
from annotate.layout import ParamLayout
from hitme.ballistics import E_Z
from hitme.camera import CameraModel
from hitme.drag import drag_offsets


def _pieces(params: NDArray[np.float64], layout: ParamLayout, t_s: NDArray[np.float64],
            cfg: FitConfig):
    """The throw cut into K + 1 pieces at the bounces, and the drag-free centre (eq. 10).

    Returns ``(seg, s, tau, c, v0, x)``: each sample's piece (0 the incoming arc, K the
    outgoing one) and time from its piece's start bounce, the flight times, the mean
    flight velocities, each piece's start velocity (K + 1, 3) and the drag-free centres.
    """
    ev, v_in, v_out, _, _ = layout.unpack(params)
    g, h = cfg.g, cfg.contact_height_m
    t = np.asarray(t_s, dtype=np.float64)
    K = len(ev)
    tb = ev[:, 0]
    B = np.column_stack([ev[:, 1], ev[:, 2], np.full(K, h)])
    # Piece p starts at bounce max(p - 1, 0); piece 0 runs backwards from bounce 1.
    seg = np.searchsorted(tb, t, side="right")
    s = t - tb[np.maximum(seg - 1, 0)]
    tau = np.diff(tb)
    c = (B[1:] - B[:-1]) / tau[:, None] if K > 1 else np.zeros((0, 3))
    v0 = np.vstack([v_in, c + 0.5 * g * tau[:, None] * E_Z, v_out])
    b0 = np.vstack([B[:1], B])  # (K + 1, 3)
    x = b0[seg] + s[:, None] * v0[seg] - 0.5 * g * s[:, None] ** 2 * E_Z
    return seg, s, tau, c, v0, x


def _drag_term(seg, s, tau, v0, g: float):
    """The drag displacement per unit kappa at the samples, and its derivative by time.

    :func:`hitme.drag.drag_offsets` on the throw's pieces: the flights between bounces hold
    both ends, the two free arcs reach as far as the samples do. Returns ``(W, V)``, each
    ``(M, 3)``.
    """
    K = len(v0) - 1
    # Length of each piece: flights tau; the arcs as far as the samples reach.
    L = np.empty(K + 1)
    L[1:K] = tau
    pre, post = seg == 0, seg == K
    L[0] = min(s[pre].min(), -1e-6) if pre.any() else -1e-6
    L[K] = max(s[post].max(), 1e-6) if post.any() else 1e-6
    held = np.zeros(K + 1, dtype=bool)
    held[1:K] = True
    return drag_offsets(v0, L, held, seg, s, g)


def trajectory(
    params: NDArray[np.float64], layout: ParamLayout, t_s: NDArray[np.float64], cfg: FitConfig,
    kappa: float | None = None,
) -> NDArray[np.float64]:
    """Ball centre (M, 3) in G at times ``t_s`` (M,) for the full parameter vector of a throw.

    The throw is cut into K + 1 pieces: the incoming arc (before bounce 1), K - 1 flights
    between bounces (eq. 10 plus the drag term with both ends held) and the outgoing arc.
    ``kappa`` overrides the vector's drag constant.

    Examples
    --------
    Two bounces 1 s and 2 m apart, drag off: the apex is g/8 above the contact height.

    >>> p = np.array([0.0, 0, 0, 1.0, 2, 0, 0, 0, -4, 0, 0, 4, 0, 1])
    >>> x = trajectory(p, ParamLayout(2), np.array([0.5]), FitConfig(fit_drag=False))
    >>> [round(float(c), 5) for c in x[0]]
    [1.0, 0.0, 1.31125]
    """
    kap = float(params[layout.kappa]) if kappa is None else kappa
    seg, s, tau, _, v0, x = _pieces(params, layout, t_s, cfg)
    if kap == 0.0:
        return x
    return x + kap * _drag_term(seg, s, tau, v0, cfg.g)[0]


def trajectory_jacobian(
    params: NDArray[np.float64], layout: ParamLayout, t_s: NDArray[np.float64], cfg: FitConfig,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Centres (M, 3) and their derivatives (M, 3, P) with respect to the full parameters.

    The drag-free part is differentiated exactly; the drag term contributes its derivative
    with respect to kappa (exact) and to the bounce times through the arc's own time (the
    change of the drag term with the other parameters is O(kappa) and left out: it moves
    only the convergence path, not the residuals, which are always exact).
    """
    kap = float(params[layout.kappa])
    g = cfg.g
    K = layout.n_bounces
    seg, s, tau, c, v0, x = _pieces(params, layout, t_s, cfg)
    Wi, Vi = _drag_term(seg, s, tau, v0, g)
    x = x + kap * Wi
    J = np.zeros((len(s), 3, layout.size))
    rows = np.arange(len(s))
    vel = v0[seg] - g * s[:, None] * E_Z + kap * Vi  # dX/ds
    for piece in np.unique(seg):
        m = rows[seg == piece]
        sm = s[m][:, None]
        if piece == 0 or piece == K:
            # A free arc moves with its bounce (t, x, y) and its own velocity.
            it, ix, iy = layout.event_indices(0 if piece == 0 else K - 1)
            J[m, :, it] = -vel[m]
            J[m, 0, ix] = 1.0
            J[m, 1, iy] = 1.0
            col = layout.v_in.start if piece == 0 else layout.v_out.start
            for d in range(3):
                J[m, d, col + d] = sm[:, 0]
        else:
            # A flight between bounces ka and kb = ka + 1 (eq. 10: v0 depends on both).
            ka = piece - 1
            ta_i, xa_i, ya_i = layout.event_indices(ka)
            tb_i, xb_i, yb_i = layout.event_indices(ka + 1)
            ta = tau[ka]
            dv0_dtau = -c[ka] / ta + 0.5 * g * E_Z
            J[m, :, ta_i] = -vel[m] - sm * dv0_dtau
            J[m, :, tb_i] = sm * dv0_dtau
            w1 = (sm / ta)[:, 0]
            J[m, 0, xa_i] = 1.0 - w1
            J[m, 1, ya_i] = 1.0 - w1
            J[m, 0, xb_i] = w1
            J[m, 1, yb_i] = w1
    J[:, :, layout.kappa] = Wi
    return x, J


def velocity_at(params: NDArray[np.float64], layout: ParamLayout, t: float,
                cfg: FitConfig) -> NDArray[np.float64]:
    """The centre's velocity (3,) at time ``t`` (central difference of 10 µs)."""
    h = 1e-5
    x = trajectory(params, layout, np.array([t - h, t + h]), cfg)
    return (x[1] - x[0]) / (2 * h)


def exposure_weights(S: int) -> NDArray[np.float64]:
    """Composite Simpson weights (S,) of S (odd) equally spaced instants over an exposure,
    its ends included, summing to 1.

    The mean over the exposure of a smooth image path is exact to its third derivative; equal
    weights count the ends' curvature twice (the mean of a quadratic over [-1/2, 1/2] is its
    centre plus f''/24; three equal weights give f''/12).

    Examples
    --------
    >>> (exposure_weights(3) * 6).tolist(), (exposure_weights(5) * 12).tolist()
    ([1.0, 4.0, 1.0], [1.0, 4.0, 2.0, 4.0, 1.0])
    """
    if check_exposure_samples(S) == 1:
        return np.ones(1)
    w = np.where(np.arange(S) % 2 == 1, 4.0, 2.0)
    w[[0, -1]] = 1.0
    return w / w.sum()


def _exposure_times(t_s: NDArray[np.float64], cfg: FitConfig) -> tuple[NDArray, int]:
    """The instants (N * S,) over each frame's exposure at which the image is averaged; S is
    odd, so that the middle one is the frame's time."""
    S = cfg.exposure_samples if cfg.exposure_s > 0 else 1
    off = cfg.exposure_s * (np.linspace(-0.5, 0.5, S) if S > 1 else np.zeros(1))
    return (np.asarray(t_s)[:, None] + off[None, :]).ravel(), S


def _outline_sample(X: NDArray[np.float64], S: int) -> NDArray[np.float64]:
    """The middle exposure instant's centres (N, 3) of the samples ``X`` (N * S, 3)."""
    return X.reshape(-1, S, 3)[:, S // 2]


def _over_exposure(at_middle: NDArray[np.float64], projected: NDArray[np.float64],
                   ) -> NDArray[np.float64]:
    """``at_middle`` (N, ...), a value of the outline at each exposure's middle instant,
    moved by the centre's projection ``projected`` (N, S, ...) from that instant to its mean
    over the exposure (:func:`exposure_weights`): the image's centres, or their Jacobian."""
    S = projected.shape[1]
    return at_middle - projected[:, S // 2] + np.tensordot(exposure_weights(S), projected,
                                                           axes=(0, 1))


def image_over_exposure(X: NDArray[np.float64], S: int, camera: CameraModel,
                        radius_m: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The mean image over each frame's exposure of spheres at the samples ``X`` (N * S, 3):
    centres (N, 2) and radii (N,).

    The projected centre is averaged over the exposure's S instants
    (:func:`exposure_weights`); the outline's shape (the centroid's offset from that
    projection, and the radius) is taken at the middle one
    (:meth:`hitme.camera.CameraModel.sphere_image`, 12 rays a sphere, the costly part). The
    shape changes over an exposure to first order symmetrically about the middle: for a ball
    at 8 m/s over 1/60 s, 1.5-3 m from the action camera's lens, three instants are within
    0.0065 px (99 % of the balls within 0.0013 px) and 5e-4 of the radius of the full model
    averaged over a continuous exposure (8 draws of 2,000 balls;
    ``tests/test_annotate_trajectory.py`` checks one).
    """
    mid = _outline_sample(X, S)
    uv, r = camera.sphere_image(mid, radius_m)
    if S == 1:
        return uv, r
    return _over_exposure(uv, camera.project(X).reshape(-1, S, 2)), r


def predict(params: NDArray[np.float64], layout: ParamLayout, t_s: NDArray[np.float64],
            camera: CameraModel, cfg: FitConfig, kappa: float | None = None):
    """Predicted image centres (N, 2) and radii (N,), averaged over each frame's exposure
    (:func:`image_over_exposure`)."""
    tt, S = _exposure_times(t_s, cfg)
    X = trajectory(params, layout, tt, cfg, kappa)
    uv, r = image_over_exposure(X, S, camera, cfg.contact_height_m)
    return uv, float(params[layout.rho]) * r


def predict_jacobian(params: NDArray[np.float64], layout: ParamLayout,
                     t_s: NDArray[np.float64], camera: CameraModel, cfg: FitConfig):
    """Predicted centres (N, 2), radii (N,) and their Jacobians (N, 2, P), (N, P).

    The derivatives of :func:`image_over_exposure` by the 3D centres come from
    :meth:`hitme.camera.CameraModel.sphere_image_jacobian` (the outline, at the middle
    instant) and :meth:`~hitme.camera.CameraModel.project_with_point_jacobian` (the centre,
    at every instant); the rest is the chain rule.
    """
    tt, S = _exposure_times(t_s, cfg)
    X, JX = trajectory_jacobian(params, layout, tt, cfg)
    mid, Jmid = _outline_sample(X, S), JX.reshape(-1, S, 3, layout.size)[:, S // 2]
    uv, r, duv, dr = camera.sphere_image_jacobian(mid, cfg.contact_height_m)
    Juv = duv @ Jmid
    if S > 1:
        p, dp = camera.project_with_point_jacobian(X)
        uv = _over_exposure(uv, p.reshape(-1, S, 2))
        Juv = _over_exposure(Juv, (dp @ JX).reshape(-1, S, 2, layout.size))
    rho = float(params[layout.rho])
    Jr = rho * (dr[:, None, :] @ Jmid)[:, 0]
    Jr[:, layout.rho] = r
    return uv, rho * r, Juv, Jr
