"""Online calibration (ctr_policy.online_calibration): the controller's tubes fitted to the motion it
observes on a plant whose tubes differ from the description (issue 12: parameter error ±20 %)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ctr_description import load_robot
from ctr_description.constraints import is_feasible, sample
from ctr_policy.calibration_sweep import sweep_commands
from ctr_policy.control_state import ControlLimits, ControlState
from ctr_policy.controllers import Controller, FeedbackDLSController, GuardedController
from ctr_policy.online_calibration import CalibratingController, OnlineCalibration, continue_branch
from ctr_sim.kinematics import Cosserat
from ctr_sim.plant import perturbed_robot
from ctr_sim.stability_guard import StabilityGuard

RIG = load_robot("rig_3tube")
PLANT = perturbed_robot(RIG, 1001, 0.2)  # curved lengths 12-19 % short, outer precurvatures 14-17 % low
STEP = np.r_[np.full(3, 1e-3), np.full(3, math.radians(5.0))]


def _observed(robot, n: int, seed: int, noise: float = 0.0):
    rng = np.random.default_rng(seed)
    q = sample(RIG, n, rng)
    tip = Cosserat(robot, warm_start=False).tip_position(q)
    return q, tip + rng.normal(0.0, noise, tip.shape)


def _median_error(robot, q, tip) -> float:
    return float(np.median(np.linalg.norm(Cosserat(robot, warm_start=False).tip_position(q) - tip, axis=1)))


def test_a_fit_to_a_perturbed_plant_predicts_unseen_tips_and_is_adopted():
    cal = OnlineCalibration(RIG, "cosserat", max_samples=150)
    q, tip = _observed(PLANT, 150, 0, noise=2.5e-4)
    cal.add(q, tip)
    r, msg = cal.fit()
    assert r is not None, msg
    assert cal.worth_adopting(r)
    q2, tip2 = _observed(PLANT, 100, 1)  # configurations no fit saw, true tips
    before, after = _median_error(RIG, q2, tip2), _median_error(r.robot, q2, tip2)
    assert before > 3e-3 and after < 0.2 * before, (before, after)
    assert r.robot.limits == RIG.limits  # the joint constraints never move


@pytest.mark.parametrize("plant_seed", [1000, 1002, 1003])
def test_fits_to_random_poses_find_the_plant_not_a_local_minimum(plant_seed):
    # fitted on every pose from the datasheet these stopped 0.7-1.9 mm (held-out median) off
    plant = perturbed_robot(RIG, plant_seed, 0.2)
    cal = OnlineCalibration(RIG, "cosserat", max_samples=300)
    cal.add(*_observed(plant, 300, 20))
    r, msg = cal.fit()
    assert r is not None, msg
    q2, tip2 = _observed(plant, 100, 21)
    assert _median_error(r.robot, q2, tip2) < 0.02 * _median_error(RIG, q2, tip2), msg


def test_a_plant_as_described_is_not_recalibrated():
    cal = OnlineCalibration(RIG, "cosserat", max_samples=80)
    cal.add(*_observed(RIG, 80, 2, noise=2.5e-4))
    r, msg = cal.fit()
    assert r is not None, msg
    assert not cal.worth_adopting(r)  # no held-out gain beyond the noise: keep the datasheet


def test_the_reservoir_is_bounded_uniform_and_skips_dropouts():
    cal = OnlineCalibration(RIG, "cosserat", max_samples=50, seed=3)
    q, tip = _observed(RIG, 400, 4)
    tip[::7] = np.nan  # a tracker dropout every seventh sample
    for k in range(0, 400, 40):
        cal.add(q[k:k + 40], tip[k:k + 40])
    assert cal.n_samples == 50 and cal.seen == 400 - len(range(0, 400, 7))
    kept = np.array([int(np.flatnonzero(np.all(q == row, axis=1))[0]) for row in cal._q])
    assert np.isfinite(cal._tip).all()
    assert kept.min() < 100 and kept.max() > 300  # early and late motion both kept
    with pytest.raises(ValueError):
        OnlineCalibration(RIG, "cosserat", max_samples=4)
    with pytest.raises(ValueError):
        CalibratingController(FeedbackDLSController(), min_samples=500, max_samples=400)


class _Recorder(Controller):
    """An inner controller that remembers the tubes it was handed and holds still."""

    def __init__(self):
        self.robots = []

    def delta(self, state, model, limits):
        self.robots.append(model.robot)
        return np.zeros_like(state.q)


def test_the_inner_controller_gets_the_calibrated_tubes_once_a_fit_is_adopted():
    inner = _Recorder()
    ctrl = CalibratingController(inner, first_fit=3, refit_every=100, min_samples=60, max_samples=90)
    nominal = Cosserat(RIG, warm_start=False)
    limits = ControlLimits(RIG, STEP)
    for k in range(5):
        q, tip = _observed(PLANT, 30, 10 + k)
        dq = ctrl.delta(ControlState(q, tip, tip), nominal, limits)
        assert is_feasible(RIG, q + dq).all()
    assert [r is RIG for r in inner.robots] == [True, True, False, False, False]
    assert len(ctrl.reports) == 1 and ctrl.reports[0].adopted and ctrl.reports[0].samples == 90
    cal = ctrl.calibrated_robot
    bend = [t.precurvature * t.curved_length for t in (cal.tubes[0], PLANT.tubes[0], RIG.tubes[0])]
    assert abs(bend[0] - bend[1]) < 0.05 * bend[1] < 0.5 * abs(bend[2] - bend[1]), bend  # the inner tube's arc
    ctrl.reset()
    assert ctrl.calibrated_robot is None and len(ctrl.reports) == 1  # a new plant starts nominal


def test_a_rebased_guard_keeps_each_row_on_its_branch():
    # tubes 2 turned by 170 deg: near the fold, on the wound branch a cold start does not find at 190 deg
    q0 = np.array([[-0.2529, -0.1501, -0.0625, 0.0, 0.0, 0.0]])
    g = StabilityGuard(RIG, margin=0.0)
    q = q0.copy()
    for a in np.radians(np.arange(10.0, 171.0, 10.0)):
        nxt = q0.copy()
        nxt[0, 4] = a
        frac, _, _ = g.fractions(q, nxt)
        q = q + frac[:, None] * (nxt - q)
    same = g.rebased(RIG, q)
    np.testing.assert_allclose(same.uz0, g.uz0, atol=1e-8)
    np.testing.assert_allclose(same.tip, g.tip, atol=1e-9)
    near = g.rebased(perturbed_robot(RIG, 7, 0.02), q)  # tubes 2 % off: the same branch, a little moved
    assert near._known.all() and np.max(np.abs(near.uz0 - g.uz0)) < 0.1 * np.max(np.abs(g.uz0)) + 1e-3
    # GuardedController rebases its guard when it is handed other tubes
    ctrl = GuardedController(_Recorder(), margin=0.0)
    ctrl.delta(ControlState(q, np.zeros((1, 3)), np.zeros((1, 3))), Cosserat(RIG), ControlLimits(RIG, STEP))
    first = ctrl._guard
    ctrl.delta(ControlState(q, np.zeros((1, 3)), np.zeros((1, 3))), Cosserat(PLANT), ControlLimits(RIG, STEP))
    assert ctrl._guard is not first and ctrl._guard.robot is PLANT


def test_refitted_tubes_start_on_the_branch_the_tubes_are_on_not_where_a_cold_solve_lands():
    # where seed 0's calibration sweep on plant 1002 ends: two equilibria 10.6 mm apart; the plant, moved
    # there through the sweep, is on u_z(0) = -3.4 m^-1, a cold solve takes -20.8
    tubes = perturbed_robot(RIG, 1002, 0.2)
    q = np.array([-0.28687, -0.12270, -0.06951, 5.57291, 4.27918, 4.69587])
    described = Cosserat(tubes)
    on = described.solve(q[None], initial_guess=np.array([[-3.4, 1.0, 0.0]]), n_points=None)
    assert on.converged[0] and on.uz0[0, 0] == pytest.approx(-3.37, abs=0.05)
    for refit in (tubes, perturbed_robot(tubes, 7, 0.02)):
        cold = Cosserat(refit).solve(q[None], n_points=None)
        assert np.linalg.norm(cold.position[0] - on.position[0]) > 5e-3  # the premise: a cold start jumps
        model = Cosserat(refit)
        continue_branch(model, described, q)
        tip = model.tip_position(q[None])[0]
        assert np.linalg.norm(tip - on.position[0]) < 1e-3  # the same branch, moved a little by the refit
        assert model.solve(q[None], n_points=None).uz0[0, 0] == pytest.approx(-3.37, abs=0.1)


def test_samples_on_another_branch_than_the_fit_finds_are_left_out_and_the_folds_stay_the_plants():
    # seed 0's sweep on plant 1002 ends where the tubes have two equilibria: the plant, following its
    # branch, is 10.6 mm from where a cold solve puts it. Kept, those samples moved the fitted fold
    # (held-out median 0.061 mm, stability 1.06 where the plant's is 0.39); left out, the fit is exact
    tubes = perturbed_robot(RIG, 1002, 0.2)
    _, commands = sweep_commands(RIG, STEP, 20, 1.5, 0)
    plant = Cosserat(tubes)
    tips = np.array([plant.tip_position(c[None])[0] for c in commands])
    cold = Cosserat(tubes, warm_start=False).tip_position(commands)
    assert np.count_nonzero(np.linalg.norm(tips - cold, axis=1) > 5e-3) >= 1  # the premise
    cal = OnlineCalibration(RIG, "cosserat", seed=0)
    cal.add(commands, tips)
    r, msg = cal.fit(seed=0)
    assert r is not None and "on another branch" in msg, msg
    assert cal.median_error(r.robot, r.test) < 1e-5
    # wound tubes, where the folds are: the fitted stability measure is the plant's
    q = np.array([-0.286, -0.12, -0.056, 7.6, 6.9, 3.89])
    fitted, truth = (Cosserat(t).solve(q[None], initial_guess=plant.solve(q[None], n_points=None).uz0,
                                       n_points=None) for t in (r.robot, tubes))
    assert fitted.stability[0] == pytest.approx(truth.stability[0], abs=0.05)
