"""Metrics of reports.metrics against independent numpy computations."""

from __future__ import annotations

import numpy as np
import pytest

from reports.metrics import (
    DDOF,
    METRICS,
    TABLE4_KEYS,
    Associated,
    Bootstrap,
    compute_metrics,
    paired_difference,
)


def _associated(n=600, n_throws=6, seed=0, bias=(0.0, 0.0, 0.0), scale=0.1, with_vel=True):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 100.0
    throw = np.repeat(np.arange(n_throws), n // n_throws)
    true = np.column_stack([rng.uniform(0.5, 3.5, n), rng.uniform(0.5, 3.5, n),
                            rng.uniform(0, 1, n)])
    est = true + np.asarray(bias) + rng.normal(0, scale, (n, 3))
    v_true = rng.normal(0, 3, (n, 3))
    v_est = v_true + rng.normal(0, 1.0, (n, 3))
    if not with_vel:
        v_est[:] = np.nan
    v_est[0] = np.nan
    sig = np.full((n, 3), 0.1)
    return Associated(t, throw, est, true, v_est, v_true, sig, np.full((n, 3), 1.0),
                      rng.uniform(0.4, 0.6, n))


def test_table4_rows_match_numpy():
    a = _associated()
    m = compute_metrics(a, n_boot=200)
    pe = np.linalg.norm(a.position_est_m - a.position_true_m, axis=1)
    ve = np.linalg.norm(a.velocity_est_mps - a.velocity_true_mps, axis=1)[1:]
    assert m["position_error"].value == pytest.approx(pe.mean(), rel=1e-12)
    assert m["position_error_var"].value == pytest.approx(np.var(pe, ddof=DDOF), rel=1e-9)
    assert m["delta_v"].value == pytest.approx(a.delta_v_mps.mean(), rel=1e-12)
    assert m["v_error"].value == pytest.approx(ve.mean(), rel=1e-12)
    assert m["v_error_var"].value == pytest.approx(np.var(ve, ddof=1), rel=1e-9)
    assert m["n"].value == 600 and m["n_velocity"].value == 599 and m["n_throws"].value == 6
    assert m["position_error_median"].value == pytest.approx(np.median(pe), rel=1e-12)
    assert m["position_error_p95"].value == pytest.approx(np.quantile(pe, 0.95), rel=1e-12)
    assert m["position_error_rmse"].value == pytest.approx(np.sqrt(np.mean(pe**2)), rel=1e-12)
    assert m.ddof == 1
    for key in TABLE4_KEYS:
        assert m[key].ci_low <= m[key].value <= m[key].ci_high


def test_every_metric_is_computed():
    m = compute_metrics(_associated(), n_boot=50)
    assert set(m.values) == {s.key for s in METRICS}


def test_per_axis_bias_and_ray_split():
    # camera at the origin, all true points on the x axis: the ray is x, lateral is y-z.
    n = 400
    t = np.arange(n) / 100.0
    true = np.column_stack([np.linspace(1, 3, n), np.zeros(n), np.zeros(n)])
    est = true + [0.15, 0.0, -0.1]
    zero = np.zeros((n, 3))
    a = Associated(t, np.repeat(np.arange(4), 100), est, true, zero, zero,
                   np.full((n, 3), 0.1), np.full((n, 3), 0.1), np.full(n, 0.5))
    m = compute_metrics(a, n_boot=20)
    assert m["bias_x"].value == pytest.approx(0.15)
    assert m["bias_z"].value == pytest.approx(-0.1)
    assert m["rmse_y"].value == pytest.approx(0.0)
    assert m["along_ray_error"].value == pytest.approx(0.15)
    assert m["along_ray_bias"].value == pytest.approx(0.15)
    assert m["lateral_error"].value == pytest.approx(0.1)
    # range bands: [1, 1.5) near, [1.5, 2.5) medium, >= 2.5 far
    r = true[:, 0]
    assert m["n_near"].value == np.sum(r < 1.5)
    assert m["n_medium"].value == np.sum((r >= 1.5) & (r < 2.5))
    assert m["n_far"].value == np.sum(r >= 2.5)
    # sigma-normalised: |e|/σ = (1.5, 0, 1) per sample -> within 1σ: 2/3, within 2σ: 3/3
    assert m["position_within_1sigma"].value == pytest.approx(2 / 3)
    assert m["position_within_2sigma"].value == pytest.approx(1.0)
    assert m["position_z_median"].value == pytest.approx(1.0)


def test_range_is_measured_from_the_camera():
    a = _associated()
    shifted = Associated(a.t_s, a.throw, a.position_est_m, a.position_true_m, a.velocity_est_mps,
                         a.velocity_true_mps, a.sigma_position_m, a.sigma_velocity_mps,
                         a.delta_v_mps, camera_g_m=np.array([10.0, 0.0, 0.0]))
    m = compute_metrics(shifted, n_boot=0)
    assert m["n_far"].value == a.n and m["n_near"].value == 0


def test_zero_sigma_gives_undefined_normalised_errors():
    a = _associated()
    z = Associated(a.t_s, a.throw, a.position_est_m, a.position_true_m, a.velocity_est_mps,
                   a.velocity_true_mps, np.zeros((a.n, 3)), np.zeros((a.n, 3)), a.delta_v_mps)
    m = compute_metrics(z, n_boot=10)
    assert np.isnan(m["position_within_1sigma"].value)


def test_bootstrap_resamples_whole_throws():
    """Errors constant within a throw: the throw bootstrap's CI reflects the 8 throw means,
    far wider than an i.i.d. sample bootstrap would be."""
    rng = np.random.default_rng(3)
    n_throws, per = 8, 200
    throw = np.repeat(np.arange(n_throws), per)
    offsets = rng.normal(0.0, 0.2, n_throws)
    x = 1.0 + offsets[throw] + rng.normal(0, 0.001, n_throws * per)
    boot = Bootstrap.draw(throw, 2000, np.random.default_rng(0))
    point, reps = boot.stat(x, np.ones_like(x, bool), "mean")
    se_throw = offsets.std(ddof=1) / np.sqrt(n_throws)
    assert point == pytest.approx(x.mean())
    assert np.std(reps) == pytest.approx(se_throw * np.sqrt((n_throws - 1) / n_throws), rel=0.15)
    assert np.std(reps) > 10 * x.std() / np.sqrt(len(x))


def test_bootstrap_quantile_replicates_match_exact_weighted_quantiles():
    rng = np.random.default_rng(4)
    throw = np.repeat(np.arange(5), 300)
    x = rng.gamma(2.0, 1.0, len(throw)) * (1 + throw / 5)
    boot = Bootstrap.draw(throw, 30, np.random.default_rng(1))
    [(point, reps)] = boot.quantiles(x, np.ones_like(x, bool), (0.95,))
    assert point == pytest.approx(np.quantile(x, 0.95))
    for b in range(30):
        w = boot.weights[b][throw].astype(int)
        exact = np.quantile(np.repeat(x, w), 0.95)
        # within one of the 2048 equal-count bins (the replicate quantile is interpolated)
        lo, hi = np.quantile(x, [max(0.95 - 2 / 1500, 0), min(0.95 + 2 / 1500, 1)])
        assert abs(reps[b] - exact) <= (hi - lo) + 1e-12


def test_one_throw_has_no_ci():
    a = _associated(n=100, n_throws=1)
    m = compute_metrics(a, n_boot=100)
    assert m.n_bootstrap == 0 and np.isnan(m["position_error"].ci_low)


def test_paired_difference_of_a_run_with_itself_is_zero():
    a = _associated()
    d = paired_difference(a, a, "A", "A2", n_boot=100)
    for k in TABLE4_KEYS:
        assert d.values[k].value == pytest.approx(0.0, abs=1e-12)
        assert d.values[k].ci_low == pytest.approx(0.0, abs=1e-12)
        assert d.verdict(k) == "not significant"


def test_paired_difference_detects_the_better_tracker_on_common_throws():
    a = _associated(scale=0.05, seed=1)
    b = _associated(scale=0.15, seed=2)
    # b also covers a throw that a does not: it must not enter the comparison
    extra = b.subset(b.throw == 5)
    b_only = b.subset(b.throw != 5)
    a_common = a.subset(a.throw != 5)
    d = paired_difference(a_common, b, "A", "B", n_boot=300)
    assert d.throws == (0, 1, 2, 3, 4)
    assert extra.n > 0
    direct = paired_difference(a_common, b_only, "A", "B", n_boot=300)
    assert d.values["position_error"].value == pytest.approx(direct.values["position_error"].value)
    assert d.verdict("position_error") == "A lower"
    assert d.values["position_error"].ci_high < 0


def test_shapes_are_checked():
    with pytest.raises(ValueError, match="shape"):
        Associated(np.zeros(3), np.zeros(3, int), np.zeros((3, 2)), np.zeros((3, 3)),
                   np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3)),
                   np.zeros(3))


