"""The fitted image model of the ball (annotate.ballfit): its Jacobian, exact recovery on the
model's own image, and the centre of a blurred, shaded ball through H.264 against the soft
mask's moments."""

from __future__ import annotations

import dataclasses

import numpy as np

from annotate import ballfit
from annotate.ball import BallConfig, BallDetector
from annotate.video import read_frames
from hitme.video import write_video
from tests.test_annotate_ball import PAPER, YELLOW, H, W, _blurred_over_lines

Q = np.array([31.3, 28.7, 10.5, 6.0, -2.5])
LIN = np.array([1.5, 60.0, 8.0, -5.0, -20.0, -15.0, 3.0])


def _grid(h=30, w=32):
    jj, ii = np.mgrid[0:h, 0:w]
    return 2.0 * ii.ravel() + 0.5, 2.0 * jj.ravel() + 0.5


def test_jacobian_matches_finite_differences():
    pu, pv = _grid()
    model, jac = ballfit.model_and_jacobian(pu, pv, Q, LIN, 1.75, 7)
    theta = np.concatenate([Q, LIN])
    for j in range(theta.size):
        h = 1e-5 * max(1.0, abs(theta[j]))
        tp, tm = theta.copy(), theta.copy()
        tp[j] += h
        tm[j] -= h
        fp = ballfit.model_and_jacobian(pu, pv, tp[:5], tp[5:], 1.75, 7)[0]
        fm = ballfit.model_and_jacobian(pu, pv, tm[:5], tm[5:], 1.75, 7)[0]
        num = (fp - fm) / (2 * h)
        assert np.max(np.abs(num - jac[:, j])) < 1e-5 * max(1.0, np.max(np.abs(num))), j
    assert np.allclose(ballfit.shading_basis(pu, pv, Q, 1.75, 7), jac[:, 5:])
    assert np.allclose(model, jac[:, 5:] @ LIN)


def _reference_model(pu, pv, q, lin, sigma, n):
    """The module docstring's model written out instant by instant (complex-safe: the
    complex step below differentiates it), with the implementation's 1e-9 px added to the
    distance from the centre (its derivative is finite there)."""
    cu, cv, r, du, dv = q
    b0, a = lin[0], lin[1:]
    total = 0.0
    for k in range(1, n + 1):
        tau = (k - 0.5) / n - 0.5
        wx, wy = pu - cu - tau * du, pv - cv - tau * dv
        edge = 1.0 / (1.0 + np.exp(-ballfit.EDGE_LOGISTIC * (r - np.sqrt(wx * wx + wy * wy) - 1e-9)
                                   / sigma))
        X, Y = wx / r, wy / r
        total = total + edge * (a[0] + a[1] * X + a[2] * Y + a[3] * X * X + a[4] * Y * Y
                                + a[5] * X * Y)
    return b0 + total / n


def _reference_jacobian(pu, pv, q, lin, sigma, n):
    """d(model)/d(q, lin) by the complex step (exact to rounding, no finite difference)."""
    theta = np.concatenate([q, lin]).astype(complex)
    cols = []
    for j in range(theta.size):
        t = theta.copy()
        t[j] += 1e-30j
        cols.append(_reference_model(pu, pv, t[:5], t[5:], sigma, n).imag / 1e-30)
    return np.column_stack(cols)


def test_shared_evaluation_equals_the_reference_formula():
    """The model and Jacobian evaluated from one set of shared terms equal the docstring's
    formula and its exact derivative, for every instant count the fit uses."""
    pu, pv = _grid()
    for n in (3, 7, 12):
        model, jac = ballfit.model_and_jacobian(pu, pv, Q, LIN, 1.75, n)
        np.testing.assert_allclose(model, _reference_model(pu, pv, Q, LIN, 1.75, n),
                                   rtol=1e-12, atol=1e-11)
        ref = _reference_jacobian(pu, pv, Q, LIN, 1.75, n)
        np.testing.assert_allclose(jac, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())
        # (to 1e-9: before the shared terms, the basis did without the 1e-9 px)
        np.testing.assert_allclose(ballfit.shading_basis(pu, pv, Q, 1.75, n), ref[:, 5:],
                                   rtol=0, atol=1e-9)


