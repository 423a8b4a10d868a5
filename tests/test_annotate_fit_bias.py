"""The bias allowances of the bounce fit's covariance (annotate.fit.bias_patterns,
_bias_covariance, white_inflation) on synthetic observations with known biases."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from annotate_synth import drag_throw, observe, tilted_camera

from annotate.fit import (
    FitProblem,
    _bias_covariance,
    bias_patterns,
    correlation_inflation,
    lag_covariance,
    white_inflation,
)
from annotate.fitconfig import FitConfig
from annotate.throws import Track

S_UV, S_R = 0.2, 0.25


@pytest.fixture(scope="module")
def exact_fit():
    """A three-bounce throw seen without noise, solved by plain least squares."""
    cam = tilted_camera()
    events, pos, t_end = drag_throw(np.random.default_rng(11), n_bounces=3)
    track = observe(cam, pos, t_end, np.random.default_rng(0), sigma_px=0.0, sigma_r=0.0,
                    exposure=0.0)
    cfg = replace(FitConfig(exposure_s=0.0).without_allowances(), local_radius_bias=0.01)
    problem = FitProblem(track, cam, cfg, 3, S_UV, S_R)
    lay = problem.full
    p0 = lay.pack(events, np.zeros(3), np.zeros(3), 0.02, 1.0)
    p, _ = problem.solve(p0, "linear")
    p, _ = problem.solve(p, "linear")
    return problem, p


def test_contact_radius_bias_moves_the_events_as_its_covariance_says(exact_fit):
    """Each contact's radius a fraction s too large over its low frames moves the fitted
    events by (J^T J)^-1 J^T b, b its whitened pattern; the covariance's bias term is the sum
    of those moves' outer products."""
    problem, p = exact_fit
    x = problem.free.from_full(p)
    J = problem.jacobian(x)
    P = bias_patterns(problem, p, S_UV, S_R)
    assert P.shape[1] == 3  # one radius pattern per contact, nothing else at size 0
    B = np.linalg.lstsq(J, P, rcond=None)[0]
    _, r = problem.predict(p)
    moves = []
    for m in range(3):
        shape = P[2 * len(r):, m] * S_R / r  # the pattern's own ratio, 0.01 on its frames
        assert set(np.round(shape, 6)) == {0.0, 0.01}
        tr = problem.track
        biased = Track(tr.t_s, tr.uv_px, tr.r_px + shape * r, tr.frame)
        q, _ = problem.on(biased).solve(p, "linear")
        moves.append(problem.free.from_full(q) - x)
        ev = problem.full.events
        np.testing.assert_allclose(moves[-1][ev], B[ev, m], rtol=0.05,
                                   atol=0.02 * np.abs(B[ev, m]).max())
    C = _bias_covariance(B)
    ours = np.sum(np.square(moves), axis=0)
    t = problem.full.times
    np.testing.assert_allclose(np.diag(C)[t], ours[t], rtol=0.1)


def test_inflation_does_not_count_a_modelled_bias_twice(exact_fit):
    """White residuals plus what the fit leaves of a large height-growing centroid bias:
    the plain batch means call it strongly correlated noise; with the bias pattern taken out
    (the covariance carries it by its own term) the inflation is that of white noise."""
    problem, p = exact_fit

    prob = replace(problem, cfg=replace(problem.cfg, detector_bias_px=0.3, height_bias_px=0.3,
                                        local_radius_bias=0.0))
    x = prob.free.from_full(p)
    J = prob.jacobian(x)
    P = bias_patterns(prob, p, S_UV, S_R)
    n = len(prob.track.t_s)
    H = J @ np.linalg.pinv(J)
    rng = np.random.default_rng(4)
    white = [], []
    for _ in range(20):
        w = rng.normal(size=3 * n)
        e = (np.eye(3 * n) - H) @ (w + 8.0 * P[:, 2])  # u, growing with height, 2.4 px rms
        white[0].append(correlation_inflation(e[: 2 * n].reshape(n, 2)))
        white[1].append(white_inflation(J, P, e, n)[0])
    plain, projected = np.mean(white[0]), np.mean(white[1])
    assert plain > 2.0, plain
    assert projected < 1.3, projected
    # And on white residuals alone the projection changes little.
    e = (np.eye(3 * n) - H) @ rng.normal(size=3 * n)
    assert abs(white_inflation(J, P, e, n)[0] - correlation_inflation(e[: 2 * n].reshape(n, 2))) < 0.3


