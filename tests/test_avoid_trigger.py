"""The decision trigger of §2: four measurements and the sphere of radius r within t."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from avoid.errors import ParameterError, StateError
from avoid.trajectories import draw_throws, position_at
from avoid.trigger import TriggerConfig, should_trigger


def test_trigger_agrees_with_dense_sampling():
    p0, v0 = draw_throws(300, np.random.default_rng(11))
    cfg = TriggerConfig(fear_radius_m=0.5, reaction_time_s=0.4)
    got = should_trigger(p0, v0, 4, cfg)
    t = np.linspace(0.0, 0.4, 4001)
    dist = np.linalg.norm(position_at(p0[:, None, :], v0[:, None, :], t[None, :]), axis=2)
    margin = np.abs(dist.min(axis=1) - 0.5) > 1e-4  # away from the sphere's surface
    np.testing.assert_array_equal(got[margin], (dist.min(axis=1) <= 0.5)[margin])
    assert 0.05 < got.mean() < 0.95  # both outcomes occur in this sample


@settings(max_examples=100, deadline=None)
@given(st.floats(0.05, 2.0), st.floats(0.05, 2.0), st.integers(0, 10))
def test_trigger_is_monotone_in_radius_time_and_count(r, t, n):
    p0, v0 = draw_throws(40, np.random.default_rng(1))
    base = should_trigger(p0, v0, n, TriggerConfig(r, t))
    assert (should_trigger(p0, v0, n, TriggerConfig(1.5 * r, t)) >= base).all()
    assert (should_trigger(p0, v0, n, TriggerConfig(r, 1.5 * t)) >= base).all()
    assert (should_trigger(p0, v0, n + 1, TriggerConfig(r, t)) >= base).all()
    if n < 4:
        assert not base.any()


def test_per_state_measurement_counts():
    p = [[0.0, 2.0, 0.5], [0.0, 2.0, 0.5]]
    v = [[0.0, -5.0, 1.5], [0.0, -5.0, 1.5]]
    assert should_trigger(p, v, np.array([3, 4])).tolist() == [False, True]


def test_ball_at_rest_triggers_only_when_it_will_fall_into_the_sphere():
    assert should_trigger([0.0, 0.0, 0.6], [0.0, 0.0, 0.0], 5).tolist() == [True]
    assert should_trigger([0.0, 2.0, 0.0], [0.0, 0.0, 0.0], 5).tolist() == [False]


def test_never_approaching_ball_does_not_trigger():
    assert should_trigger([0.0, 2.0, 0.5], [0.0, 3.0, 1.0], 10).tolist() == [False]


def test_bad_input():
    with pytest.raises(ParameterError, match="fear_radius_m"):
        TriggerConfig(fear_radius_m=0.0)
    with pytest.raises(ParameterError, match="reaction_time_s"):
        TriggerConfig(reaction_time_s=float("nan"))
    with pytest.raises(ParameterError, match="whole numbers"):
        should_trigger([0, 2, 1], [0, -3, 1], 4.5)
    with pytest.raises(ParameterError, match="one per state"):
        should_trigger([[0, 2, 1]] * 2, [[0, -3, 1]] * 2, [4, 4, 4])
    with pytest.raises(StateError):
        should_trigger([0, 2, float("inf")], [0, -3, 1], 4)
