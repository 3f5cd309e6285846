"""Snap-free planning on the exact (Cosserat) model (ctr_policy.stable_planner) and the hybrid that
plans with it behind the stability guard (issue 12, item 3)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ctr_description import load_robot
from ctr_description.constraints import is_feasible, project, sample
from ctr_policy import protocols
from ctr_policy.controllers import GuardedController, HybridController, PolicyController
from ctr_policy.evaluate import make_controller
from ctr_policy.stable_planner import aligned_legs, candidate_goals, follow_paths, plan_stable_goals, wrap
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
    ok, least, tip, _ = follow_paths(model, np.array([SNAP_Q, SNAP_Q]), np.array([short, across]), STEP, margin=0.1)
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
    ok, least, tip, _ = follow_paths(model, q[plan.ok], plan.q_goal[plan.ok], STEP, margin=0.1)
    assert ok.all() and np.all(least >= 0.1)  # the tubes get there without snapping
    arrived = np.linalg.norm(tip - goal[plan.ok], axis=1)
    np.testing.assert_allclose(arrived, plan.error[plan.ok], atol=1e-9)
    assert np.median(arrived) < 3e-3  # a sampled table: the refinement finishes from there
    np.testing.assert_array_equal(plan.q_goal[~plan.ok], q[~plan.ok])  # no path: stay


def test_polished_plan_ends_lie_nearer_the_goal_and_stay_snap_free(model, table):
    rng = np.random.default_rng(12)
    q = sample(RIG, 16, rng)
    goal = model.solve(sample(RIG, 16, rng), n_points=None).position
    raw = plan_stable_goals(model, RIG, q, goal, STEP, table, margin=0.1, polish=False)
    plan = plan_stable_goals(model, RIG, q, goal, STEP, table, margin=0.1)
    both = raw.ok & plan.ok
    assert both.sum() >= 12
    assert np.all(plan.error[both] <= raw.error[both] + 1e-12)
    assert np.median(plan.error[both]) < 0.2 * np.median(raw.error[both]), (plan.error, raw.error)
    assert all(is_feasible(RIG, g) for g in plan.q_goal)
    straight = np.all(plan.via == plan.q_goal, axis=1) & plan.ok
    ok, least, tip, _ = follow_paths(model, q[straight], plan.q_goal[straight], STEP, margin=0.1)
    assert ok.all() and np.all(least >= 0.1)
    np.testing.assert_allclose(np.linalg.norm(tip - goal[straight], axis=1), plan.error[straight], atol=1e-9)


# ctr-eval's Cosserat target 194 (seed 0): from this start every straight path near the goal folds or
# ends on another equilibrium, ~40 mm off
WOUND_Q = np.array([-0.26762848758099345, -0.14752691570088144, -0.05579058864116088,
                    -2.519360474763521, -1.5195795863230548, 1.3506812229021152])
WOUND_GOAL = np.array([-0.0482226036088339, -0.03075956766055317, 0.05124698295978544])


def test_aligned_legs_pass_the_aligned_tubes_and_end_on_the_candidate(table):
    cand = table.configurations[:7]
    via, end = aligned_legs(RIG, cand)
    ref = int(np.argmax(RIG.bending_stiffnesses))
    np.testing.assert_array_equal(via[:, :3], cand[:, :3])
    np.testing.assert_allclose(via[:, 3:], cand[:, 3 + ref:4 + ref].repeat(3, axis=1))
    np.testing.assert_allclose(wrap(end[:, 3:] - cand[:, 3:]), 0.0, atol=1e-9)  # the same equilibria
    assert np.all(np.abs(end[:, 3:] - via[:, 3:]) <= np.pi + 1e-12)  # the short way round from aligned


# ctr-eval's Cosserat target 31 of seed 1000: tubes wound 4.1 rad apart; by way of the stiffest tube's own
# angle its two-leg plan took 90 steps, and the episode ended 21 mm off
WOUND_31_Q = np.array([-0.2392, -0.1682, -0.0727, -1.828, 0.8655, 2.269])
WOUND_31_GOAL = np.array([0.03755, -0.01508, 0.05439])


def _two_leg_steps(q, via, end):
    return np.max(np.abs(via - q) / STEP, axis=-1) + np.max(np.abs(end - via) / STEP, axis=-1)


def test_aligned_legs_from_a_start_turn_the_tubes_together_the_fewest_steps(model, table):
    """With the start given, the common angle is the one fewest steps away; turning every tube together
    is a rigid rotation about the axis, so both legs pass the same equilibria (same stability, tips
    rotated) as by way of the stiffest tube's angle."""
    q = WOUND_31_Q
    cand, _ = candidate_goals(table, RIG, q[None], WOUND_31_GOAL[None], 12)
    cand = cand[0]
    via0, end0 = aligned_legs(RIG, cand)
    via, end = aligned_legs(RIG, cand, q[None], STEP)
    assert np.all(np.ptp(via[:, 3:], axis=1) < 1e-12)
    np.testing.assert_array_equal(via[:, :3], cand[:, :3])
    np.testing.assert_allclose(wrap(end[:, 3:] - end0[:, 3:]), 0.0, atol=1e-9)  # the same equilibria
    fewer, old = _two_leg_steps(q, via, end), _two_leg_steps(q, via0, end0)
    assert np.all(fewer <= old + 1e-9)
    assert np.max(old - fewer) > 20.0, (old, fewer)
    # at the same fraction of either first leg the tubes' relative rotations and translations agree, so
    # the equilibria do (stability equal, tips turned about the axis); likewise on the second legs
    uz = uz0 = None
    for t in np.linspace(0.0, 1.0, 61):
        a = model.solve(q + t * (via - q), initial_guess=uz, n_points=None)
        b = model.solve(q + t * (via0 - q), initial_guess=uz0, n_points=None)
        uz, uz0 = a.uz0, b.uz0
        np.testing.assert_allclose(a.stability, b.stability, atol=1e-6)
        np.testing.assert_allclose(a.position[:, 2], b.position[:, 2], atol=1e-9)
    for t in np.linspace(0.0, 1.0, 61):
        a = model.solve(via + t * (end - via), initial_guess=uz, n_points=None)
        b = model.solve(via0 + t * (end0 - via0), initial_guess=uz0, n_points=None)
        uz, uz0 = a.uz0, b.uz0
        np.testing.assert_allclose(a.stability, b.stability, atol=1e-6)
    np.testing.assert_allclose(a.position, b.position, atol=1e-9)  # the candidate's tip, by either way