def test_sizes_zero_leave_no_pattern(exact_fit):
    problem, p = exact_fit

    none = replace(problem, cfg=replace(problem.cfg, local_radius_bias=0.0))
    assert bias_patterns(none, p, S_UV, S_R).shape == (3 * len(problem.track.t_s), 0)
    both = replace(problem, cfg=replace(problem.cfg, detector_bias_px=0.2, height_bias_px=0.1,
                                        local_bias_px=0.1,
                                        radius_bias=0.01, detection_lag_s=1e-3))
    # 2 x (constant, height, 3 contacts) centre patterns, 1 height + 3 contacts for the
    # radius; the lag is no pattern (lag_covariance)
    assert bias_patterns(both, p, S_UV, S_R).shape[1] == 10 + 4


def test_detection_lag_moves_every_bounce_time_by_the_lag(exact_fit):
    """Detections that show the ball 0.5 ms late: observations that late are the track
    translated in time, which a refit follows exactly (every bounce time 0.5 ms later, the
    floor points unmoved, nothing left in the residuals), so the covariance's term is
    lag^2 on the bounce times alone; on each one's own (the measured errors of a throw's
    bounce times are uncorrelated, :func:`annotate.fit.lag_covariance`), not shared."""
    problem, p = exact_fit
    lag = 5e-4
    prob = replace(problem, cfg=replace(problem.cfg, local_radius_bias=0.0, detection_lag_s=lag))
    lay = prob.full
    tr = prob.track
    q, res = prob.on(replace(tr, t_s=tr.t_s + lag)).solve(p, "linear")
    np.testing.assert_allclose(q[lay.times] - p[lay.times], lag, rtol=1e-3)
    xy = np.array([(q - p)[lay.event(k)][1:] for k in range(3)])
    assert np.abs(xy).max() < 1e-6  # m
    _, res0 = prob.solve(p, "linear")
    # The fit as good as undelayed, to the solver's own stopping tolerance (ftol 1e-5: the
    # two solves start at different distances from their optimum).
    assert res.cost == pytest.approx(res0.cost, rel=2e-5)
    C = lag_covariance(prob)
    t = np.arange(lay.size)[lay.times]
    np.testing.assert_allclose(np.diag(C)[t], lag**2)
    assert np.count_nonzero(C) == lay.n_bounces  # no covariance between the bounces
    assert not lag_covariance(replace(prob, cfg=replace(prob.cfg, detection_lag_s=0.0))).any()


def _lit(problem, shade):
    """``problem`` on its track with every detection's shading gradient ``shade`` (2,) (None:
    a track without them), only the throw-wide constant allowances on."""
    tr = problem.track
    grad = None if shade is None else np.tile(np.asarray(shade, float), (len(tr.t_s), 1))
    cfg = replace(problem.cfg, local_radius_bias=0.0, detector_bias_px=0.3, lit_bias_px=0.3,
                  trail_bias_px=0.0, saturation_bias_px=0.0, lit_scatter_px=0.0,
                  across_lit_bias_px=0.14)
    return replace(problem, track=Track(tr.t_s, tr.uv_px, tr.r_px, tr.frame, grad), cfg=cfg)


