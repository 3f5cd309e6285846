"""Reward functions (thesis eq. 3.9, 3.11; seed 000 eq. 6) and tolerance schedules (eq. 3.6-3.7)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ctr_sim.envs import rewards
from ctr_sim.envs.tolerance import ToleranceSchedule, exponential, linear


def test_dense_and_sparse():
    e = np.array([0.0005, 0.001, 0.0030])
    np.testing.assert_allclose(rewards.dense(e, 0.001), [0, 0, -0.003])
    np.testing.assert_allclose(rewards.dense(e, 0.001, scale=1000), [0, 0, -3.0])
    np.testing.assert_allclose(rewards.sparse(e, 0.001), [0, 0, -1])


def test_depth_bonus_pays_for_landing_deep():
    e = np.array([0.0, 0.00025, 0.001, 0.0011])
    np.testing.assert_allclose(rewards.depth_bonus(e, 0.001, 10.0), [10.0, 7.5, 0.0, 0.0])
    np.testing.assert_allclose(rewards.compute("dense", e, 0.001, scale=1000, success_bonus=10.0),
                               [10.0, 7.5, 0.0, -1.1])
    np.testing.assert_allclose(rewards.compute("sparse", e, 0.001), rewards.sparse(e, 0.001))


def test_normalised_reward_seed000_eq6():
    e = np.array([0.01])
    dq = np.array([[0.001, 0, 0, 0.1, 0, 0]])
    rng = np.array([0.1, 0.05, 0.02, 2 * np.pi, 2 * np.pi, 2 * np.pi])
    expected = -(1 / 0.2) * 0.01 - (1 / np.sqrt(6)) * np.sqrt((0.001 / 0.1) ** 2 + (0.1 / (2 * np.pi)) ** 2)
    np.testing.assert_allclose(rewards.normalised(e, dq, rng, 0.2), [expected])
    with pytest.raises(ValueError):
        rewards.compute("bogus", e, 0.001)


def test_linear_schedule_eq36():
    s = ToleranceSchedule("linear", 0.020, 0.001, 150_000)
    assert s(0) == pytest.approx(0.020)
    assert s(75_000) == pytest.approx(0.0105)
    assert s(150_000) == pytest.approx(0.001)
    assert s(300_000) == pytest.approx(0.001)  # held at the final value (seed 003)


def test_exponential_schedule_eq37():
    s = ToleranceSchedule("exponential", 0.020, 0.001, 150_000)
    r = 1 - (0.001 / 0.020) ** (1 / 150_000)
    assert s(10_000) == pytest.approx(0.020 * (1 - r) ** 10_000)
    assert s(150_000) == pytest.approx(0.001)
    assert s(75_000) == pytest.approx(np.sqrt(0.020 * 0.001))  # geometric mean halfway


def test_constant_and_from_any():
    assert ToleranceSchedule.from_any(0.003)(1e9) == pytest.approx(0.003)
    assert ToleranceSchedule.from_any(None) == ToleranceSchedule("linear", 0.020, 0.001, 150_000)
    with pytest.raises(ValueError):
        ToleranceSchedule("quadratic")


def test_end_is_the_tolerance_training_last_used():
    """A constant schedule ignores `final` (a left-over from a linear config overridden with
    kind=constant): its end, the δ a deployed policy observes, is δ(0), not `final`."""
    for s in (ToleranceSchedule("constant", 0.001, 0.0005, 4_000_000),
              ToleranceSchedule("linear", 0.020, 0.0005, 4_000_000),
              ToleranceSchedule("exponential", 0.020, 0.0005, 4_000_000)):
        assert s.end == pytest.approx(float(s(1e12)))
    assert ToleranceSchedule("constant", 0.001, 0.0005, 0).end == 0.001


@given(st.floats(1e-4, 0.05), st.floats(1e-4, 0.05), st.integers(1, 10**7), st.floats(0, 2e7))
def test_schedules_monotone_and_bounded(a, b, n, t):
    for f in (linear, exponential):
        v = float(f(t, a, b, n))
        assert min(a, b) * (1 - 1e-9) <= v <= max(a, b) * (1 + 1e-9)
        v2 = float(f(t + 1000, a, b, n))
        assert (v2 - v) * (b - a) >= -1e-15