def test_one_step_fit_equals_the_reference_step():
    """fit_disc = the linear parameters' SVD least squares at the start, then one damped
    Gauss-Newton step with the exact Jacobian, on the checkerboard samples within the band
    (written out here from the docstrings), to 1e-9 px, on a noisy model image."""
    h, w = 30, 32
    pu, pv = _grid(h, w)
    n = ballfit.n_instants(float(np.hypot(Q[3], Q[4])))
    rng = np.random.default_rng(3)
    image = ballfit.model_and_jacobian(pu, pv, Q, LIN, 1.75, n)[0] + rng.normal(0, 2, pu.size)
    start = np.array([Q[0] + 0.4, Q[1] - 0.45, Q[2] * 0.96, Q[3] * 0.8, Q[4] * 1.2])
    # The samples: i + j even, within the band about the start's blur segment.
    jj, ii = np.divmod(np.arange(h * w), w)
    ax, ay = pu - start[0], pv - start[1]
    t = np.clip((ax * start[3] + ay * start[4]) / (start[3] ** 2 + start[4] ** 2), -0.5, 0.5)
    dist = np.hypot(ax - t * start[3], ay - t * start[4])
    keep = ((ii + jj) % 2 == 0) & (dist - start[2] < ballfit.BAND_SIGMAS * 1.75 + 2.0)
    su, sv, s = pu[keep], pv[keep], image[keep]
    basis = _reference_jacobian(su, sv, start, LIN, 1.75, n)[:, 5:]
    lin = np.linalg.lstsq(basis, s, rcond=None)[0]
    jac = _reference_jacobian(su, sv, start, lin, 1.75, n)
    res = s - _reference_model(su, sv, start, lin, 1.75, n)
    jtj = jac.T @ jac
    jtj[np.diag_indices(12)] *= 1.0 + 1e-6
    step = np.linalg.solve(jtj, jac.T @ res)
    q = start + np.clip(step[:5], -3.0, 3.0)
    fit = ballfit.fit_disc(image.reshape(h, w), (0.5, 0.5), tuple(start))
    assert fit.ok
    np.testing.assert_allclose([fit.u_px, fit.v_px, fit.radius_px, fit.blur_u_px,
                                fit.blur_v_px], q, rtol=0, atol=1e-9)
    assert abs(fit.rms - np.sqrt(np.mean(res ** 2))) < 1e-9


def test_shading_gradient_is_the_fitted_a1_a2_over_a0():
    """On the model's own image the fitted shading's gradient is the image's (a1, a2) / a0;
    a failed fit has none."""
    pu, pv = _grid()
    n = ballfit.n_instants(float(np.hypot(Q[3], Q[4])))
    image = ballfit.model_and_jacobian(pu, pv, Q, LIN, ballfit.EDGE_SIGMA_PX, n)[0]
    start = (Q[0] + 0.4, Q[1] - 0.45, Q[2] * 0.96, Q[3] * 0.8, Q[4] * 1.2)
    fit = ballfit.fit_disc(image.reshape(30, 32), (0.5, 0.5), start, iters=6)
    np.testing.assert_allclose([fit.shade_u, fit.shade_v], LIN[2:4] / LIN[1], atol=1e-4)
    empty = ballfit.fit_disc(np.zeros((3, 3)), (0.5, 0.5), start)
    assert not empty.ok and np.isnan(empty.shade_u) and np.isnan(empty.shade_v)