def test_constant_allowance_lies_along_the_lit_side(exact_fit):
    """With shading gradients the throw-wide constant is two patterns, lit_bias_px along the
    throw's lit direction and across_lit_bias_px across it, so its covariance is
    ``a^2 b_L b_L^T + c^2 b_P b_P^T`` with b_L, b_P the fit's responses to a unit constant
    along those directions; lit from +u that is a^2 on u's response and c^2 on v's, lit
    from +v (90 degrees on) the two swap, and a direction between them mixes them."""
    problem, p = exact_fit
    x = problem.free.from_full(p)
    J = problem.jacobian(x)
    n = len(problem.track.t_s)
    unit = np.zeros((3 * n, 2))
    unit[0:2 * n:2, 0] = 1.0 / S_UV
    unit[1:2 * n:2, 1] = 1.0 / S_UV
    Bu, Bv = np.linalg.lstsq(J, unit, rcond=None)[0].T
    a, c = 0.3, 0.14

    def cov(shade):
        prob = _lit(problem, shade)
        P = bias_patterns(prob, p, S_UV, S_R)
        assert P.shape[1] == 2
        return _bias_covariance(np.linalg.lstsq(J, P, rcond=None)[0])

    scale = np.abs(np.outer(Bu, Bu)).max()
    lit_u = cov([0.4, 0.0])
    np.testing.assert_allclose(lit_u, a**2 * np.outer(Bu, Bu) + c**2 * np.outer(Bv, Bv),
                               atol=1e-9 * scale)
    np.testing.assert_allclose(cov([0.0, 0.25]), a**2 * np.outer(Bv, Bv) + c**2 * np.outer(Bu, Bu),
                               atol=1e-9 * scale)
    # Lit from -u: the same allowance (a bias's sign does not enter its covariance).
    np.testing.assert_allclose(cov([-0.1, 0.0]), lit_u, atol=1e-9 * scale)
    th = np.deg2rad(30.0)
    bl = np.cos(th) * Bu + np.sin(th) * Bv
    bp = -np.sin(th) * Bu + np.cos(th) * Bv
    np.testing.assert_allclose(cov([0.2 * np.cos(th), 0.2 * np.sin(th)]),
                               a**2 * np.outer(bl, bl) + c**2 * np.outer(bp, bp),
                               atol=1e-9 * scale)
    # The events' x and y: lit from +u, sigma_x takes a's share and sigma_y c's.
    ev = problem.full.event(0)
    iso = 0.3**2 * (np.outer(Bu, Bu) + np.outer(Bv, Bv))
    assert lit_u[ev, ev][1, 1] < iso[ev, ev][1, 1] and lit_u[ev, ev][2, 2] < iso[ev, ev][2, 2]


def test_lit_pattern_takes_the_throws_own_allowance(exact_fit):
    """With the default sizes the pattern along the lit side is lit_allowance(track) (the
    shading's pull, the codec's trailing against the throw's motion, the clipping), in px
    on every centre row, along the session's lit direction."""
    from annotate.allowances import lit_allowance

    problem, p = exact_fit
    tr = problem.track
    n = len(tr.t_s)
    for lit in ([0.6, 0.8], [-0.6, -0.8]):
        track = replace(tr, lit_uv=np.array(lit), saturated=np.full(n, 0.3))
        cfg = replace(FitConfig(), local_radius_bias=0.0, height_bias_px=0.0,
                      local_bias_px=0.0, radius_bias=0.0, across_lit_bias_px=0.0)
        prob = replace(problem, track=track, cfg=cfg)
        P = bias_patterns(prob, p, S_UV, S_R)
        assert P.shape[1] == 1
        size = lit_allowance(track, cfg)
        np.testing.assert_allclose(P[0:2 * n:2, 0], size * lit[0] / S_UV)
        np.testing.assert_allclose(P[1:2 * n:2, 0], size * lit[1] / S_UV)
        np.testing.assert_array_equal(P[2 * n:, 0], 0.0)
    # The two directions differ by the trailing's sign against the throw's motion: lit on
    # the side the ball moves toward, the trailing takes back part of the shading's pull.
    a = [lit_allowance(replace(tr, lit_uv=np.array(v), saturated=np.full(n, 0.3)), cfg)
         for v in ([0.6, 0.8], [-0.6, -0.8])]
    ahead = float(np.array([0.6, 0.8]) @ tr.motion_direction()) > 0
    assert (a[0] < a[1]) == ahead and abs(a[0] - a[1]) > 0.02


def test_track_without_shading_keeps_the_isotropic_allowance(exact_fit):
    """A track without shading gradients (None, or NaN for every detection: no model fit)
    gets detector_bias_px in u and in v, as before the gradients were carried."""
    problem, p = exact_fit
    n = len(problem.track.t_s)
    for prob in (_lit(problem, None), _lit(problem, [np.nan, np.nan])):
        assert prob.track.lit_direction() is None
        P = bias_patterns(prob, p, S_UV, S_R)
        expected = np.zeros((3 * n, 2))
        expected[0:2 * n:2, 0] = expected[1:2 * n:2, 1] = 0.3 / S_UV
        np.testing.assert_array_equal(P, expected)


