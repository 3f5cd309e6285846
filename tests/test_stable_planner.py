"""Snap-free planning on the exact (Cosserat) model (ctr_policy.stable_planner) and the hybrid that
plans with it behind the stability guard (issue 12, item 3)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ctr_description import load_robot
from ctr_description.constraints import is_feasible, sample
from ctr_policy import protocols
from ctr_policy.controllers import GuardedController, HybridController, PolicyController
from ctr_policy.stable_planner import candidate_goals, follow_paths, plan_stable_goals, wrap
from ctr_sim.kinematics import Cosserat
from ctr_sim.stability_guard import SNAP_JUMP, StabilityGuard, ensemble_params
from ctr_sim.workspace import Workspace

RIG = load_robot("rig_3tube")
STEP = np.r_[np.full(3, 1e-3), np.full(3, math.radians(5.0))]
SNAP_Q = np.array([-0.2529, -0.1501, -0.0625, 0.0, 0.0, 0.0])  # tube 2 turned alone snaps near 184° (test_snapping)
COSSERAT_POLICY = "ctr_policy/ctr_policy/policies/rig_3tube_ppo_cosserat"


@pytest.fixture(scope="module")
def model():
    return Cosserat(RIG, warm_start=False)


@pytest.fixture(scope="module")
def table():
    return Workspace.for_robot(RIG, "cosserat", samples=20_000)


def test_a_path_across_the_fold_is_refused_and_one_short_of_it_accepted(model):
    short, across = SNAP_Q.copy(), SNAP_Q.copy()
    short[4], across[4] = math.radians(150.0), math.radians(200.0)
    ok, least, tip = follow_paths(model, np.array([SNAP_Q, SNAP_Q]), np.array([short, across]), STEP, margin=0.1)
    assert ok.tolist() == [True, False]
    assert least[0] >= 0.1
    np.testing.assert_allclose(tip[0], model.solve(short[None], initial_guess=None, n_points=None).position[0],
                               atol=SNAP_JUMP)


def test_candidates_turn_the_short_way_round(table):
    rng = np.random.default_rng(2)
    q = sample(RIG, 5, rng)
    q[:, 3:] += 2 * np.pi * rng.integers(-2, 3, size=(5, 3))  # unbounded rotations, several turns out
    cand, dist = candidate_goals(table, RIG, q, table.points[:5] + 1e-4, 4)
    assert cand.shape == (5, 4, 6) and np.all(dist >= 0)
    assert np.all(np.abs(cand[..., 3:] - q[:, None, 3:]) <= np.pi + 1e-12)
    # the same equilibria as the sampled configurations: whole turns only
    raw = table.configurations[table.tree.query(table.points[:5] + 1e-4, k=4)[1]]
    np.testing.assert_allclose(wrap(cand[..., 3:] - raw[..., 3:]), 0.0, atol=1e-9)


def test_plans_are_feasible_snap_free_and_end_near_the_goal(model, table):
    rng = np.random.default_rng(11)
    q = sample(RIG, 24, rng)
    goal = model.solve(sample(RIG, 24, rng), n_points=None).position
    plan = plan_stable_goals(model, RIG, q, goal, STEP, table, margin=0.1)
    assert plan.ok.mean() >= 0.9
    assert all(is_feasible(RIG, g) for g in plan.q_goal)
    ok, least, tip = follow_paths(model, q[plan.ok], plan.q_goal[plan.ok], STEP, margin=0.1)
    assert ok.all() and np.all(least >= 0.1)  # the tubes get there without snapping
    arrived = np.linalg.norm(tip - goal[plan.ok], axis=1)
    np.testing.assert_allclose(arrived, plan.error[plan.ok], atol=1e-9)
    assert np.median(arrived) < 3e-3  # a sampled table: the refinement finishes from there
    np.testing.assert_array_equal(plan.q_goal[~plan.ok], q[~plan.ok])  # no path: stay


def test_guard_starts_from_the_equilibrium_the_tubes_are_on(model):
    """Its first check solves where the robot is (cold, as the tubes were found), not Newton from zero at
    the command, which lands on another equilibrium at some configurations."""
    rng = np.random.default_rng(4)
    q = sample(RIG, 40, rng)
    guard = StabilityGuard(RIG, 0.1)
    frac, _, _ = guard.fractions(q, q)
    cold = model.solve(q, n_points=None)
    np.testing.assert_allclose(guard.tip, cold.position, atol=1e-9)
    np.testing.assert_array_equal(frac, 1.0)


def test_hybrid_behind_the_guard_reaches_cosserat_targets_without_snapping():
    """Regression guard of the shipped Cosserat policy's deployed form (hybrid + guard), small sample."""
    ctrl = GuardedController(HybridController(PolicyController.from_dir(COSSERAT_POLICY)), 0.1)
    r = protocols.targeting(ctrl, n_targets=24, seed=3, max_steps=100, env={"model": "cosserat"})
    m = r["metrics"]
    assert m["snaps"] == 0
    assert m["success_rate"] >= 0.9, m


def test_ensemble_parameters_are_the_nominal_tubes_and_seeded_perturbations():
    assert ensemble_params(RIG, 1) is None
    p = ensemble_params(RIG, 5, spread=0.2, seed=3)
    assert all(v.shape == (5, 3) for v in p.values())
    np.testing.assert_allclose(p["kappa"][0], RIG.precurvatures)
    ratio = p["kappa"][1:] / RIG.precurvatures
    assert np.all((ratio >= 0.8) & (ratio <= 1.2)) and np.ptp(ratio) > 0.05
    np.testing.assert_allclose(ensemble_params(RIG, 5, spread=0.2, seed=3)["kb"], p["kb"])  # deterministic
    with pytest.raises(ValueError, match="ensemble"):
        StabilityGuard(RIG, ensemble=0)


def test_ensemble_guard_keeps_every_plant_of_it_off_its_fold(model):
    """Turning tube 2 towards the fold: the ensemble guard stops no later than the nominal one, and none
    of its plants, followed along the commands it let through, snaps."""
    members = 4
    params = ensemble_params(RIG, members)
    stops = {}
    for k in (1, members):
        guard = StabilityGuard(RIG, margin=0.1, ensemble=k)
        q = SNAP_Q.copy()
        sol = model.solve(np.repeat(q[None], members, 0), n_points=None, params=params)
        v, tip = sol.uz0, sol.position
        for _ in range(45):
            res = guard.check(q, q + np.r_[0, 0, 0, 0, math.radians(5.0), 0])
            s = model.solve(np.repeat(res.command[None], members, 0), initial_guess=v, n_points=None, params=params)
            jumped = np.linalg.norm(s.position - tip, axis=1) > SNAP_JUMP
            if k == members:
                assert s.followed.all() and not jumped.any() and np.all(s.stability > 0), math.degrees(res.command[4])
            q, v, tip = res.command, s.uz0, s.position
        stops[k] = math.degrees(q[4])
    assert stops[members] <= stops[1] + 1e-9
    assert stops[members] > 90  # cautious, not frozen
