"""The 'optimal' method (§2.1): exact closest point, gradient descent, direction."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from avoid.decisions.optimal import (
    closest_point,
    closest_point_gradient_descent,
    cubic_real_roots,
    decide_optimal,
    optimal_direction,
)
from avoid.errors import AvoidError, ParameterError, StateError
from avoid.trajectories import ThrowDistribution, draw_throws, position_at

G = 9.81

coord = st.floats(-5.0, 5.0, allow_nan=False)
speed = st.floats(-12.0, 12.0, allow_nan=False)
states = st.tuples(st.tuples(coord, coord, coord), st.tuples(speed, speed, speed))


def _oracle_t(p0, v0, g=G):
    """Closest time by numpy's companion-matrix roots, one trajectory (independent oracle)."""
    p0, v0 = np.asarray(p0, float), np.asarray(v0, float)
    coeffs = [g * g / 2, -1.5 * g * v0[2], v0 @ v0 - g * p0[2], p0 @ v0]
    r = np.roots(coeffs)
    t = np.concatenate([[0.0], r[(np.abs(r.imag) < 1e-7) & (r.real > 0)].real])
    f = [np.sum(position_at(p0, v0, x, g) ** 2) for x in t]
    return t[int(np.argmin(f))], min(f)


# ---- cubic -------------------------------------------------------------------------------


@given(st.lists(st.floats(-20, 20, allow_nan=False), min_size=3, max_size=3))
def test_cubic_roots_are_roots_and_match_the_true_ones(roots_in):
    r = np.array(roots_in)
    a, b, c = -r.sum(), r[0] * r[1] + r[0] * r[2] + r[1] * r[2], -r.prod()
    got = cubic_real_roots([a], [b], [c])[0]
    got = got[~np.isnan(got)]
    scale = 1.0 + np.abs(r).max()
    assert len(got) >= 1
    for x in got:  # every returned value is a root
        assert abs(((x + a) * x + b) * x + c) <= 1e-9 * scale**3
    # Every well-separated true root is found (clusters are ill-conditioned for any method).
    for x in r:
        if np.sort(np.abs(r - x))[1] > 1e-3 * scale:
            assert np.min(np.abs(got - x)) <= 1e-9 * scale


def test_cubic_one_real_root():
    # (t - 2)(t^2 + 1) = t^3 - 2t^2 + t - 2
    got = cubic_real_roots([-2.0], [1.0], [-2.0])[0]
    assert got[0] == pytest.approx(2.0, abs=1e-14)
    assert np.isnan(got[1:]).all()


# ---- exact closest point -----------------------------------------------------------------


def test_closest_point_matches_companion_matrix_oracle():
    p0, v0 = draw_throws(300, np.random.default_rng(3))
    cp = closest_point(p0, v0)
    for i in range(len(p0)):
        t_ref, f_ref = _oracle_t(p0[i], v0[i])
        assert cp.t_s[i] == pytest.approx(t_ref, abs=1e-9)
        assert cp.distance_m[i] ** 2 == pytest.approx(f_ref, rel=1e-12, abs=1e-15)


def test_closest_point_hand_computed():
    # Straight fall from (1, 1, 1) at rest: the closest point is (1, 1, 0) at t = sqrt(2/g).
    cp = closest_point([1.0, 1.0, 1.0], [0.0, 0.0, 0.0])
    assert cp.t_s[0] == pytest.approx(math.sqrt(2 / G), rel=1e-12)
    np.testing.assert_allclose(cp.r_m[0], [1.0, 1.0, 0.0], atol=1e-12)


@settings(max_examples=150, deadline=None)
@given(states)
def test_exact_closest_point_is_no_farther_than_any_sampled_point(state):
    p0, v0 = np.array(state[0]), np.array(state[1])
    cp = closest_point(p0, v0)
    horizon = max(4.0, 2 * float(cp.t_s[0]))
    t = np.linspace(0.0, horizon, 4001)
    sampled = np.linalg.norm(position_at(p0, v0, t), axis=1)
    assert cp.distance_m[0] <= sampled.min() + 1e-9
    assert cp.t_s[0] >= 0