def test_track_lit_direction_and_its_shading_carried():
    """The mean of the detections' finite gradients, normalised, unless the track carries the
    session's; subset and shifted_rows carry both; a mean of zero has no direction."""
    t = np.arange(4) / 30.0
    uv = np.column_stack([np.full(4, 10.0), np.linspace(0, 1080, 4)])
    shade = np.array([[0.3, 0.4], [np.nan, np.nan], [0.3, 0.4], [0.0, 0.0]])
    tr = Track(t, uv, np.full(4, 9.0), np.arange(4), shade)
    np.testing.assert_allclose(tr.lit_direction(), [0.6, 0.8])
    np.testing.assert_array_equal(tr.subset([0, 3]).shade, shade[[0, 3]])
    np.testing.assert_array_equal(tr.shifted_rows(0.02, 1080).shade, shade)
    assert tr.subset([3]).lit_direction() is None
    session = replace(tr, lit_uv=np.array([0.0, -1.0]))
    for t2 in (session, session.subset([3]), session.shifted_rows(0.02, 1080)):
        np.testing.assert_array_equal(t2.lit_direction(), [0.0, -1.0])
    assert Track(t, uv, np.full(4, 9.0), np.arange(4)).shifted_rows(0.02, 1080).shade is None
    with pytest.raises(ValueError, match="shade"):
        Track(t, uv, np.full(4, 9.0), np.arange(4), shade[:3])
    with pytest.raises(ValueError, match="lit_uv"):
        Track(t, uv, np.full(4, 9.0), np.arange(4), shade, np.ones(3))
    with pytest.raises(ValueError, match="unit"):  # it would resize the lit allowance
        Track(t, uv, np.full(4, 9.0), np.arange(4), shade, np.array([0.6, 0.6]))
    sat = np.array([0.1, np.nan, 0.3, 0.0])
    tr = Track(t, uv, np.full(4, 9.0), np.arange(4), shade, saturated=sat)
    np.testing.assert_array_equal(tr.subset([0, 2]).saturated, sat[[0, 2]])
    np.testing.assert_array_equal(tr.shifted_rows(0.02, 1080).saturated, sat)
    with pytest.raises(ValueError, match="saturated"):
        Track(t, uv, np.full(4, 9.0), np.arange(4), shade, saturated=sat[:3])


def test_split_throws_carries_the_shading_and_the_sessions_lit_direction():
    """Each throw gets its detections' gradients and saturated shares and the lit direction
    of all of them: a throw whose own gradients are weak and point elsewhere takes the
    session's."""
    from annotate.ball import BallObservation
    from annotate.throws import split_throws

    def throw(t0, su, sv):
        return [BallObservation(i, t0 + i / 30.0, 5.0 * i, 100.0, 9.0, 0.0, 250.0, 1.0, 50.0,
                                shade_u=su, shade_v=sv, saturated=t0 + i / 100)
                for i in range(12)]

    obs = throw(0.0, 0.0, 0.3) + throw(2.0, 0.02, -0.01)
    obs[3] = replace(obs[3], shade_u=float("nan"), shade_v=float("nan"))
    strong, weak = split_throws(obs, 0.2)
    assert strong.shade.shape == (12, 2)
    np.testing.assert_allclose(weak.saturated, 2.0 + np.arange(12) / 100)
    np.testing.assert_allclose(weak.shade[0], [0.02, -0.01])
    assert np.isnan(strong.shade[3]).all()
    # The session's mean over its 23 finite gradients, normalised.
    mean = np.array([12 * 0.02, 11 * 0.3 - 12 * 0.01]) / 23
    np.testing.assert_allclose(strong.lit_direction(), mean / np.hypot(*mean), rtol=1e-12)
    np.testing.assert_array_equal(weak.lit_direction(), strong.lit_direction())
    np.testing.assert_allclose(replace(weak, lit_uv=None).lit_direction(),
                               np.array([2, -1]) / np.sqrt(5))


def test_without_allowances_leaves_no_bias_pattern_and_no_delay(exact_fit):
    """Every allowance is in ``ALLOWANCES``: with them all 0 the fit's covariance has no bias
    pattern and no delay term left (an allowance added to the fit but not to the list would
    stay on in every white-noise Monte-Carlo check)."""
    from annotate.fitconfig import ALLOWANCES

    problem, p = exact_fit
    white = replace(problem, cfg=problem.cfg.without_allowances())
    assert bias_patterns(white, p, S_UV, S_R).shape[1] == 0
    assert not lag_covariance(white).any()
    assert all(getattr(white.cfg, name) == 0.0 for name in ALLOWANCES)
    assert all(getattr(FitConfig(), name) > 0.0 for name in ALLOWANCES)
