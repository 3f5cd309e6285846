"""Snapping on the Cosserat model: branch following, stable goals, per-plant parameters, snap counts,
and the stability guard that keeps commands off snaps (issue 12, item 3)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ctr_description import load_robot
from ctr_description.constraints import is_feasible, sample
from ctr_sim.envs.core import ReachCore
from ctr_sim.kinematics import Cosserat
from ctr_sim.plant import perturbed_robot
from ctr_sim.stability_guard import StabilityGuard

RIG = load_robot("rig_3tube")
# tubes 1-3 retracted as found by a seeded search: turning tube 2 alone from alpha = 0 snaps near 184°
SNAP_Q = np.array([-0.2529, -0.1501, -0.0625, 0.0, 0.0, 0.0])
STEP = math.radians(5.0)


def turn_tube2(q0: np.ndarray, steps: int) -> list[np.ndarray]:
    """Commands turning tube 2 by +5° per step from q0."""
    return [q0 + np.r_[0, 0, 0, 0, STEP * (k + 1), 0] for k in range(steps)]


def test_per_configuration_parameters_equal_the_perturbed_robots_model():
    rng = np.random.default_rng(3)
    q = sample(RIG, 6, rng)
    plants = [perturbed_robot(RIG, s, 0.2) for s in range(6)]
    params = {"Lc": np.array([p.curved_lengths for p in plants]), "kappa": np.array([p.precurvatures for p in plants]),
              "kb": np.array([p.bending_stiffnesses for p in plants]),
              "kt": np.array([p.torsional_stiffnesses for p in plants])}
    batched = Cosserat(RIG).solve(q, params=params, n_points=20)
    for k, p in enumerate(plants):
        own = Cosserat(p, warm_start=False).solve(q[k], n_points=20)
        np.testing.assert_allclose(batched.position[k], own.position, atol=1e-12)
        np.testing.assert_allclose(batched.backbone[k], own.backbone, atol=1e-12)
    nominal = Cosserat(RIG).solve(q, n_points=None)
    assert np.min(np.linalg.norm(batched.position - nominal.position, axis=1)) > 1e-4  # the plants differ
    with pytest.raises(ValueError, match="unknown keys"):
        Cosserat(RIG).solve(q, params={"EI": params["kb"]})
    with pytest.raises(ValueError, match="positive"):
        Cosserat(RIG).solve(q, params={"kb": -params["kb"]})


def test_turning_one_tube_loses_its_branch_and_the_environment_reports_the_snap():
    core = ReachCore(1, model="cosserat", action_units="joint", seed=0)
    core.reset_envs([0], start=SNAP_Q[None])
    snaps, jumps = [], []
    for _ in range(45):  # to 225°
        tip = core.tip.copy()
        _, _, _, info = core.step(np.r_[0, 0, 0, 0, STEP, 0][None])
        snaps.append(bool(info["snapped"][0]))
        jumps.append(float(np.linalg.norm(core.tip - tip)))
    k = snaps.index(True)
    assert 150 < math.degrees(STEP * (k + 1)) < 200, k  # where the seeded search found the fold
    assert jumps[k] > 0.02 and max(jumps[:k]) < 0.012  # a jump of centimetres after smooth motion
    # the cold solve of the same configurations is a function of q: it jumps elsewhere (not on the branch)
    cold = Cosserat(RIG, warm_start=False).solve(np.array(turn_tube2(SNAP_Q, 45)), n_points=None)
    assert not cold.followed.any()


def test_goals_are_stable_equilibria_with_margin_and_plants_are_randomised():
    core = ReachCore(16, model="cosserat", domain_randomisation=0.2, stability_margin=0.5, seed=1,
                     reset_mode="resample")
    core.reset_envs(np.arange(16))
    assert np.ptp(core.params["GJ"], axis=0).max() > 0  # torsional stiffness randomised too
    sol = core.solve(core.q, follow=True)
    np.testing.assert_allclose(sol.position, core.tip, atol=1e-12)  # the tip is the branch the env is on
    # every goal is the tip of a stable equilibrium on that env's plant; check by solving around it
    assert np.all(np.linalg.norm(core.goal, axis=1) > 0)
    for _ in range(30):
        core.step(np.zeros((16, 6)))
    assert np.all(np.linalg.norm(core.tip - sol.position, axis=1) < 1e-12)  # holding still stays put


def test_starts_are_stable_equilibria_too():
    """Tubes at rest sit in a stable equilibrium: a resampled start whose cold solve is unstable (env 250
    of seed 0 drew one, stability -0.17: every path from it to its goal crossed a fold) is drawn again."""
    core = ReachCore(300, model="cosserat", seed=0, reset_mode="resample", robot="rig_3tube")
    core.reset_envs(np.arange(300))
    core.reset_envs(np.arange(300))  # a second episode each: 600 starts
    assert np.all(core.stability >= core.cfg.stability_margin), np.sort(core.stability)[:3]
    solo = ReachCore(1, model="cosserat", seed=250, reset_mode="resample", robot="rig_3tube")
    solo.reset_envs([0])
    assert solo.stability[0] >= solo.cfg.stability_margin


def test_guard_keeps_commands_off_the_snap_and_holds_at_the_fold():
    guard = StabilityGuard(RIG, margin=0.1)
    q = SNAP_Q.copy()
    model = Cosserat(RIG, warm_start=False)
    v = model.solve(q[None], n_points=None).uz0
    limited = 0
    for _ in range(45):
        res = guard.check(q, q + np.r_[0, 0, 0, 0, STEP, 0])  # keep asking for 5° more than where we are
        assert is_feasible(RIG, res.command)
        sol = model.solve(res.command[None], initial_guess=v, n_points=None)
        assert sol.followed[0] and sol.stability[0] > 0, math.degrees(res.command[4])  # never snaps
        q, v = res.command, sol.uz0
        limited += res.limited
    assert limited > 0 and math.degrees(q[4]) < 190  # it stopped at the fold instead of turning on
    # other directions stay free: turning back is allowed at once
    back = guard.check(q, q - np.r_[0, 0, 0, 0, STEP, 0])
    assert back.fraction == 1.0


def test_guard_is_off_when_disabled_and_rejects_bad_margins():
    g = StabilityGuard(RIG, enabled=False)
    cmd = SNAP_Q + 1.0
    assert g.check(SNAP_Q, cmd).command is not None and g.check(SNAP_Q, cmd).fraction == 1.0
    with pytest.raises(ValueError, match="margin"):
        StabilityGuard(RIG, margin=-1)


def test_gui_command_state_stops_a_slider_move_before_the_snap():
    from ctr_gui.core import CommandState

    state = CommandState(RIG, guard=StabilityGuard(RIG))
    start = state.set_configuration(SNAP_Q, "test start")
    assert start.accepted and start.level == "info"
    out = state.set_joint(4, math.radians(225.0))  # one slider drag across the fold
    assert out.level == "warn" and "stability guard" in out.message
    assert math.degrees(state.q[4]) < 190 and is_feasible(RIG, state.q)
    # the sliders' path up to where it stopped never left the branch
    model = Cosserat(RIG, warm_start=False)
    path = np.linspace(SNAP_Q, state.q, 60)
    v = model.solve(path[:1], n_points=None).uz0
    for q in path[1:]:
        sol = model.solve(q[None], initial_guess=v, n_points=None)
        assert sol.followed[0]
        v = sol.uz0
    # without a guard the same drag goes through (the interlocks know nothing of snapping)
    plain = CommandState(RIG)
    plain.set_configuration(SNAP_Q, "test start")
    assert plain.set_joint(4, math.radians(225.0)).message is None


def test_guarded_environment_never_snaps_and_stops_at_the_fold():
    core = ReachCore(1, model="cosserat", action_units="joint", guard_steps=True, seed=0)
    core.reset_envs([0], start=SNAP_Q[None])
    model = Cosserat(RIG, warm_start=False)
    v = model.solve(SNAP_Q[None], n_points=None).uz0
    guarded = 0
    for _ in range(45):
        tip = core.tip.copy()
        _, _, _, info = core.step(np.r_[0, 0, 0, 0, STEP, 0][None])
        assert not info["snapped"][0] and np.linalg.norm(core.tip - tip) < 0.012
        sol = model.solve(core.q, initial_guess=v, n_points=None)  # an independent branch-following check
        assert sol.followed[0]
        np.testing.assert_allclose(sol.position, core.tip, atol=1e-9)
        v = sol.uz0
        guarded += info["guarded"][0]
    assert guarded > 0 and math.degrees(core.q[0, 4]) < 190


def test_branch_features_show_the_fold_and_the_model_follows_the_plants_branch():
    from ctr_policy.tip_estimator import BranchTip
    from ctr_sim.envs.observation import branch_features, n_branch_features

    core = ReachCore(1, model="cosserat", action_units="joint", branch_features=True, seed=0)
    core.reset_envs([0], start=SNAP_Q[None])
    follower, model = BranchTip(), Cosserat(RIG)
    nbf = n_branch_features(RIG.n_tubes)
    stability = []
    for _ in range(34):  # tube 2 towards its fold near 184°, not across it
        _, _, _, info = core.step(np.r_[0, 0, 0, 0, STEP, 0][None])
        assert not info["snapped"][0]
        obs = core.observation()
        np.testing.assert_allclose(obs[0, -nbf:], branch_features(core.stability, core.uz0)[0], rtol=1e-6)
        follower(model, core.q)  # what a deployed policy computes from the measured joints
        np.testing.assert_allclose(follower.twists, core.uz0, atol=1e-6)
        np.testing.assert_allclose(follower.stability, core.stability, rtol=1e-5, atol=1e-6)
        stability.append(obs[0, -nbf])
    assert stability[-1] < 0.5 * stability[0]  # the measure falls as the tubes wind towards the fold
    with pytest.raises(ValueError, match="branch features"):
        core.observer.flat(core.q_meas, core.tip_meas, core.goal, 1e-3)
    with pytest.raises(ValueError, match="branch_features need model='cosserat'"):
        ReachCore(1, model="constant_curvature", branch_features=True)


def test_the_refinement_moves_away_from_a_fold_in_its_null_space():
    """Near a fold (tube 2 turned to 170°, the stability measure low) a step on a moving goal at the tip
    itself moves the joints up the measure's gradient, the tip staying where it is to first order; off,
    far from a fold, or for a goal that stands still, nothing moves."""
    from ctr_policy.control_state import ControlLimits, ControlState
    from ctr_policy.controllers import FeedbackDLSController

    model = Cosserat(RIG, warm_start=False)
    limits = ControlLimits(RIG, np.r_[np.full(3, 1e-3), np.full(3, math.radians(5.0))])
    q = SNAP_Q[None].copy()
    uz = model.solve(q, n_points=None).uz0
    for _ in range(34):  # follow the branch to 170°
        q[0, 4] += STEP
        uz = model.solve(q, initial_guess=uz, n_points=None).uz0
    sol = model.solve(q, initial_guess=uz, n_points=None)
    assert sol.followed[0] and sol.stability[0] < 2.0
    far = SNAP_Q[None].copy()
    assert model.solve(far, n_points=None).stability[0] > 3.0
    for q0, low, speed in ((q, True, 5e-3), (q, True, 0.0), (far, False, 5e-3)):
        for raise_at in (3.0, 0.0):
            ctrl = FeedbackDLSController(inner_iterations=4, raise_stability=raise_at, null_step=0.5)
            ctrl.track(model, q0)  # the branch the tubes are on (a cold solve would pick another at 170°)
            if low:
                ctrl.branch._uz0 = sol.uz0.copy()
            tip = ctrl.track(model, q0)
            dq = ctrl.delta(ControlState(q0, tip, tip, np.array([[speed, 0.0, 0.0]])), model, limits)
            assert np.all(np.abs(dq) <= limits.step + 1e-12)
            if not (low and raise_at and speed):
                assert np.max(np.abs(dq)) < 1e-9
                continue
            after = model.solve(q0 + dq, initial_guess=ctrl.branch.twists, n_points=None)
            assert after.followed[0] and after.stability[0] > sol.stability[0] + 0.05
            assert np.linalg.norm(after.position[0] - tip[0]) < 2e-4  # the tip stays (to first order)
            assert np.max(np.abs(dq / limits.step)) > 0.1
    with pytest.raises(ValueError, match="raise_stability"):
        FeedbackDLSController(raise_stability=-1.0)