def test_recovers_the_model_image_from_the_moments_start():
    """On the model's own image the fit lands on the truth from a start 0.6 px and 4 % off."""
    pu, pv = _grid()
    n = ballfit.n_instants(float(np.hypot(Q[3], Q[4])))
    image = ballfit.model_and_jacobian(pu, pv, Q, LIN, ballfit.EDGE_SIGMA_PX, n)[0]
    start = (Q[0] + 0.4, Q[1] - 0.45, Q[2] * 0.96, Q[3] * 0.8, Q[4] * 1.2)
    fit = ballfit.fit_disc(image.reshape(30, 32), (0.5, 0.5), start, iters=6)
    assert fit.ok
    assert abs(fit.u_px - Q[0]) < 2e-3 and abs(fit.v_px - Q[1]) < 2e-3
    assert abs(fit.radius_px - Q[2]) < 2e-3


def _shaded_blurred(cx, cy, r, length, angle, n=9, ss=4, light=(0.3, -0.4, 1.0)):
    """A ball lit from one side (Lambertian with ambient, as the simulator draws it; ``light``
    toward the light in image u, v and toward the camera) blurred over ``length`` px, on the
    module's paper (BGR uint8)."""
    d = np.array([np.cos(angle), np.sin(angle)])
    light = np.asarray(light, float) / np.linalg.norm(light)
    yy, xx = (np.mgrid[0:H * ss, 0:W * ss] + 0.5) / ss - 0.5
    col = np.zeros((H * ss, W * ss, 3))
    a = np.zeros((H * ss, W * ss))
    for s in np.linspace(-length / 2, length / 2, n):
        X, Y = (xx - cx - d[0] * s) / r, (yy - cy - d[1] * s) / r
        inside = X * X + Y * Y < 1
        nz = np.sqrt(np.clip(1 - X * X - Y * Y, 0, None))
        k = 0.35 + 0.65 * np.clip(X * light[0] + Y * light[1] + nz * light[2], 0, None)
        col += (inside * k)[..., None] * np.asarray(YELLOW, float) / n
        a += inside / n
    img = col + (1 - a[..., None]) * PAPER
    img = img.reshape(H, ss, W, ss, 3).mean(axis=(1, 3))
    return np.round(img).astype(np.uint8)


def _centre_errors(make, fit_model, crf=23):
    err = []
    for k, off in enumerate(np.linspace(0.0, 12.0, 7)):
        cx, cy = 80.3 + off, 60.2 + 0.6 * off
        img, floor = make(cx, cy)
        import tempfile
        from pathlib import Path
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / f"b{k}.mp4"
            write_video(path, [floor, img], np.arange(2) / 30, crf=crf)
            det = BallDetector(dataclasses.replace(BallConfig(), fit_model=fit_model))
            obs = [det.detect(f) for f in read_frames(path)][-1]
        err.append([obs.u_px - cx, obs.v_px - cy, obs.radius_px])
    return np.array(err)


def test_shaded_blurred_ball_through_h264():
    """A 20 px motion-blurred, Lambert-shaded ball (radius 10.5 px) at CRF 23: the soft mask's
    moments are pulled 0.61 px rms toward the lit side, the fitted model's centre is 0.26 px
    rms off (its quadratic shading does not follow the Lambertian's clipped crescent on the
    dark side). The radius stays the moments' (annotate.ball._model_fitted says why)."""
    def make(cx, cy):
        return _shaded_blurred(cx, cy, 10.5, 20.0, 0.8), np.full((H, W, 3), PAPER, np.uint8)
    moments = _centre_errors(make, False)
    fitted = _centre_errors(make, True)
    rms_m = float(np.sqrt(np.mean(moments[:, :2] ** 2)))
    rms_f = float(np.sqrt(np.mean(fitted[:, :2] ** 2)))
    assert rms_m > 0.55 and rms_f < 0.32, (rms_m, rms_f)
    np.testing.assert_allclose(fitted[:, 2], moments[:, 2])