@settings(max_examples=100, deadline=None)
@given(states, st.floats(0.05, 3.0))
def test_horizon_restricts_the_search(state, t_max):
    p0, v0 = np.array(state[0]), np.array(state[1])
    cp = closest_point(p0, v0, t_max_s=t_max)
    assert 0.0 <= cp.t_s[0] <= t_max
    t = np.linspace(0.0, t_max, 2001)
    assert cp.distance_m[0] <= np.linalg.norm(position_at(p0, v0, t), axis=1).min() + 1e-9


@settings(max_examples=150, deadline=None)
@given(states, st.floats(0.0, math.pi / 2))
def test_direction_is_unit_and_sin_theta_at_interior_minimum(state, theta):
    p0, v0 = np.array(state[0]), np.array(state[1])
    d, cp = decide_optimal(p0, v0, theta)
    assert np.linalg.norm(d[0]) == pytest.approx(1.0, abs=1e-12)
    r, v = cp.r_m[0], cp.v_mps[0]
    if cp.t_s[0] > 0 and np.linalg.norm(r) > 1e-6 and np.linalg.norm(v) > 1e-6:
        v_hat = v / np.linalg.norm(v)
        assert d[0] @ v_hat == pytest.approx(math.sin(theta), abs=1e-6)


def test_mean_dot_product_is_sin_theta_not_cos_theta():
    """Erratum 5: Table 1 prints cos θ; by §2.1's definitions d · v̂_opt = sin θ."""
    p0, v0 = draw_throws(48020, np.random.default_rng(0))
    theta = 0.3
    d, cp = decide_optimal(p0, v0, theta)
    assert (cp.t_s > 0).all()  # the distribution's closest points are all interior
    v_hat = cp.v_mps / np.linalg.norm(cp.v_mps, axis=1)[:, None]
    dot = np.einsum("ij,ij->i", d, v_hat)
    assert abs(dot.mean() - math.sin(theta)) < 1e-9
    assert abs(dot.mean() - math.cos(theta)) > 0.5


def test_mirror_symmetry():
    # Mirroring the throw in x mirrors the decision (gravity is along z).
    p0, v0 = draw_throws(50, np.random.default_rng(5))
    m = np.array([-1.0, 1.0, 1.0])
    d, _ = decide_optimal(p0, v0, 0.4)
    d_m, _ = decide_optimal(p0 * m, v0 * m, 0.4)
    np.testing.assert_allclose(d_m, d * m, atol=1e-12)


# ---- gradient descent --------------------------------------------------------------------


def test_gradient_descent_reaches_a_stationary_point_and_mostly_the_exact_one():
    p0, v0 = draw_throws(400, np.random.default_rng(7))
    exact = closest_point(p0, v0)
    gd = closest_point_gradient_descent(p0, v0)
    # Every answer is a critical point of |p(t)|^2 (or t = 0 with f' >= 0).
    grad = 2 * np.einsum("ij,ij->i", gd.r_m, gd.v_mps)
    assert ((np.abs(grad) < 1e-6) | ((gd.t_s == 0) & (grad >= 0))).all()
    same = np.abs(gd.t_s - exact.t_s) < 1e-3
    assert same.mean() > 0.9
    np.testing.assert_allclose(gd.t_s[same], exact.t_s[same], atol=1e-7)
    # Where it differs it is a worse local minimum, never a better one.
    assert (gd.distance_m[~same] >= exact.distance_m[~same]).all()


def test_gradient_descent_two_minima_regression():
    # A steep lob from close by: f has a local minimum near t = 0.04 s and the global one at
    # t = 0.86 s. Descent from t = 0 stops at the first; the cubic finds the second.
    p0, v0 = [-0.67683119, 1.37555734, 0.96950746], [0.62597722, -2.12188929, 3.26915644]
    exact = closest_point(p0, v0)
    gd = closest_point_gradient_descent(p0, v0)
    assert exact.t_s[0] == pytest.approx(0.8575, abs=1e-3)
    assert gd.t_s[0] == pytest.approx(0.0417, abs=1e-3)
    assert exact.distance_m[0] < 0.5 < gd.distance_m[0]


