"""Over DDS on the rig's exact mechanics: `sim_node model:=cosserat` reports the snaps its tubes make,
and `policy_node` (model-based feedback, Cosserat model, stability guard on) drives a perturbed Cosserat
plant to its targets without one (issue 12)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from ctr_description import constraints as C
from ctr_description import load_robot
from ctr_policy.policy_node import PolicyNode
from ctr_sim.sim_node import SimNode

RIG = load_robot("rig_3tube")
SNAP_Q = [-0.2529, -0.1501, -0.0625, 0.0, 0.0, 0.0]  # turning tube 2 alone from here snaps near 184°


def test_sim_node_reports_a_snap_of_its_tubes(ros):
    sim = ros.add(SimNode(context=ros.context, parameter_overrides=[
        Parameter("model", value="cosserat"), Parameter("initial_configuration", value=SNAP_Q)]))
    probe = ros.node("snap_probe")
    notes: list[str] = []
    probe.create_subscription(DiagnosticArray, "/diagnostics",
                              lambda m: notes.extend(s.message for s in m.status), 50)
    pub = probe.create_publisher(JointState, "joint_commands", 10)
    assert ros.wait_for(lambda: pub.get_subscription_count() >= 1, timeout=20)
    q = list(SNAP_Q)
    q[4] = math.radians(225.0)
    pub.publish(JointState(name=RIG.joint_names, position=q))
    assert ros.wait_for(lambda: abs(sim.q[4] - q[4]) < 1e-9, timeout=10)  # 3.9 rad at pi rad/s
    assert sim.counts["snaps"] >= 1
    assert ros.wait_for(lambda: any("snapped" in n for n in notes), timeout=5), notes[-5:]


@pytest.mark.serial  # a closed loop over DDS settling for fixed seconds: run alone (pytest.ini)
def test_policy_node_drives_a_perturbed_cosserat_plant_without_a_snap(ros):
    plant = [Parameter("model", value="cosserat"), Parameter("perturb", value=0.2), Parameter("perturb_seed", value=7)]
    sim = ros.add(SimNode(context=ros.context, parameter_overrides=plant))
    pol = ros.add(PolicyNode(context=ros.context, parameter_overrides=[
        Parameter("policy", value="dls"), Parameter("model", value="cosserat")]))
    assert pol.guard.model is not None  # the guard is on by default
    probe = ros.node("cosserat_probe")
    pub = probe.create_publisher(PointStamped, "target", 10)
    assert ros.wait_for(lambda: pol.inputs_fresh() and pub.get_subscription_count() >= 1, timeout=20)
    rng = np.random.default_rng(11)
    home = C.project(RIG, RIG.home_configuration)
    errors = []
    for _ in range(2):
        qg = C.project(RIG, home + rng.uniform(-1, 1, 6) * [0.012, 0.006, 0.004, 0.6, 0.6, 0.6])
        goal = sim.model.solve(qg, n_points=None).position  # the perturbed plant's own (stable) tip there
        m = PointStamped()
        m.header.frame_id = "ctr_base"
        m.header.stamp = probe.get_clock().now().to_msg()
        m.point.x, m.point.y, m.point.z = (float(v) for v in goal)
        pub.publish(m)
        time.sleep(6.0)
        errors.append(float(np.linalg.norm(sim.model.solve(sim.q, n_points=None).position - goal)))
    assert max(errors) < 1e-3, errors
    assert sim.counts["snaps"] == 0


def test_stability_ensemble_reaches_the_guard_and_the_hybrids_plans(ros):
    """`stability_ensemble:=3`: the guard checks every move on three plants, and a hybrid's Cosserat
    plans keep off the same plants' folds."""
    pol = ros.add(PolicyNode(context=ros.context, parameter_overrides=[
        Parameter("mode", value="hybrid"), Parameter("model", value="cosserat"),
        Parameter("stability_ensemble", value=3)]))
    assert pol.guard.members == 3 and pol.tracker.controller.ensemble == 3
    q = np.asarray(SNAP_Q)
    turn = q.copy()
    turn[4] = math.radians(225.0)  # through the nominal tubes' fold near 184°
    res = pol.guard.check_path(q, turn)
    assert res.limited and res.command[4] < math.radians(184.0) and "plants" in res.reason, res


def test_the_default_node_on_the_cosserat_model_is_the_cosserat_policy_behind_the_hybrid(ros):
    """`policy_node model:=cosserat` with every other parameter at its default: the policy trained on the
    rig's Cosserat mechanics, in the hybrid (mode auto); on constant curvature the shipped policy in
    closed loop."""
    from ctr_policy.controllers import POLICY_DIR, HybridController, shipped_policy

    pol = ros.add(PolicyNode(context=ros.context, parameter_overrides=[Parameter("model", value="cosserat")]))
    assert pol.p["mode"] == "hybrid"
    ctrl = pol.tracker.controller
    assert isinstance(ctrl, HybridController) and ctrl.policy.env_config.get("model") == "cosserat"
    cc = ros.add(PolicyNode(context=ros.context))
    assert cc.p["mode"] == "closed_loop" and not isinstance(cc.tracker.controller, HybridController)
    assert shipped_policy("rig_3tube", "cosserat") == POLICY_DIR / "rig_3tube_ppo_cosserat"
    assert shipped_policy("rig_3tube") == shipped_policy("rig_3tube", "constant_curvature")
    assert shipped_policy("rig_3tube") == POLICY_DIR / "rig_3tube_ppo_precise"
    assert shipped_policy("rcm_3tube", "cosserat") == shipped_policy("rcm_3tube")  # no Cosserat policy shipped