def test_shading_gradient_points_to_the_lit_side_through_h264():
    """A blurred ball lit from +u, then from +v (90 degrees on), through H.264: the detection's
    shading gradient points within 15 degrees of the light's image direction (measured: -9.9
    and +7.9 degrees off, turned away from the blur's 46 degrees) and is carried by the
    detection."""
    import tempfile
    from pathlib import Path

    floor = np.full((H, W, 3), PAPER, np.uint8)
    for light, want in (((0.6, 0.0, 1.0), 0.0), ((0.0, 0.6, 1.0), 90.0)):
        img = _shaded_blurred(84.3, 62.7, 10.5, 12.0, 0.8, light=light)
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "lit.mp4"
            write_video(path, [floor, img], np.arange(2) / 30, crf=23)
            det = BallDetector(BallConfig())
            obs = [det.detect(f) for f in read_frames(path)][-1]
        angle = np.degrees(np.arctan2(obs.shade_v, obs.shade_u))
        assert abs(angle - want) < 15.0 and np.hypot(obs.shade_u, obs.shade_v) > 0.1, (
            light, obs.shade_u, obs.shade_v)


def test_blurred_ball_over_grid_lines_fitted():
    """The ruled floor of test_annotate_ball's grid-line test (CRF 23): the moments scatter
    0.28 px rms about the truth, the fitted model 0.12 px."""
    fitted = _centre_errors(lambda cx, cy: _blurred_over_lines(cx, cy, 10.5, 20.0, 0.8), True)
    moments = _centre_errors(lambda cx, cy: _blurred_over_lines(cx, cy, 10.5, 20.0, 0.8), False)
    rms_f = float(np.sqrt(np.mean(fitted[:, :2] ** 2)))
    rms_m = float(np.sqrt(np.mean(moments[:, :2] ** 2)))
    assert rms_m > 0.25 and rms_f < 0.16, (rms_m, rms_f)


def _pull_along_light(tilt_deg: float, azimuth_deg: float) -> float:
    """Mean error (px) of the fitted centre along the light's image direction, for the 12 px
    blurred ball (blur at 46 degrees) lit ``tilt_deg`` from the view direction, from
    ``azimuth_deg`` in the image, through H.264 (CRF 23)."""
    th, az = np.radians(tilt_deg), np.radians(azimuth_deg)
    light = (np.sin(th) * np.cos(az), np.sin(th) * np.sin(az), np.cos(th))

    def make(cx, cy):
        return (_shaded_blurred(cx, cy, 10.5, 12.0, 0.8, light=light),
                np.full((H, W, 3), PAPER, np.uint8))
    err = _centre_errors(make, True)[:, :2].mean(axis=0)
    return float(err @ np.array([np.cos(az), np.sin(az)]))


def test_pull_toward_the_light_grows_with_its_angle_from_the_view():
    """Why the allowance along the lit side follows the lights (``FitConfig.lit_bias_px``,
    the shading's own part of it): the fitted centre is pulled toward the lit side by a light
    off the camera's view direction (the Lambertian crescent on the dark side, which the
    quadratic shading does not follow, and the moments' start, pulled about twice as far,
    which one Gauss-Newton step does not fully undo), the more the farther off the light and
    the more along the blur. Measured (px): 0.01 with the light on the view axis; 0.23 / 0.26
    at 20 / 30 degrees across the blur; 0.49 at 30 degrees along it (a two-frame video: no
    codec trailing here, which on the rendered footage adds or takes back 0.14 px,
    docs/annotate.md, Error bars)."""
    overhead = _pull_along_light(0.0, 90.0)
    across20, across30 = _pull_along_light(20.0, 90.0), _pull_along_light(30.0, 90.0)
    along30 = _pull_along_light(30.0, 45.0)
    assert abs(overhead) < 0.1
    assert overhead < across20 < across30
    assert 0.15 < across20 < 0.35 and across30 < 0.36
    assert along30 > across30 + 0.15
    assert along30 > 0.36  # along the blur the pull more than doubles the one across it