def test_where_every_straight_path_folds_the_plan_goes_by_way_of_the_aligned_tubes(model, table):
    q, goal = WOUND_Q[None], WOUND_GOAL[None]
    straight = plan_stable_goals(model, RIG, q, goal, STEP, table, margin=0.1, two_leg=False)
    plan = plan_stable_goals(model, RIG, q, goal, STEP, table, margin=0.1)
    assert not straight.ok[0] or straight.error[0] > 10e-3
    assert plan.ok[0] and plan.error[0] < 3e-3, plan.error
    # aligned waypoint (rotations equal up to whole turns), the path's legs snap-free on the model
    assert np.ptp(wrap(plan.via[0, 3:] - plan.via[0, 3])) < 1e-9 and not np.allclose(plan.via, plan.q_goal)
    x, uz = q, None
    for w in plan.waypoints[0]:
        ok, least, tip, uz = follow_paths(model, x, w[None], STEP, margin=0.1, uz0=uz)
        assert ok[0] and least[0] >= 0.1
        x = w[None]
    np.testing.assert_allclose(np.linalg.norm(tip[0] - goal[0]), plan.error[0], atol=1e-9)
    np.testing.assert_array_equal(plan.waypoints[0, -1], plan.q_goal[0])
    steps = np.sum(np.max(np.abs(np.diff(np.r_[q, plan.waypoints[0]], axis=0)) / STEP, axis=1))
    np.testing.assert_allclose(plan.steps[0], steps)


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


def test_guarded_controller_checks_the_projected_command_the_plant_moves_to():
    """The plant projects q + Δq onto the constraints, as policy_node does before its guard: the guard
    must check that configuration. It checked the raw one, so near a travel limit its branch drifted
    from the tubes' (6 snaps behind it in 200 nominal targets with dls_feedback; now 0)."""
    ctrl = GuardedController(make_controller("dls_feedback", str(COSSERAT_POLICY)), 0.1)
    core = protocols.make_core(ctrl, 40, 0, {"model": "cosserat"}, max_steps=60)
    core.reset_envs(np.arange(40))
    asked = []  # the inner controller's raw steps (recorded, not asked twice: it has an online Jacobian)
    inner_delta = ctrl.inner.delta

    def recording(state, model, limits):
        dq = inner_delta(state, model, limits)
        asked.append(np.any(np.abs(project(RIG, state.q + dq) - state.q - dq) > 1e-9, axis=1))
        return dq

    ctrl.inner.delta = recording
    projected = 0
    for _ in range(60):
        active = np.linalg.norm(core.goal - core.tip, axis=1) >= 1e-3
        protocols.apply(ctrl, core, active)
        projected += int(np.sum(asked[-1] & active))
        # the guard's tip at its last accepted command is the plant's: the same branch of the same model
        np.testing.assert_allclose(ctrl._guard.tip[active], core.tip[active], atol=1e-6)
    assert projected > 0  # the sample does reach the constraints, where the raw and sent commands differ
    assert core.snaps.sum() == 0


