"""The bounce fit's observation over a frame's exposure (annotate.trajectory.predict,
predict_jacobian, image_over_exposure): against the full average of the outline model and
the model's own central differences; and the fit problem's one kept evaluation of it
(annotate.fit.FitProblem)."""

from __future__ import annotations

import numpy as np
import pytest
from annotate_synth import drag_throw, tilted_camera
from hypothesis import given, settings
from hypothesis import strategies as st

import annotate.fit as fit_module
from annotate.fit import FitProblem
from annotate.fitconfig import FitConfig
from annotate.layout import ParamLayout
from annotate.throws import Track
from annotate.trajectory import exposure_weights, image_over_exposure, predict, predict_jacobian
from hitme.camera import CameraModel
from hitme.sphere_image import polygon_centroid, polygon_centroid_jacobian


def _wide_camera() -> CameraModel:
    """The ``actioncam`` preset's lens (simulate/presets.py), looking straight down from 3 m."""
    K = np.array([[1050.0, 0, 965.5], [0, 1050.0, 535.5], [0, 0, 1]])
    return CameraModel(K, np.array([-0.18, 0.05, 0.0008, -0.0006, 0.0]), 1920, 1080,
                       rvec=np.array([np.pi, 0.0, 0.0]), tvec=np.array([0.0, 0.0, 3.0]))


def test_image_over_exposure_is_the_continuous_average():
    """Balls up to 8 m/s over 1/60 s anywhere in the image of a wide lens 1.5-3 m away: three
    Simpson-weighted instants, the outline's shape taken at the middle one, are within 0.008
    px (99 % within 0.002 px) and 6e-4 of the radius of the outline model averaged over 41
    instants (a continuous exposure); the same three instants weighted equally miss it by
    tenths of a pixel, as much as the middle instant alone does."""
    cam, rng = _wide_camera(), np.random.default_rng(1)
    X = np.column_stack([rng.uniform(-2.5, 2.5, 3000), rng.uniform(-1.6, 1.6, 3000),
                         rng.uniform(0.033, 1.5, 3000)])
    uv0 = cam.project(X)
    X = X[(uv0[:, 0] > 0) & (uv0[:, 0] < 1920) & (uv0[:, 1] > 0) & (uv0[:, 1] < 1080)]
    v = rng.normal(size=X.shape)
    v *= rng.uniform(2.0, 8.0, (len(X), 1)) / np.linalg.norm(v, axis=1, keepdims=True)

    def samples(dt):
        return (X[:, None] + dt[None, :, None] * v[:, None]
                - 4.905 * dt[None, :, None] ** 2 * np.array([0.0, 0.0, 1.0])).reshape(-1, 3)

    dt = ((np.arange(41) + 0.5) / 41 - 0.5) / 60
    full_uv, full_r = cam.sphere_image(samples(dt), 0.033)
    full_uv, full_r = full_uv.reshape(-1, 41, 2).mean(1), full_r.reshape(-1, 41).mean(1)
    three = samples(np.linspace(-0.5, 0.5, 3) / 60)
    uv, r = image_over_exposure(three, 3, cam, 0.033)
    assert len(X) > 1500
    miss = np.linalg.norm(uv - full_uv, axis=1)
    assert miss.max() < 8e-3 and np.percentile(miss, 99) < 2e-3
    assert np.abs(r / full_r - 1).max() < 6e-4
    equal = cam.sphere_image(three, 0.033)[0].reshape(-1, 3, 2).mean(1)
    assert np.linalg.norm(equal - full_uv, axis=1).max() > 0.3
    np.testing.assert_allclose(exposure_weights(3), [1 / 6, 2 / 3, 1 / 6])


