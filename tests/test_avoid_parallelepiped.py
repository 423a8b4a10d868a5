"""The parallelepipedic robot method (§2.2) under each reading of x', y', z'."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from avoid.decisions.parallelepiped import (
    READINGS,
    decide_parallelepiped,
    first_position_values,
    weight,
)
from avoid.errors import ParameterError, StateError
from avoid.trajectories import draw_throws, position_at

G = 9.81


def _crossings_by_sampling(p0, v0, R, horizon=3.0, n=300_001):
    """Independent oracle: sign changes of p_k(t) - plane on a dense grid, per axis."""
    t = np.linspace(0.0, horizon, n)[1:]
    p = position_at(np.asarray(p0, float), np.asarray(v0, float), t, G)
    out = []
    for k in range(3):
        times = []
        for plane in (R[k], -R[k]):
            s = np.sign(p[:, k] - plane)
            idx = np.flatnonzero(s[1:] != s[:-1])
            times.extend(t[idx + 1])
        out.append(sorted(times))
    return t, p, out


def _oracle_values(p0, v0, R, reading):
    t, p, cross = _crossings_by_sampling(p0, v0, R)
    at = lambda tt: position_at(np.asarray(p0, float), np.asarray(v0, float), tt, G)  # noqa: E731
    vals = np.full(3, np.inf)
    if reading == "cross-planes":
        for k in range(3):
            others = [x for j in range(3) if j != k for x in cross[j]]
            if others:
                vals[k] = at(min(others))[k]
    elif reading == "first-contact":
        every = [x for c in cross for x in c]
        if every:
            vals = at(min(every))
    return vals


CASES = [
    ([0.5, 2.0, 0.5], [0.0, -4.0, 0.0]),
    ([-1.0, 2.5, 1.2], [1.5, -5.0, 2.0]),
    ([0.3, 1.8, 0.1], [-0.5, -3.0, 3.5]),
    ([1.2, 2.2, 1.0], [-1.0, -4.0, 0.5]),
]


@pytest.mark.parametrize("reading", ["cross-planes", "first-contact"])
@pytest.mark.parametrize("R", [0.2, 0.0, 0.35])
@pytest.mark.parametrize("case", CASES)
def test_first_position_values_match_dense_sampling(case, R, reading):
    got = first_position_values(*case, R, G, reading)[0]
    want = _oracle_values(*case, np.full(3, R), reading)
    finite = np.isfinite(want)
    np.testing.assert_array_equal(np.isfinite(got), finite)
    np.testing.assert_allclose(got[finite], want[finite], atol=1e-3)


def test_hand_computed_cross_planes():
    # Ball along -y from (0.5, 2, 0.5) at 4 m/s, R = 0.2: z = 0.2 at t = sqrt(0.3/4.905),
    # y = 0.2 at t = 0.45.
    t_z = math.sqrt(0.3 / (G / 2))
    got = first_position_values([0.5, 2.0, 0.5], [0.0, -4.0, 0.0], 0.2)[0]
    np.testing.assert_allclose(got, [0.5, 2.0 - 4.0 * t_z, 0.5 - G / 2 * 0.45**2], atol=1e-12)
    w = np.array([-1 / 1.25, -1 / (1 + got[1] ** 2), 1 / (1 + got[2] ** 2)])
    d = decide_parallelepiped([0.5, 2.0, 0.5], [0.0, -4.0, 0.0], 0.2)[0]
    np.testing.assert_allclose(d, w / np.linalg.norm(w), atol=1e-12)


def test_own_planes_gives_only_signs_and_no_direction_at_R0():
    x = first_position_values([0.5, 2.0, 0.5], [0.0, -4.0, 0.0], 0.2, reading="own-planes")[0]
    # y: crosses +0.2 first; z: falls through +0.2 first; x never crosses (vx = 0).
    assert x.tolist() == [math.inf, 0.2, 0.2]
    d0 = decide_parallelepiped(*draw_throws(20, np.random.default_rng(0)), 0.0,
                               reading="own-planes")
    assert (d0 == 0).all()


def test_weight_properties():
    x = np.linspace(-5, 5, 101)
    w = weight(x)
    np.testing.assert_allclose(weight(-x), -w)
    assert (np.abs(w) <= 1).all()
    assert (np.sign(w) == -np.sign(x)).all()
    assert weight([np.inf, -np.inf]).tolist() == [0.0, 0.0]


coord = st.floats(-4.0, 4.0, allow_nan=False)
speed = st.floats(-10.0, 10.0, allow_nan=False)


@settings(max_examples=150, deadline=None)
@given(st.tuples(coord, coord, coord), st.tuples(speed, speed, speed), st.floats(0.0, 1.0),
       st.sampled_from(READINGS))
def test_direction_is_unit_or_zero_and_mirror_symmetric(p, v, R, reading):
    p, v = np.array(p), np.array(v)
    d = decide_parallelepiped(p, v, R, reading=reading)[0]
    n = np.linalg.norm(d)
    assert n == pytest.approx(1.0, abs=1e-12) or n == 0.0
    m = np.array([-1.0, 1.0, 1.0])
    d_m = decide_parallelepiped(p * m, v * m, R, reading=reading)[0]
    np.testing.assert_allclose(d_m, d * m, atol=1e-9)


def test_a_direction_from_vanishingly_small_weights_is_still_unit():
    # Found by hypothesis: the one weight is 2.5e-161, whose square is subnormal.
    d = decide_parallelepiped([0.0, -1.0, -1.0], [5e-86, -1.0, 0.0], 1e-5,
                              reading="cross-planes")[0]
    assert np.linalg.norm(d) == pytest.approx(1.0, abs=1e-12)
    # The optimal method normalises through the same helper.
    from avoid.decisions.vectors import unit_rows

    u, n = unit_rows(np.array([[1e-161, 1e-161, 0.0], [3e-170, 0.0, 0.0]]))
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(n, [np.sqrt(2) * 1e-161, 3e-170], rtol=1e-12)


@pytest.mark.parametrize("reading", READINGS)
def test_a_plane_crossed_only_after_1e308_s_is_never_crossed(reading):
    """Found by hypothesis: v_y = 1.9e-308 m/s crosses y = 1 at t ~ 5e307 s, where the
    height overflows (inf - inf: NaN); that crossing is never, and the direction stays unit
    or zero, and mirrors with the throw."""
    v = np.array([0.0, 1.9413232126645965e-308, 4.0])
    d = decide_parallelepiped([0.0, 0.0, 0.0], v, 1.0, reading=reading)[0]
    assert np.all(np.isfinite(d))
    n = np.linalg.norm(d)
    assert n == pytest.approx(1.0, abs=1e-12) or n == 0.0
    m = np.array([1.0, -1.0, 1.0])
    d_m = decide_parallelepiped([0.0, 0.0, 0.0], v * m, 1.0, reading=reading)[0]
    np.testing.assert_allclose(d_m, d * m, atol=1e-12)


def test_vectorised_equals_one_at_a_time():
    p0, v0 = draw_throws(30, np.random.default_rng(2))
    batch = decide_parallelepiped(p0, v0, (0.2, 0.3, 0.1))
    single = np.vstack([decide_parallelepiped(p0[i], v0[i], (0.2, 0.3, 0.1))
                        for i in range(len(p0))])
    np.testing.assert_allclose(batch, single, atol=0)


def test_ball_at_rest_and_never_approaching_are_defined():
    # At rest at (1, 1, 1): it falls; x', y' are its x, y when it crosses z = ±R.
    d = decide_parallelepiped([1.0, 1.0, 1.0], [0.0, 0.0, 0.0], 0.2)[0]
    np.testing.assert_allclose(d, [-1.0, -1.0, 0.0] / np.sqrt(2))
    # At rest directly above the robot: x' = y' = 0, no x/y crossing -> no direction.
    assert decide_parallelepiped([0.0, 0.0, 1.0], [0.0, 0.0, 0.0], 0.2)[0].tolist() == [0, 0, 0]
    # Flying away: still a unit direction (the ball still falls through z = -R).
    d = decide_parallelepiped([0.0, 2.0, 0.5], [0.5, 3.0, 1.0], 0.2)[0]
    assert np.linalg.norm(d) == pytest.approx(1.0)


def test_bad_input():
    with pytest.raises(ParameterError, match="R must be"):
        decide_parallelepiped([0, 2, 1], [0, -3, 1], -0.1)
    with pytest.raises(ParameterError, match="R must be"):
        decide_parallelepiped([0, 2, 1], [0, -3, 1], (0.2, 0.2))
    with pytest.raises(ParameterError, match="reading"):
        decide_parallelepiped([0, 2, 1], [0, -3, 1], 0.2, reading="entry")
    with pytest.raises(StateError, match="not finite"):
        decide_parallelepiped([0, 2, np.nan], [0, -3, 1], 0.2)


def test_first_contact_coordinate_on_the_crossed_plane_is_exact_regression():
    # Regression: at R = 0 the crossed coordinate was computed (about 1e-17, either sign),
    # and sign(noise) set a full weight of ±1 on that axis.
    p0, v0 = draw_throws(2000, np.random.default_rng(4))
    vals = first_position_values(p0, v0, 0.0, reading="first-contact")
    assert ((vals == 0.0).sum(axis=1) >= 1).all()
