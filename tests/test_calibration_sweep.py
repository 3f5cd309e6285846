"""The calibration sweep (ctr_policy.calibration_sweep): poses visited before tracking so that the tubes
can be fitted, every move inside the constraints and snap-free on plants it was never checked on."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ctr_description import load_robot
from ctr_description.constraints import is_feasible, project, sample
from ctr_policy.calibration_sweep import (
    SweepError,
    SweepPlan,
    SweepRun,
    goal_near,
    plan_sweep,
    relative_rotation,
    step_toward,
)
from ctr_policy.online_calibration import BackgroundCalibration
from ctr_sim.kinematics import Cosserat
from ctr_sim.plant import perturbed_robot
from ctr_sim.stability_guard import StabilityGuard

RIG = load_robot("rig_3tube")
CHECK = np.r_[np.full(3, 1e-3), np.full(3, math.radians(5.0))]  # the guard's resolution (thesis step limits)
FINE = np.minimum(CHECK, RIG.velocity_limits * 0.01)  # what the node commands per 100 Hz period
HOME = project(RIG, RIG.home_configuration)


@pytest.fixture(scope="module")
def sweep() -> tuple[SweepPlan, np.ndarray]:
    """A short sweep from home and the commands that run it at the rig's speed."""
    plan = plan_sweep(RIG, HOME, CHECK, poses=8, speed=RIG.velocity_limits, seed=3)
    run, q, out = SweepRun(RIG, plan, FINE), HOME, []
    while (c := run.command(q)) is not None:
        out.append(c)
        q = c
        assert len(out) < 20_000
    return plan, np.array(out)


def test_a_sweep_stays_feasible_within_its_step_and_relative_rotations(sweep):
    plan, commands = sweep
    assert len(plan.poses) == 8 and plan.stability > plan.margin
    assert np.all(is_feasible(RIG, commands))
    steps = np.abs(np.diff(np.vstack([HOME, commands]), axis=0))
    assert np.all(steps <= FINE + 1e-12)
    # the relative rotations as the joints read them (unwrapped: what the model sees) stay within the bound
    a = commands[:, 3:]
    assert np.max(np.abs(a[:, 1:] - a[:, :1])) <= 1.5 + 1e-9
    assert np.all(relative_rotation(RIG, plan.poses) <= 1.5 + 1e-9)
    # it moved: every pose visited, spread over the translations
    assert np.ptp(commands[:, :3], axis=0).min() > 5e-3


def test_a_sweep_leads_late_readings_by_its_lead_along_the_line():
    """Each command lies `lead` ahead of the measured joints on the line to the pose (a robot whose
    readings come late still moves at full speed), and a pose counts as reached within `reach`."""
    plan = plan_sweep(RIG, HOME, CHECK, poses=1, seed=2)
    lead = RIG.velocity_limits * 0.3
    run = SweepRun(RIG, plan, lead, reach=FINE)
    c = run.command(HOME)
    d = goal_near(RIG, HOME, plan.poses[0]) - HOME
    assert np.isclose(np.max(np.abs(c - HOME) / lead), 1.0) and np.allclose(c - HOME, d * ((c - HOME)[0] / d[0]))
    near = plan.poses[0] + 0.5 * FINE
    assert run.command(near) is None and run.done  # within reach: the last pose is done


@pytest.mark.parametrize("plant_seed", [1002, 1004])
def test_no_command_of_a_sweep_snaps_a_plant_it_was_not_checked_on(sweep, plant_seed):
    _, commands = sweep
    guard = StabilityGuard(perturbed_robot(RIG, plant_seed, 0.2), margin=0.0)
    q = HOME
    for c in commands[::5]:  # every fifth command: sub-steps of the guard's own resolution
        r = guard.check_path(q, c)
        assert r.fraction == 1.0, r.reason
        q = c


def test_the_poses_of_a_sweep_identify_a_perturbed_plant(sweep):
    """Fitted on the tips a ±20 % plant shows along the sweep, the tubes predict it at random poses."""
    _, commands = sweep
    truth = perturbed_robot(RIG, 1002, 0.2)
    tips = Cosserat(truth, warm_start=False).tip_position(commands)
    clock = [0.0]
    cal = BackgroundCalibration(RIG, "cosserat", CHECK, min_samples=150, max_fits=0, clock=lambda: clock[0])
    for q, tip in zip(commands, tips, strict=True):
        cal.offer(q, tip)
    assert cal.poll() is None and not cal.busy  # max_fits 0: nothing fits until asked
    cal.request()
    adopted = None
    for _ in range(600):
        adopted = adopted or cal.poll()
        if cal.answered is not None:
            break
        cal._worker.join(0.1)
    report = cal.answered
    assert report is not None and report.adopted and adopted is not None, report
    qs = sample(RIG, 100, np.random.default_rng(7))
    truth_tips = Cosserat(truth, warm_start=False).tip_position(qs)
    err = {name: float(np.median(np.linalg.norm(Cosserat(r, warm_start=False).tip_position(qs) - truth_tips, axis=1)))
           for name, r in (("description", RIG), ("fitted", cal.current))}
    assert err["description"] > 1e-3 and err["fitted"] < 0.05 * err["description"], err


