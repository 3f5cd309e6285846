"""The policy node in closed loop with the simulated robot, over DDS: reach, bad targets, stale input, stop."""

from __future__ import annotations

import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from ctr_description import constraints as C
from ctr_description import load_robot
from ctr_policy.controllers import SHIPPED_POLICY
from ctr_policy.policy_node import PolicyNode
from ctr_sim.kinematics import ConstantCurvature
from ctr_sim.sim_node import SimNode

RIG = load_robot("rig_3tube")
POLICIES = ["dls"] + (["shipped"] if (SHIPPED_POLICY / "model.zip").exists() else [])


class Loop:
    def __init__(self, ros, policy="dls", mode="closed_loop", **params):
        over = [Parameter("policy", value=policy), Parameter("mode", value=mode)]
        over += [Parameter(k, value=v) for k, v in params.items()]
        self.sim = ros.add(SimNode(context=ros.context))
        self.policy = ros.add(PolicyNode(context=ros.context, parameter_overrides=over))
        self.probe = ros.node("loop_probe")
        self.commands: list[JointState] = []
        self.diags: list[DiagnosticArray] = []
        self.probe.create_subscription(JointState, "joint_commands", self.commands.append, 100)
        self.probe.create_subscription(DiagnosticArray, "/diagnostics", self.diags.append, 100)
        self.target_pub = self.probe.create_publisher(PointStamped, "target", 10)
        assert ros.wait_for(lambda: self.policy.inputs_fresh() and self.target_pub.get_subscription_count() >= 1)
        self.ros = ros

    def send(self, p, frame="ctr_base"):
        m = PointStamped()
        m.header.frame_id = frame
        m.header.stamp = self.probe.get_clock().now().to_msg()
        m.point.x, m.point.y, m.point.z = (float(v) for v in p)
        self.target_pub.publish(m)

    def diag_text(self) -> str:
        return " | ".join(st.message for d in self.diags for st in d.status)


def reachable_target(seed=0):
    """The tip of a random feasible configuration a few mm/degrees from the simulator's start (home)."""
    rng = np.random.default_rng(seed)
    home = C.project(RIG, RIG.home_configuration)
    q = C.project(RIG, home + rng.uniform(-1, 1, 6) * [0.012, 0.006, 0.004, 0.6, 0.6, 0.6])
    return ConstantCurvature(RIG).tip_position(q)


@pytest.mark.parametrize("policy", POLICIES)
def test_a_target_is_reached_and_every_command_is_feasible(ros, policy):
    loop = Loop(ros, policy=policy)
    goal = reachable_target(3)
    loop.send(goal)
    assert ros.wait_for(lambda: loop.policy.state == "reached", timeout=30), (loop.policy.state, loop.policy.error)
    tip = loop.sim.model.tip_position(loop.sim.q)
    assert np.linalg.norm(tip - goal) <= 1e-3
    qs = np.array([[c.position[list(c.name).index(n)] for n in RIG.joint_names] for c in loop.commands])
    assert len(qs) > 0 and C.is_feasible(RIG, qs).all()
    assert ros.wait_for(lambda: "reached" in loop.diag_text())


def test_nan_wrong_frame_and_unreachable_targets(ros):
    loop = Loop(ros, out_of_workspace="clamp")
    loop.send([np.nan, 0.0, 0.05])
    assert ros.wait_for(lambda: "non-finite" in loop.diag_text())
    loop.send(reachable_target(1), frame="world")  # after the first was seen: the node keeps the newest target
    assert ros.wait_for(lambda: "frame 'world'" in loop.diag_text())
    assert loop.policy.target is None and not loop.commands  # nothing commanded
    far = np.array([0.0, 0.0, 0.3])
    loop.send(far)
    assert ros.wait_for(lambda: "moved to the nearest reachable point" in loop.diag_text())
    assert loop.policy.workspace.contains(loop.policy.target)
    assert np.linalg.norm(loop.policy.target - far) > 0.1


def test_unreachable_target_rejected_when_asked(ros):
    loop = Loop(ros, out_of_workspace="reject")
    loop.send([0.0, 0.0, 0.3])
    assert ros.wait_for(lambda: "rejected (out_of_workspace=reject)" in loop.diag_text())
    assert loop.policy.state == "unreachable" and loop.policy.target is None


def test_stale_input_stops_commanding_and_stop_service(ros):
    loop = Loop(ros)
    goal = reachable_target(5)
    loop.send(goal)
    assert ros.wait_for(lambda: len(loop.commands) > 3)
    ros.executor.remove_node(loop.sim)  # the robot goes silent
    assert ros.wait_for(lambda: loop.policy.state == "stale input", timeout=5)
    n = len(loop.commands)
    time.sleep(0.5)
    assert len(loop.commands) == n  # no commands while inputs are stale
    assert "stale input" in loop.diag_text()
    ros.executor.add_node(loop.sim)
    assert ros.wait_for(lambda: loop.policy.state in ("tracking", "reached"), timeout=5)
    stop = loop.probe.create_client(Trigger, "stop")
    assert stop.wait_for_service(timeout_sec=5)
    fut = stop.call_async(Trigger.Request())
    assert ros.wait_for(fut.done) and fut.result().success
    n = len(loop.commands)
    time.sleep(0.3)
    assert loop.policy.state == "idle" and len(loop.commands) <= n + 1


def test_tracker_uses_the_node_robot_for_model_based_control_and_the_training_robot_for_policies():
    from ctr_policy.closed_loop import Tracker
    from ctr_policy.controllers import DLSController

    assert Tracker(DLSController(), robot="curriculum_3tube").robot.name == "curriculum_3tube"
    assert Tracker(DLSController(), model="dominant_stiffness").model.name == "dominant_stiffness"
    if "shipped" in POLICIES:
        from ctr_policy.closed_loop import make_tracker_controller

        tr = Tracker(make_tracker_controller("shipped", "closed_loop"), robot="curriculum_3tube")
        assert tr.robot.name == "rig_3tube"  # a policy only knows the robot it was trained on


def test_a_tick_that_overruns_is_counted_and_reported(ros):
    """A controller call of many periods (a hybrid's Cosserat plan: 0.3-0.5 s) leaves the robot without
    commands: the p99 hides a few such ticks, so /diagnostics counts them and says so."""
    loop = Loop(ros)
    delta = loop.policy.tracker.controller.delta
    calls = []

    def slow_once(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            time.sleep(0.12)  # 12 periods at 100 Hz
        return delta(*args, **kwargs)

    loop.policy.tracker.controller.delta = slow_once
    loop.send(reachable_target(2))
    assert ros.wait_for(lambda: "for one tick" in loop.diag_text(), timeout=10)
    assert loop.policy.stats()["overruns"] == 1 and loop.policy.stats()["inference_max_ms"] >= 120.0
    values = {kv.key: kv.value for d in loop.diags for st in d.status for kv in st.values}
    assert values["overruns"] == "1"


def test_raise_stability_reaches_the_refinement_and_a_bad_value_is_refused(ros):
    loop = Loop(ros, raise_stability=1.5)
    assert loop.policy.tracker.controller.raise_stability == 1.5  # policy:=dls: the refinement itself
    from ctr_description.node_params import ParameterError

    with pytest.raises(ParameterError, match="raise_stability"):
        PolicyNode(context=ros.context, parameter_overrides=[Parameter("policy", value="dls"),
                                                               Parameter("raise_stability", value=-1.0)])
