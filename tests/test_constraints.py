"""Joint constraints: feasibility, exact Euclidean projection, uniform sampling; any number of tubes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize
from synthetic import make_robot

from ctr_description import constraints as C
from ctr_description import load_robot

RIG = load_robot("rig_3tube")


def test_sample_is_feasible_and_covers_the_box():
    rng = np.random.default_rng(0)
    q = C.sample(RIG, 50_000, rng)
    assert q.shape == (50_000, 6)
    assert C.is_feasible(RIG, q).all()
    ell = q[:, :3] + RIG.lengths
    lo, hi, _, _ = C.translation_bounds(RIG)
    # reaches close to every bound, so nothing is cut off
    np.testing.assert_allclose(ell.min(0), lo, atol=2e-3)
    np.testing.assert_allclose(ell.max(0), hi, atol=2e-3)
    assert np.abs(q[:, 3:]).max() <= np.pi


def test_sample_is_uniform_against_plain_rejection():
    """The tightened-box sampler has the same distribution as naive rejection from the raw limits."""
    rng = np.random.default_rng(1)
    q = C.sample(RIG, 40_000, rng)[:, :3] + RIG.lengths
    raw = np.array(RIG.limits.exposed_length)
    x = raw[:, 0] + (raw[:, 1] - raw[:, 0]) * rng.random((400_000, 3))
    x = x[C.is_feasible(RIG, np.concatenate([x - RIG.lengths, np.zeros_like(x)], axis=1))][:40_000]
    for k in range(3):  # two-sample comparison of the marginals via deciles
        qs = np.quantile(x[:, k], np.linspace(0.1, 0.9, 9))
        np.testing.assert_allclose(np.quantile(q[:, k], np.linspace(0.1, 0.9, 9)), qs, atol=1.5e-3)


def test_batch_shapes():
    q = C.sample(RIG, (4, 5), np.random.default_rng(2))
    assert q.shape == (4, 5, 6)
    assert C.is_feasible(RIG, q).shape == (4, 5)
    assert C.project(RIG, q).shape == (4, 5, 6)
    assert C.is_feasible(RIG, q[0, 0]) is True


def test_each_violation_is_detected():
    q = C.sample(RIG, 1, np.random.default_rng(3))[0]
    assert C.is_feasible(RIG, q)
    changes = [
        (0, -RIG.lengths[0] + 0.200),  # inner sticks out 200 mm > 104.7
        (2, 0.001),  # beta > 0
        (1, -RIG.lengths[1] + (q[0] + RIG.lengths[0]) + 0.001),  # middle tip past the inner tip
        (3, np.nan),
        (0, np.inf),
    ]
    for index, value in changes:
        b = q.copy()
        b[index] = value
        assert not C.is_feasible(RIG, b), (index, value)


def _slsqp(robot, x):
    lo, hi, dmin, dmax = C.translation_bounds(robot)
    n = robot.n_tubes
    e = x[:n] + robot.lengths
    cons = [{"type": "ineq", "fun": lambda y, i=i: y[i] - y[i + 1] - dmin[i]} for i in range(n - 1)]
    cons += [{"type": "ineq", "fun": lambda y, i=i: dmax[i] - (y[i] - y[i + 1])} for i in range(n - 1)]
    r = minimize(lambda y: ((y - e) ** 2).sum(), np.clip(e, lo, hi), bounds=list(zip(lo, hi, strict=True)),
                 constraints=cons, method="SLSQP", options={"ftol": 1e-16, "maxiter": 500})
    return ((r.x - e) ** 2).sum()


@pytest.mark.parametrize("n", [1, 2, 3, 4, 6])
def test_projection_is_feasible_idempotent_and_nearest(n):
    robot = RIG if n == 3 else make_robot(n, full_range=False)
    rng = np.random.default_rng(n)
    x = C.sample(robot, 300, rng) + rng.normal(0, 0.05, (300, 2 * n))
    p = C.project(robot, x)
    assert C.is_feasible(robot, p).all()
    np.testing.assert_allclose(C.project(robot, p), p, atol=1e-12)
    feasible = C.is_feasible(robot, x)
    np.testing.assert_allclose(p[feasible], x[feasible], atol=1e-12)
    d_proj = ((p - x)[:, :n] ** 2).sum(1)
    for k in range(20):  # no better point than the one SLSQP finds
        assert d_proj[k] <= _slsqp(robot, x[k]) + 1e-12


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-0.5, 0.5), min_size=6, max_size=6), st.integers(0, 2**31 - 1))
def test_projection_beats_every_feasible_point(x, seed):
    """Property: no feasible configuration is closer to x than project(x)."""
    x = np.array(x)
    p = C.project(RIG, x)
    assert C.is_feasible(RIG, p)
    others = C.sample(RIG, 200, np.random.default_rng(seed))
    others[:, 3:] = np.clip(x[3:], -np.inf, np.inf)  # rotations unbounded: compare translations
    assert np.linalg.norm(p - x) <= np.linalg.norm(others - x, axis=1).min() + 1e-12


def test_rotation_limits_clip_and_nan_is_refused():
    d = RIG.to_dict()
    d["joint_limits"]["rotation"] = [[-1.0, 1.0], None, [0.0, 0.5]]
    from ctr_description import robot_from_dict

    r = robot_from_dict(d)
    q = C.sample(r, 1000, np.random.default_rng(5))
    assert (np.abs(q[:, 3]) <= 1.0).all() and (q[:, 5] >= 0).all() and (q[:, 5] <= 0.5).all()
    x = q[0].copy()
    x[3], x[4], x[5] = 3.0, 10.0, -2.0
    p = C.project(r, x)
    assert p[3] == 1.0 and p[4] == 10.0 and p[5] == 0.0
    with pytest.raises(ValueError, match="NaN"):
        C.project(r, np.full(6, np.nan))
    with pytest.raises(ValueError, match="last dimension 6"):
        C.is_feasible(r, np.zeros(4))