angles = st.floats(-20.0, 20.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(st.lists(angles, min_size=6, max_size=6), st.lists(angles, min_size=6, max_size=6))
def test_goal_near_is_the_goal_with_short_relative_turns(qa, ga):
    q = np.r_[HOME[:3], qa[:3]]
    goal = np.r_[HOME[:3], ga[:3]]
    g = goal_near(RIG, q, goal)
    turns = (g[3:] - goal[3:]) / (2 * np.pi)
    assert np.allclose(turns, np.round(turns), atol=1e-9)  # the same rotations, whole turns apart
    assert abs(g[3] - q[3]) <= np.pi + 1e-9
    assert np.all(np.abs((g[4:] - g[3]) - (q[4:] - q[3])) <= np.pi + 1e-9)
    c = step_toward(RIG, q, goal, FINE)
    d, dc = g - q, c - q
    assert np.all(np.abs(dc) <= FINE + 1e-12)
    k = np.argmax(np.abs(d))
    assert np.allclose(dc, d * (dc[k] / d[k]) if d[k] else 0.0, atol=1e-9)  # on the straight line


def test_a_pose_the_guard_holds_is_skipped_after_patience():
    plan = plan_sweep(RIG, HOME, CHECK, poses=2, seed=1)
    run = SweepRun(RIG, plan, FINE, patience=3)
    for _ in range(3):
        run.command(HOME)
        run.sent(0.0)  # held where it is
    assert run.index == 1 and run.skipped == 1
    c = run.command(HOME)
    run.sent(0.5)
    assert run.index == 1 and np.all(np.abs(c - HOME) <= FINE + 1e-12)


def test_a_robot_resting_short_of_a_pose_goes_on_to_the_next_one_only_when_near():
    """A bridge that keeps a carriage clear of its switch stops the joints a fraction of a millimetre
    short of a pose: after `settle` ticks at rest within `lead` of it, the next pose is commanded. A
    robot at rest far from its pose (disarmed) is not passed through the plan."""
    plan = plan_sweep(RIG, HOME, CHECK, poses=2, seed=1)
    lead = RIG.velocity_limits * 0.3
    short = plan.poses[0] + np.r_[2e-4, 0.0, 0.0, 0.0, 0.0, 0.0]  # 0.2 mm short: beyond reach, within lead
    run = SweepRun(RIG, plan, lead, reach=FINE, settle=5)
    for _ in range(5):
        assert run.index == 0
        run.command(short)
    c = run.command(short)
    assert run.index == 1 and run.short == 1 and run.skipped == 0
    assert np.allclose(c, step_toward(RIG, short, plan.poses[1], lead))
    far = SweepRun(RIG, plan, lead, reach=FINE, settle=5)
    start = plan.poses[0] + 2.0 * lead  # at rest 2 leads away: not near enough to count
    for _ in range(20):
        far.command(start)
    assert far.index == 0 and far.short == 0


def test_plan_sweep_refuses_what_it_cannot_do():
    with pytest.raises(SweepError, match="no snap-free move"):
        plan_sweep(RIG, HOME, CHECK, poses=2, margin=1e6, candidates=2)
    with pytest.raises(ValueError, match="max_relative"):
        plan_sweep(RIG, HOME, CHECK, max_relative=2.0)
    with pytest.raises(ValueError, match="step"):
        plan_sweep(RIG, HOME, CHECK[:3])


def test_a_calibrated_controller_acts_on_the_fitted_tubes():
    from ctr_policy.control_state import ControlLimits, ControlState
    from ctr_policy.controllers import Controller
    from ctr_policy.online_calibration import CalibratedController

    class Recorder(Controller):
        name = "recorder"

        def __init__(self):
            self.models, self.recalibrations = [], 0

        def delta(self, state, model, limits):
            self.models.append(model)
            return np.zeros_like(state.q)

        def recalibrated(self, table=None):
            self.recalibrations += 1

    fitted = perturbed_robot(RIG, 1002, 0.2)
    inner = Recorder()
    ctrl = CalibratedController(inner, fitted)
    state = ControlState(HOME[None], np.zeros((1, 3)), np.zeros((1, 3)))
    for _ in range(2):
        ctrl.delta(state, Cosserat(RIG, warm_start=False), ControlLimits(RIG, CHECK))
    assert all(m.robot is fitted and m.name == "cosserat" for m in inner.models)
    assert inner.recalibrations == 1  # once, when it first got the fitted model


def test_ctr_eval_runs_the_sweep_on_the_plant_and_reports_the_fit():
    from ctr_policy.evaluate import evaluate
    from ctr_sim.plant import PlantSpec

    out = evaluate(["dls"], ["targeting"], targets=4, seed=0, model="cosserat", progress=False, max_steps=60,
                   plant=PlantSpec(perturb=0.2, perturb_seed=1002), calibration_sweep=6)
    rep = out["results"]["calibration_sweep"]
    assert rep["adopted"] and rep["poses"] == 6, rep
    assert rep["median_fitted_m"] < 0.05 * rep["median_nominal_m"], rep
    assert 0 < rep["samples"] <= rep["commands"] and rep["least_stability"] > 0.1