def test_hybrid_follows_a_two_leg_plan_to_a_goal_no_straight_path_reaches():
    """The wound start above: behind the guard the hybrid goes by way of the aligned tubes, without a
    snap, and its refinement finishes on the goal within the 100-step limit."""
    ctrl = GuardedController(HybridController(PolicyController.from_dir(COSSERAT_POLICY)), 0.1)
    core = protocols.make_core(ctrl, 1, 0, {"model": "cosserat"}, max_steps=100)
    core.reset_envs(np.arange(1), start=WOUND_Q[None], goal=WOUND_GOAL[None])
    start = np.linalg.norm(core.goal - core.tip, axis=1)[0]
    r = protocols.run_episodes(ctrl, core, 1e-3, 100)
    assert start > 50e-3 and r["errors"][0] < 1e-3, (start, r["errors"])
    assert core.snaps.sum() == 0


def test_a_plan_made_in_the_background_is_adopted_from_where_the_robot_has_got_to():
    """The policy node's form (`plan_in_background`): the wound start's plan comes 10 steps after it was
    asked for, the refinement moving the tubes meanwhile; the robot then follows it from where it is (not
    back to where it was planned from), snap-free behind the guard, and finishes on the goal."""
    hyb = HybridController(PolicyController.from_dir(COSSERAT_POLICY), background=True)
    ctrl = GuardedController(hyb, 0.1)
    core = protocols.make_core(ctrl, 1, 0, {"model": "cosserat"}, max_steps=120)
    core.reset_envs(np.arange(1), start=WOUND_Q[None], goal=WOUND_GOAL[None])
    steps, asked, planned_from, moved, first_leg = np.zeros(1, dtype=np.int64), None, None, None, None
    for k in range(120):
        if np.linalg.norm(core.goal - core.tip) < 1e-3:
            break
        adopting = False
        if hyb._job is not None:
            asked = k if asked is None else asked
            planned_from = hyb._job[3][0].copy()
            if k - asked >= 10:
                hyb._job[0].result()  # done before the next call, which adopts it
                moved, adopting = core.q[0].copy(), True
        else:
            asked = None
        protocols.apply(ctrl, core, np.ones(1, dtype=bool), steps)
        if adopting and first_leg is None and hyb._planned[0]:
            first_leg = hyb._plan[0].copy()
    assert moved is not None and np.max(np.abs(moved - planned_from) / STEP) > 0.5  # it had moved meanwhile
    assert first_leg is not None, "no background plan was adopted"
    assert np.max(np.abs(first_leg - planned_from) / STEP) > 0.5  # its first leg does not lead back
    assert np.linalg.norm(core.goal - core.tip)[()] < 1e-3, np.linalg.norm(core.goal - core.tip)
    assert core.snaps.sum() == 0


# ctr-eval's Cosserat targets 464 and 398 (seed 0): every straight path and every route that turns and
# translates at once fold; from 464 the tubes must be aligned where they are, then translated, and from
# 398 (tube 1 wound 5 rad from tube 2) aligned the short way round; both ended 4-80 mm off before
ALIGN_IN_PLACE_Q = np.array([-0.23568292725456483, -0.15856074441847154, -0.06742025060660296,
                             2.6187785619770896, -0.749365408564886, 0.5571151152502267])
ALIGN_IN_PLACE_GOAL = np.array([0.006982081737455598, 0.027187756596688678, 0.05001631768961077])
WRAPPED_Q = np.array([-0.2633616895036347, -0.12472974451151805, -0.0713484657932919,
                      2.4975169456837314, -2.493743519532123, -2.322026644177532])
WRAPPED_GOAL = np.array([-0.014399627433390507, -0.0548158134915617, 0.0442542100654205])


def test_routes_by_way_of_the_aligned_tubes_align_in_place_or_the_short_way_round(model, table):
    plan = plan_stable_goals(model, RIG, ALIGN_IN_PLACE_Q[None], ALIGN_IN_PLACE_GOAL[None], STEP, table,
                             margin=0.1, candidates=32)
    assert plan.ok[0] and plan.error[0] < 2e-3, plan.error
    first = plan.waypoints[0, 0]
    np.testing.assert_allclose(first[:3], ALIGN_IN_PLACE_Q[:3])  # aligned where the tubes are ...
    assert np.ptp(wrap(first[3:] - first[3])) < 1e-9 and not np.allclose(first[3:], ALIGN_IN_PLACE_Q[3:])
    np.testing.assert_allclose(plan.waypoints[0, 1, 3:], first[3:])  # ... then translated, still aligned
    plan = plan_stable_goals(model, RIG, WRAPPED_Q[None], WRAPPED_GOAL[None], STEP, table, margin=0.1,
                             candidates=128)
    assert plan.ok[0] and plan.error[0] < 5e-3, plan.error  # the fixture's table is a tenth of the hybrid's
    turn = plan.via[0, 3:] - WRAPPED_Q[3:]
    assert np.all(np.abs(turn) <= np.pi + 1e-9), turn  # each tube the short way round
    assert np.ptp(wrap(plan.via[0, 3:] - plan.via[0, 3])) < 1e-9 and np.ptp(plan.via[0, 3:]) > 6.0


