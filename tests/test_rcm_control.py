"""Controllers on a robot with an RCM base: held joints stay held, the live one-state path equals the batched one."""

from __future__ import annotations

import numpy as np
import pytest

from ctr_description import constraints as C
from ctr_description import load_robot
from ctr_policy.control_state import ControlLimits, ControlState
from ctr_policy.controllers import FeedbackDLSController, shipped_policy
from ctr_sim.envs.core import ReachConfig
from ctr_sim.kinematics import make_model

R1 = load_robot("rcm_1tube")


def _run(ctrl, robot, q0, goal, steps=200):
    model = make_model("constant_curvature", robot)
    limits = ControlLimits(robot, ReachConfig().step_limits(robot.n_tubes, robot.n_base_joints))
    q = q0.copy()
    for _ in range(steps):
        tip = model.tip_position(q)
        dq = ctrl.delta(ControlState.single(q, tip, goal), model, limits)[0]
        q = C.project(robot, q + dq)
    return q, float(np.linalg.norm(model.tip_position(q) - goal))


@pytest.mark.parametrize("active", ["base", "all"])
def test_refinement_moves_only_the_active_joints(active):
    """A proximal refinement (active_joints='base') reaches a base-reachable goal with the tube held; 'all'
    moves the tube too. Without the mask a proximal evaluation would drop the tube's steps and stall."""
    rng = np.random.default_rng(5)
    home = C.project(R1, R1.home_configuration)
    q0 = home.copy()
    q0[:4] = C.sample(R1, 1, rng)[0][:4]
    qg = C.project(R1, q0 + np.r_[0.2, -0.15, 0.6, -0.02, 0.0, 0.0])  # a local goal: DLS knows no long way round
    goal = make_model("constant_curvature", R1).tip_position(qg)
    q, err = _run(FeedbackDLSController(inner_iterations=4, active_joints=active), R1, q0, goal)
    assert err < 1e-5
    moved_tube = np.abs(q[4:] - q0[4:]).max()
    if active == "base":
        assert moved_tube == 0.0
    else:
        assert moved_tube > 1e-4


@pytest.mark.parametrize("robot", ["rcm_1tube", "rcm_3tube"])
def test_fast_path_of_a_shipped_base_policy_equals_the_batched_path(robot):
    """closed_loop's compiled one-state path (base features, held joints) gives the evaluation's increments."""
    from ctr_policy.closed_loop import Tracker, make_tracker_controller

    folder = shipped_policy(robot)
    if not (folder / "model.zip").exists():
        pytest.skip(f"no shipped policy for {robot}")
    tr = Tracker(make_tracker_controller("shipped", "closed_loop", robot))
    assert tr.fast is not None
    rng = np.random.default_rng(0)
    qs = C.sample(tr.robot, 20, rng)
    goals = tr.model.tip_position(C.sample(tr.robot, 20, rng))
    active = ReachConfig(active_joints=tr.controller.active_joints).active_mask(tr.robot)
    for q, goal in zip(qs, goals, strict=True):
        tip = tr.model.tip_position(q)
        fast, general = tr.fast.delta(q, tip, goal), tr.controller_delta(q, tip, goal)
        np.testing.assert_allclose(fast, general, rtol=1e-5, atol=1e-9)
        assert np.all(fast[~active] == 0.0) and np.abs(fast[active]).max() > 0


def test_joint_goal_planner_goes_the_long_way_round_a_bounded_roll():
    """A goal DLS on the tip error cannot reach (it presses the roll against -π, 43 mm short); multi-start
    IK finds a configuration at the goal, and the straight joint-space move gets there in that many steps."""
    from ctr_policy.ik_planner import plan_joint_goals, toward

    model = make_model("constant_curvature", R1)
    step = ReachConfig().step_limits(R1.n_tubes, R1.n_base_joints)
    active = ReachConfig(active_joints="base").active_mask(R1)
    q0 = C.project(R1, R1.home_configuration)
    q0[:4] = [0.2055, -0.2171, -3.1322, 0.0973]
    qg = q0.copy()
    qg[:4] = [0.3455, 0.1651, 1.1486, 0.0820]  # its nearest solutions lie past the roll's -π
    goal = model.tip_position(qg)
    _, local_err = _run(FeedbackDLSController(inner_iterations=4, active_joints="base"), R1, q0, goal)
    assert local_err > 5e-3  # the local method stalls
    plan, err, steps = plan_joint_goals(model, R1, q0[None], goal[None], step, active)
    assert err[0] < 1e-4 and np.all(plan[0, 4:] == q0[4:]) and C.is_feasible(R1, plan[0])
    assert 0 < steps[0] < 100
    q = q0[None].copy()
    for _ in range(int(np.ceil(steps[0]))):
        d = toward(q, plan, step)
        assert np.all(np.abs(d) <= step + 1e-12)
        q = q + d
    np.testing.assert_allclose(q, plan, atol=1e-12)
    assert np.linalg.norm(model.tip_position(q[0]) - goal) < 1e-4


def test_shipped_proximal_policy_with_the_hybrid_reaches_its_targets():
    """Regression guard of rcm_1tube_ppo_proximal (issue 14's protocol on a small sample: 100 steps)."""
    from ctr_policy.controllers import HybridController, PolicyController
    from ctr_policy.protocols import targeting

    folder = shipped_policy("rcm_1tube")
    if not (folder / "model.zip").exists():
        pytest.skip("no shipped proximal policy")
    pol = PolicyController.from_dir(folder)
    m_pol = targeting(pol, n_targets=100, seed=7, max_steps=100)["metrics"]
    m_hyb = targeting(HybridController(pol), n_targets=100, seed=7, max_steps=100)["metrics"]
    m_local = targeting(HybridController(pol, replan=False), n_targets=100, seed=7, max_steps=100)["metrics"]
    assert m_pol["success_rate"] >= 0.9
    assert m_hyb["success_rate"] >= 0.99 and m_hyb["success_rate"] >= m_local["success_rate"]