@pytest.mark.parametrize("exposure_s", [0.0, 1 / 60])
def test_predict_jacobian_is_the_derivative_of_predict(exposure_s):
    events, pos, t_end = drag_throw(np.random.default_rng(3))
    lay = ParamLayout(3)
    p = lay.pack(events, np.array([0.4, -0.3, -2.0]), np.array([0.3, 0.2, 2.5]), 0.02, 1.01)
    t = np.linspace(events[0, 0] - 0.2, t_end, 90)
    cfg, cam = FitConfig(exposure_s=exposure_s), tilted_camera()
    uv, r, Juv, Jr = predict_jacobian(p, lay, t, cam, cfg)
    uv0, r0 = predict(p, lay, t, cam, cfg)
    np.testing.assert_allclose(uv, uv0, atol=1e-9)
    np.testing.assert_allclose(r, r0, atol=1e-9)
    # The drag term's derivative by the other parameters is left out (O(kappa)): compare
    # at kappa = 0 in the columns it does not touch.
    p[lay.kappa] = 0.0
    _, _, Juv, Jr = predict_jacobian(p, lay, t, cam, cfg)
    h = 1e-6
    for k in range(lay.size):
        e = np.zeros(lay.size)
        e[k] = h
        up, rp = predict(p + e, lay, t, cam, cfg)
        um, rm = predict(p - e, lay, t, cam, cfg)
        np.testing.assert_allclose(Juv[:, :, k], (up - um) / (2 * h), rtol=1e-5, atol=2e-3)
        np.testing.assert_allclose(Jr[:, k], (rp - rm) / (2 * h), rtol=1e-5, atol=2e-4)


@pytest.mark.parametrize("samples", [0, 2, 4])
def test_exposure_samples_must_be_odd(samples):
    with pytest.raises(ValueError, match="exposure_samples must be odd"):
        FitConfig(exposure_samples=samples)
    with pytest.raises(ValueError, match="exposure_samples must be odd"):
        exposure_weights(samples)


def test_the_fit_problem_keeps_one_evaluation_read_only_and_its_own(monkeypatch):
    """The residuals computed for the solver bring the Jacobian along, which the solver's next
    call at the same point takes without evaluating again; the kept image cannot be changed
    by a caller; another point, and the same problem on other frames, evaluate afresh."""
    events, pos, t_end = drag_throw(np.random.default_rng(3))
    lay = ParamLayout(3)
    p = lay.pack(events, np.array([0.4, -0.3, -2.0]), np.array([0.3, 0.2, 2.5]), 0.02, 1.01)
    t = np.linspace(events[0, 0] - 0.2, t_end, 60)
    cam, cfg = tilted_camera(), FitConfig(exposure_s=1 / 60)
    uv, r = predict(p, lay, t, cam, cfg)
    track = Track(t, uv + 0.1, r, np.arange(len(t)))
    problem = FitProblem(track, cam, cfg, 3, 0.2, 0.3)
    x = problem.free.from_full(p)
    calls = []
    real = fit_module.predict_jacobian
    monkeypatch.setattr(fit_module, "predict_jacobian",
                        lambda *args: calls.append(1) or real(*args))
    res = problem._residuals_for_solver(x)
    J = problem.jacobian(x)
    assert len(calls) == 1
    np.testing.assert_allclose(res, problem.residuals(x), atol=0)
    problem.jacobian(x + 1e-6)
    assert len(calls) == 2
    monkeypatch.undo()
    np.testing.assert_allclose(J[: 2 * len(t)].reshape(len(t), 2, -1)[:, :, 0] * 0.2,
                               predict_jacobian(p, lay, t, cam, cfg)[2][:, :, 0], rtol=1e-12)
    kept_uv, _ = problem.predict(problem.free.to_full(x + 1e-6, cfg.drag_per_m))
    with pytest.raises(ValueError, match="read-only"):
        kept_uv[0, 0] += 1.0
    other = problem.on(track.subset(np.arange(len(t)) % 2 == 0))
    assert other._last is None and other.residuals(x).shape == (3 * 30,)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(3, 16))
def test_polygon_centroid_jacobian_is_its_derivative(seed, n):
    """Star-shaped polygons (vertices at increasing angles), moved along random vertex
    derivatives: the analytic derivative of the shoelace centroid is its central
    difference."""
    rng = np.random.default_rng(seed)
    phi = np.sort(rng.uniform(0, 2 * np.pi, (n, 4)), axis=0)
    rad = rng.uniform(0.5, 2.0, (n, 4))
    poly = np.stack([rad * np.cos(phi), rad * np.sin(phi)], axis=-1) + rng.normal(0, 50, (4, 2))
    dpoly = rng.normal(size=(n, 4, 2, 3))
    jac = polygon_centroid_jacobian(poly, dpoly)
    h = 1e-6
    for a in range(3):
        num = (polygon_centroid(poly + h * dpoly[..., a])
               - polygon_centroid(poly - h * dpoly[..., a])) / (2 * h)
        np.testing.assert_allclose(jac[:, :, a], num, rtol=1e-4, atol=1e-5)