@pytest.mark.parametrize("q, goal", [(ALIGN_IN_PLACE_Q, ALIGN_IN_PLACE_GOAL), (WRAPPED_Q, WRAPPED_GOAL)],
                         ids=["align_in_place", "wrapped"])
def test_hybrid_follows_a_three_leg_route_from_wound_tubes(q, goal):
    ctrl = GuardedController(HybridController(PolicyController.from_dir(COSSERAT_POLICY)), 0.1)
    core = protocols.make_core(ctrl, 1, 0, {"model": "cosserat"}, max_steps=100)
    core.reset_envs(np.arange(1), start=q[None], goal=goal[None])
    r = protocols.run_episodes(ctrl, core, 1e-3, 100)
    assert r["errors"][0] < 1e-3, r["errors"]
    assert core.snaps.sum() == 0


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


def test_a_move_the_guard_holds_is_offered_along_the_fold(model):
    """Turning tube 2 into its fold: once the guard holds the turn, `slide` gives a move within the
    constraints and the step's size that the guard lets through, which does not lower the stability
    measure under the margin, and which the tubes follow without a snap."""
    guard = StabilityGuard(RIG, margin=0.1)
    turn = np.r_[0, 0, 0, 0, math.radians(5.0), 0]
    q = SNAP_Q.copy()
    for _ in range(60):
        res = guard.check(q, q + turn)
        if res.fraction == 0.0:
            break
        q = res.command
    assert res.fraction == 0.0, "the guard never held the turn"
    assert np.array_equal(guard.slide(q, q + turn, which=np.zeros(1, bool))[0], q + turn)  # not asked: as given
    slid = guard.slide(q, q + turn)[0]
    assert is_feasible(RIG, slid) and not np.allclose(slid, q + turn)
    assert np.max(np.abs(slid - q) / STEP) <= 1.0 + 1e-9
    before, uz, tip = guard.last_stability.copy(), guard.uz0.copy(), guard.tip.copy()
    out = guard.check(q, slid)
    assert out.fraction > 0.0 and out.stability >= min(0.1, before[0])
    there = model.solve(out.command[None], initial_guess=uz, n_points=None)  # on from the tubes' branch
    assert there.followed[0] and np.linalg.norm(there.position - tip) < SNAP_JUMP


# ctr-eval's Cosserat precision targets 297 and 302 (seed 0) and targeting target 370, where the refinement's
# Jacobian is ill-conditioned: taking the last chord iterate, 297 cycled 0.7-0.8 mm off for 130 steps; the
# iterate judged by its whole move rather than by the step sent left 302 3.9 mm off, and Newton at every
# iterate 370 (it aimed at solutions many steps away whose first step gained nothing: 1.6 mm, then 20 mm)
ILL_CONDITIONED = {
    297: ([-0.2558359448155256, -0.14991531609276118, -0.07028244092614544, 0.5064448348078101,
           -3.085155054421752, -2.4371230478714088],
          [-0.0016907271122418906, 5.298353065679263e-05, 0.014798971746981287], 1e-4, 200),
    302: ([-0.25336578415981187, -0.1407251587360022, -0.06475973204309908, 1.8818518986344603,
           -2.0573055973799836, 2.59142100216141],
          [-0.016864926583552126, 0.04390278856661988, 0.05385559387662702], 1e-4, 200),
    370: ([-0.28592323069537784, -0.15326535459124557, -0.06596872709143863, -1.0171315042465952,
           1.5660458910249337, -2.3684976120467],
          [0.04004865244317183, -0.04284178538068093, 0.04623981333343571], 1e-3, 100),
}


@pytest.mark.parametrize("target", sorted(ILL_CONDITIONED))
def test_refinement_takes_the_iterate_whose_step_gains_most(target):
    q, goal, tol, steps = ILL_CONDITIONED[target]
    ctrl = GuardedController(HybridController(PolicyController.from_dir(COSSERAT_POLICY)), 0.1)
    core = protocols.make_core(ctrl, 1, 0, {"model": "cosserat"}, max_steps=steps)
    core.reset_envs(np.arange(1), start=np.array([q]), goal=np.array([goal]))
    r = protocols.run_episodes(ctrl, core, tol, steps)
    assert r["errors"][0] < tol, r["errors"]
    assert core.snaps.sum() == 0