def test_throw_bootstrap_ci_covers_the_true_mean_at_about_its_level():
    """200 experiments of 20 correlated throws (a per-throw offset plus noise): the 95% CI of
    the mean error covers the population mean in about 95% of them (the percentile bootstrap
    undercovers a little with 20 clusters); an i.i.d. sample bootstrap would cover far less."""
    rng = np.random.default_rng(7)
    n_throws, per, hits, hits_iid = 20, 50, 0, 0
    throw = np.repeat(np.arange(n_throws), per)
    every = np.ones(len(throw), bool)
    for _ in range(200):
        x = 0.5 + rng.normal(0, 0.1, n_throws)[throw] + rng.normal(0, 0.05, len(throw))
        _, reps = Bootstrap.draw(throw, 300, rng).stat(x, every, "mean")
        lo, hi = np.percentile(reps, [2.5, 97.5])
        hits += lo <= 0.5 <= hi
        _, reps = Bootstrap.draw(np.arange(len(x)), 300, rng).stat(x, every, "mean")
        lo, hi = np.percentile(reps, [2.5, 97.5])
        hits_iid += lo <= 0.5 <= hi
    assert 0.85 <= hits / 200 <= 0.99
    assert hits_iid / 200 < 0.6


def test_a_band_seen_in_one_throw_gets_no_interval_regression():
    """A range band with samples from a single throw once printed a zero-width 95 % CI."""
    import numpy as np

    from reports.metrics import Associated, compute_metrics

    n = 300
    t = np.linspace(0, 3, n)
    throw = (t // 1).astype(int)
    # Throw 0 stays near the camera (< 1.5 m); throws 1 and 2 medium range.
    rng_m = np.where(throw == 0, 1.0, 2.0)
    true = np.column_stack([rng_m, 0 * t, 0 * t])
    est = true + np.random.default_rng(0).normal(0, 0.05, (n, 3))
    v = np.tile([1.0, 0, 0], (n, 1))
    s = np.full((n, 3), 0.05)
    a = Associated(t, throw, est, true, v, v, s, s, np.full(n, 0.5))
    m = compute_metrics(a, n_boot=200)
    near = m["position_error_near"]
    assert np.isfinite(near.value)
    assert np.isnan(near.ci_low) and np.isnan(near.ci_high)
    medium = m["position_error_medium"]
    assert medium.ci_low < medium.value < medium.ci_high
