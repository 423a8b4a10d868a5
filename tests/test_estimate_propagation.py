"""Error propagation of ``estimate``: Jacobians, Monte Carlo agreement (σ within 5%), shared
bounces, and property tests of the flight model and of eq. 12."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from estimate.flights import Flight
from estimate.propagation import ballistic_jacobian, ballistic_states
from estimate.truth import BoundConfig, estimate_truth, flight_bound
from hitme.ballistics import flight_position, flight_velocity

G = 9.81


def bounce_table(sig_t=0.004, sig_x=0.01, sig_y=0.015, corr_xy=None):
    table = pd.DataFrame({"throw": [1, 1, 1, 1], "bounce": [1, 2, 3, 4],
                          "t_s": [0.0, 0.9, 1.6, 2.15], "x_m": [0.3, 1.9, 3.0, 3.8],
                          "y_m": [0.2, 1.0, 1.4, 1.9], "sigma_t_s": sig_t, "sigma_x_m": sig_x,
                          "sigma_y_m": sig_y})
    if corr_xy is not None:
        table["corr_xy"] = corr_xy
    return table


def test_jacobian_matches_central_differences_of_hitme_ballistics():
    rng = np.random.default_rng(3)
    params = np.column_stack([rng.uniform(0, 1, 20), rng.uniform(0, 4, 20),
                              rng.uniform(0, 4, 20), np.zeros(20), rng.uniform(0, 4, 20),
                              rng.uniform(0, 4, 20)])
    params[:, 3] = params[:, 0] + rng.uniform(0.3, 1.5, 20)
    z = np.column_stack([rng.uniform(0, 0.1, 20), rng.uniform(0, 1.0, 20)])
    t = params[:, 0] + rng.uniform(0, 1, 20) * (params[:, 3] - params[:, 0])

    def states(p, tt):
        x0 = np.column_stack([p[:, 1], p[:, 2], z[:, 0]])
        x1 = np.column_stack([p[:, 4], p[:, 5], z[:, 1]])
        tau, s = p[:, 3] - p[:, 0], tt - p[:, 0]
        return np.hstack([flight_position(x0, x1, tau, s), flight_velocity(x0, x1, tau, s)])

    J = ballistic_jacobian(params, z, t)
    h = 1e-6
    for j in range(7):
        dp = np.zeros(6)
        dt = 0.0
        if j < 6:
            dp[j] = h
        else:
            dt = h
        fd = (states(params + dp, t + dt) - states(params - dp, t - dt)) / (2 * h)
        np.testing.assert_allclose(J[:, :, j], fd, atol=1e-6)


def _mc_sigmas(table, t, draws, rng, offset_sigma=0.0):
    """Independent nonlinear Monte Carlo: perturb every bounce once per draw (so the two flights
    sharing it see the same perturbation) and the clock offset, and evaluate eq. 10 and x(t)
    with hitme.ballistics, in closed form. ``t`` must lie well inside its flights."""
    tb = table["t_s"].to_numpy() + rng.standard_normal((draws, len(table))) * table[
        "sigma_t_s"].to_numpy()
    xb = table["x_m"].to_numpy() + rng.standard_normal((draws, len(table))) * table[
        "sigma_x_m"].to_numpy()
    yb = table["y_m"].to_numpy() + rng.standard_normal((draws, len(table))) * table[
        "sigma_y_m"].to_numpy()
    k = np.searchsorted(table["t_s"].to_numpy(), t, side="right") - 1  # flight k: bounce k, k+1
    tt = t[None, :] + rng.standard_normal((draws, 1)) * offset_sigma
    x0 = np.stack([xb[:, k], yb[:, k], np.zeros((draws, len(t)))], axis=-1)
    x1 = np.stack([xb[:, k + 1], yb[:, k + 1], np.zeros((draws, len(t)))], axis=-1)
    tau = tb[:, k + 1] - tb[:, k]
    s = tt - tb[:, k]
    states = np.concatenate([flight_position(x0, x1, tau, s), flight_velocity(x0, x1, tau, s)],
                            axis=-1)
    return np.std(states, axis=0, ddof=1), states


def test_propagated_sigmas_agree_with_an_end_to_end_monte_carlo_within_5_percent():
    table = bounce_table()
    # Times well inside flights, so perturbed flights still contain them.
    t = np.array([0.2, 0.45, 0.7, 1.05, 1.3, 1.45, 1.75, 1.9, 2.0])
    res = estimate_truth(table, t, time_offset_sigma_s=0.003)
    sig_lin = res.samples[[f"sigma_{c}" for c in
                           ("x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps")]].to_numpy()
    sig_mc, _ = _mc_sigmas(table, t, 20000, np.random.default_rng(11), offset_sigma=0.003)
    rel = np.abs(sig_mc / sig_lin - 1)
    assert rel.max() < 0.05, rel.max()


def test_builtin_monte_carlo_check_agrees_and_reports_noise():
    res = estimate_truth(bounce_table(corr_xy=0.6), np.arange(0, 2.15, 1 / 50),
                         time_offset_sigma_s=0.002)
    mc = res.check_monte_carlo(draws=8000, seed=2).monte_carlo
    assert mc.samples == len(res.samples)
    assert mc.max_rel_sigma_diff < 0.05
    assert mc.median_rel_sigma_diff < 3 * mc.expected_rel_noise
    assert mc.max_corr_diff < 0.08


def test_shared_bounce_correlates_consecutive_flights_like_the_monte_carlo():
    table = bounce_table()
    t = np.array([0.85, 0.95])  # end of flight 0 and start of flight 1, around bounce 2
    res = estimate_truth(table, t)
    assert res.samples["flight"].tolist() == [0, 1]
    cov = res.jacobian.joint_covariance()
    _, states = _mc_sigmas(table, t, 20000, np.random.default_rng(5))
    flat = states.reshape(len(states), -1)
    cov_mc = np.cov(flat, rowvar=False)
    i, j = 0, 6  # x of sample 0 and x of sample 1
    corr_lin = cov[i, j] / math.sqrt(cov[i, i] * cov[j, j])
    corr_mc = cov_mc[i, j] / math.sqrt(cov_mc[i, i] * cov_mc[j, j])
    assert corr_lin > 0.5  # the shared bounce 2 dominates both positions
    assert corr_lin == pytest.approx(corr_mc, abs=0.03)
    # vx across the bounce: flight 0's vx rises with x2, flight 1's falls: anti-correlated.
    corr_v = cov[3, 9] / math.sqrt(cov[3, 3] * cov[9, 9])
    corr_v_mc = cov_mc[3, 9] / math.sqrt(cov_mc[3, 3] * cov_mc[9, 9])
    assert corr_v < -0.2
    assert corr_v == pytest.approx(corr_v_mc, abs=0.03)


def test_flights_not_sharing_a_bounce_are_uncorrelated_without_global_terms():
    res = estimate_truth(bounce_table(), np.array([0.4, 1.9]))
    cov = res.jacobian.joint_covariance()
    assert np.abs(cov[:6, 6:]).max() == 0.0
    res = estimate_truth(bounce_table(), np.array([0.4, 1.9]), time_offset_sigma_s=0.01)
    assert np.abs(res.jacobian.joint_covariance()[:6, 6:]).max() > 0


def test_joint_covariance_diagonal_blocks_equal_the_sample_covariances():
    res = estimate_truth(bounce_table(corr_xy=-0.4), np.arange(0, 2.15, 1 / 20),
                         time_offset_sigma_s=0.001)
    cov = res.jacobian.joint_covariance()
    per = res.jacobian.sample_covariances()
    for i in range(len(per)):
        np.testing.assert_allclose(cov[6 * i:6 * i + 6, 6 * i:6 * i + 6], per[i], atol=1e-15)


flight_strategy = st.tuples(
    st.floats(-5, 5), st.floats(-5, 5), st.floats(-5, 5), st.floats(-5, 5),
    st.floats(0.2, 2.0), st.floats(0.0, 1.0), st.floats(0.0, 0.3),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(flight_strategy)
def test_property_the_flight_passes_through_both_bounces(f):
    x0, y0, x1, y1, tau, frac, h = f
    p = np.array([[1.0, x0, y0, 1.0 + tau, x1, y1]])
    z = np.array([[h, h]])
    s = ballistic_states(p, z, np.array([1.0, 1.0 + tau])[:, None])
    np.testing.assert_allclose(s[0, 0, :3], [x0, y0, h], atol=1e-12)
    np.testing.assert_allclose(s[1, 0, :3], [x1, y1, h], atol=1e-9)
    # Apex at mid-flight, g tau^2 / 8 above the ends; vertical speed symmetric.
    mid = ballistic_states(p, z, np.array([1.0 + tau / 2]))[0]
    assert mid[2] == pytest.approx(h + G * tau**2 / 8, abs=1e-9)
    assert s[0, 0, 5] == pytest.approx(-s[1, 0, 5], abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(st.floats(0.1, 10.0), st.floats(0.0, 0.01), st.floats(0.0, 0.05), st.floats(0.0, 0.05))
def test_property_sigmas_scale_linearly_with_the_bounce_sigmas(c, st_, sx, sy):
    base = estimate_truth(bounce_table(st_, sx, sy), rate_hz=10).samples
    scaled = estimate_truth(bounce_table(c * st_, c * sx, c * sy), rate_hz=10).samples
    cols = [k for k in base.columns if k.startswith("sigma_")]
    np.testing.assert_allclose(scaled[cols].to_numpy(), c * base[cols].to_numpy(),
                               rtol=1e-9, atol=1e-15)


@settings(max_examples=40, deadline=None)
@given(st.floats(0.0, 0.02), st.floats(0.0, 0.05), st.floats(0.0, 0.05))
def test_property_at_a_bounce_the_position_sigma_is_the_bounce_sigma_plus_timing(st_, sx, sy):
    table = bounce_table(st_, sx, sy)
    res = estimate_truth(table, np.array([0.0]))
    row = res.samples.iloc[0]
    vx, vy = row["vx_mps"], row["vy_mps"]
    assert row["sigma_x_m"] == pytest.approx(math.hypot(sx, vx * st_), abs=1e-15)
    assert row["sigma_y_m"] == pytest.approx(math.hypot(sy, vy * st_), abs=1e-15)
    assert row["sigma_z_m"] == pytest.approx(abs(row["vz_mps"]) * st_, abs=1e-15)


@settings(max_examples=60, deadline=None)
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(0.3, 1.5), st.floats(0.005, 0.1),
       st.floats(0.001, 0.04), st.integers(0, 2**31 - 1))
def test_property_strict_eq12_bounds_every_perturbation_in_the_box(dx1, dy1, tau, dx, dtau,
                                                                   seed):
    """Paper's setting: t measured from the first bounce, |δx_i| <= Δx per axis, |δτ| <= Δτ.

    ``‖v(perturbed) − v‖`` never exceeds the strict bound (2√2Δx/(τ−Δτ) + gΔτ/2 +
    ‖d‖Δτ/(τ(τ−Δτ))), corners of the box included; eq. 12 as printed (2Δx/τ) is exceeded by
    the corner that moves the two bounces apart.
    """
    x0, x1 = np.zeros(3), np.array([dx1, dy1, 0.0])
    f = Flight(1, 1, 2, 0.0, tau, x0, x1, np.zeros((6, 6)), (0, 1))
    b = flight_bound(f, BoundConfig(cell_m=dx, dtau_s=dtau))
    rng = np.random.default_rng(seed)
    n = 400
    # Uniform in the box, plus its 32 corners (where the worst case lives).
    box = rng.uniform(-1, 1, size=(n, 5))
    corners = np.array(np.meshgrid(*[[-1.0, 1.0]] * 5)).reshape(5, -1).T
    box = np.vstack([box, corners])
    m = len(box)
    d0 = np.column_stack([box[:, 0] * dx, box[:, 1] * dx, np.zeros(m)])
    d1 = np.column_stack([box[:, 2] * dx, box[:, 3] * dx, np.zeros(m)])
    dt = box[:, 4] * dtau
    s = rng.uniform(0, 1, m) * tau
    v = flight_velocity(x0, x1, tau, s)
    vp = flight_velocity(x0 + d0, x1 + d1, tau + dt, s)
    err = np.linalg.norm(vp - v, axis=1)
    assert err.max() <= b.bound_strict_mps * (1 + 1e-12) + 1e-15
    corner = flight_velocity(x0 - [dx, dx, 0], x1 + [dx, dx, 0], tau, 0.3 * tau)
    corner_err = np.linalg.norm(corner - flight_velocity(x0, x1, tau, 0.3 * tau))
    assert corner_err == pytest.approx(2 * math.sqrt(2) * dx / tau)
    assert corner_err > b.eps_position_mps  # eq. 12's printed position term is too small


def test_fast_sigmas_equal_the_diagonal_of_the_sample_covariances():
    res = estimate_truth(bounce_table(corr_xy=0.3), np.arange(0, 2.15, 1 / 30),
                         time_offset_sigma_s=0.004)
    per = res.jacobian.sample_covariances()
    np.testing.assert_allclose(res.jacobian.sigmas() ** 2,
                               np.diagonal(per, axis1=1, axis2=2), rtol=1e-12, atol=1e-20)