def test_gradient_descent_parameters_are_checked():
    with pytest.raises(ParameterError):
        closest_point_gradient_descent([1, 1, 1], [0, 0, 0], step_s2=0)


# ---- degenerate and bad input ------------------------------------------------------------


def test_ball_at_rest_on_the_floor_moves_straight_away():
    d, cp = decide_optimal([1.0, 1.0, 0.0], [0.0, 0.0, 0.0], 0.3)
    assert cp.t_s[0] == 0.0
    np.testing.assert_allclose(d[0], -np.array([1.0, 1.0, 0.0]) / math.sqrt(2), atol=1e-12)


def test_never_approaching_ball_uses_t0_and_a_unit_direction():
    # Flying away and up: the closest point is the current one, not perpendicular to v.
    d, cp = decide_optimal([0.0, 2.0, 0.5], [0.0, 3.0, 1.0], 0.3)
    assert cp.t_s[0] == 0.0
    np.testing.assert_allclose(cp.r_m[0], [0.0, 2.0, 0.5])
    assert np.linalg.norm(d[0]) == pytest.approx(1.0)
    assert np.isfinite(d).all()


def test_ball_through_the_robot_sidesteps():
    # A ball whose closest point is the robot's centre: sidestep, perpendicular to v_opt.
    d = optimal_direction([0.0, 0.0, 0.0], [0.0, -4.0, -2.0], 0.3)
    side = np.array([1.0, 0.0, 0.0])  # e_z x v_hat points to +x for a ball along -y
    v_hat = np.array([0.0, -4.0, -2.0]) / math.hypot(4, 2)
    np.testing.assert_allclose(d[0], math.cos(0.3) * side + math.sin(0.3) * v_hat, atol=1e-12)
    d_vertical = optimal_direction([0.0, 0.0, 0.0], [0.0, 0.0, -3.0], 0.0)
    np.testing.assert_allclose(d_vertical[0], [1.0, 0.0, 0.0])


@pytest.mark.parametrize("theta", [-0.1, math.pi / 2 + 1e-6, math.nan, math.inf])
def test_theta_outside_its_range_is_one_clear_error(theta):
    with pytest.raises(ParameterError, match="theta"):
        decide_optimal([0, 2, 1], [0, -3, 1], theta)


@pytest.mark.parametrize("theta", [0.0, math.pi / 2])
def test_theta_at_the_ends_of_its_range(theta):
    d, cp = decide_optimal([0, 2, 1], [0, -3, 1], theta)
    assert np.linalg.norm(d[0]) == pytest.approx(1.0)


def test_nan_state_names_the_row():
    p = np.array([[0, 2, 1], [0, np.nan, 1.0]])
    v = np.array([[0, -3, 1], [0, -3, 1.0]])
    with pytest.raises(StateError, match="ball state 1"):
        closest_point(p, v)
    with pytest.raises(AvoidError):
        decide_optimal(p, v, 0.3)


@pytest.mark.parametrize("shape", [(2,), (2, 2), (1, 2, 3)])
def test_wrong_shape_is_rejected(shape):
    with pytest.raises(StateError, match="shape"):
        closest_point(np.zeros(shape), np.zeros(shape))


def test_bad_gravity_and_solver():
    with pytest.raises(ParameterError, match="gravity"):
        closest_point([0, 2, 1], [0, -3, 1], g=0.0)
    with pytest.raises(ParameterError, match="solver"):
        decide_optimal([0, 2, 1], [0, -3, 1], 0.3, solver="newton")


def test_custom_distribution_passes_through():
    dist = ThrowDistribution(distance_m=(2.0, 2.0), height_m=(1.0, 1.0))
    p0, _ = draw_throws(10, np.random.default_rng(0), dist)
    np.testing.assert_allclose(np.hypot(p0[:, 0], p0[:, 1]), 2.0)
    np.testing.assert_allclose(p0[:, 2], 1.0)
