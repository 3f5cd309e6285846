"""Robots on an RCM base through the real nodes over DDS: sim_node, fk_node, the bridge's refusal, policy_node."""

from __future__ import annotations

import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.parameter import Parameter
from robot_probe import Probe
from sensor_msgs.msg import JointState

from ctr_description import constraints as C
from ctr_description import load_robot
from ctr_description.node_params import ParameterError
from ctr_sim.fk_node import FkNode
from ctr_sim.kinematics import make_model
from ctr_sim.kinematics.rcm_base import shaft_transform
from ctr_sim.sim_node import SimNode

R3 = load_robot("rcm_3tube")
NAMES = R3.joint_names


def test_sim_node_moves_the_base_and_reports_the_tip_in_rcm(ros):
    node = ros.add(SimNode(context=ros.context, parameter_overrides=[
        Parameter("robot", value="rcm_3tube"), Parameter("max_translation_speed", value=[0.02]),
        Parameter("motion", value="period")]))  # one period per tick: the move below is exactly 100 ticks
    probe = Probe(ros, NAMES)
    assert ros.wait_for(lambda: len(probe.states) > 3 and probe.cmd.get_subscription_count() >= 1)
    time.sleep(0.3)
    assert list(probe.states[-1].name) == NAMES
    # the tubes' speed parameter leaves the base's own speeds alone
    np.testing.assert_allclose(node.vmax, [0.5, 0.5, 1.0, 0.01, 0.02, 0.02, 0.02, np.pi, np.pi, np.pi], rtol=1e-4)
    q0 = probe.q()
    np.testing.assert_allclose(q0, C.project(R3, R3.home_configuration))
    target = q0.copy()
    target[:4] = [0.2, -0.1, 1.0, 0.025]  # 0.4 s of tilt at 0.5 rad/s, 1 s of roll at 1 rad/s, 5 mm of insertion
    probe.states.clear()
    probe.command(NAMES[::-1], target[::-1])  # by name, in any order
    assert ros.wait_for(lambda: probe.states and np.allclose(probe.q(), target, atol=1e-12), timeout=5)
    vel = np.array([[s.velocity[list(s.name).index(n)] for n in NAMES] for s in probe.states])
    # one straight joint-space line, as the rig's GRBL board moves a G1 (ctr_sim.joint_motion): the slowest
    # joint (1 rad at 1 rad/s) runs at its speed limit and sets the time, the insertion takes 1 s for its 5 mm
    moving = vel[np.abs(vel[:, 3]) > 0, 3]
    np.testing.assert_allclose(moving[:-1], 0.005, rtol=1e-9)
    np.testing.assert_allclose(vel[np.abs(vel[:, 3]) > 0, 2][:-1], 1.0, rtol=1e-9)
    assert abs(len(moving) - 100) <= 1
    time.sleep(0.15)
    tip = probe.tips[-1]
    assert tip.header.frame_id == "rcm"
    expected = make_model("constant_curvature", R3).tip_position(target)
    np.testing.assert_allclose([tip.pose.position.x, tip.pose.position.y, tip.pose.position.z], expected, atol=1e-12)
    assert probe.backbones[-1].header.frame_id == "rcm"
    first = probe.backbones[-1].points[0]
    _, port = shaft_transform(target[:4])  # the backbone starts at the tubes' port, on the tilted shaft
    np.testing.assert_allclose([first.x, first.y, first.z], port, atol=1e-12)
    # a base command outside the port's limits is projected (a clip of the base) and reported
    bad = target.copy()
    bad[0], bad[3] = 2.0, -0.05
    probe.command(NAMES, bad)
    want = C.project(R3, bad)
    np.testing.assert_allclose(want[[0, 3]], [0.5236, 0.0])
    assert ros.wait_for(lambda: np.allclose(probe.q(), want, atol=1e-12), timeout=5)
    assert ros.wait_for(lambda: "projected onto the feasible set" in probe.diag_text())
    # the rig's joint names alone are not this robot's state: dropped, named
    probe.command(NAMES[4:], target[4:])
    assert ros.wait_for(lambda: "missing joints ['rcm_rotation_x'" in probe.diag_text(), timeout=5)


def test_sim_node_initial_configuration_of_a_base_robot(ros):
    q = C.sample(R3, 1, np.random.default_rng(4))[0]
    node = ros.add(SimNode(context=ros.context, parameter_overrides=[
        Parameter("robot", value="rcm_3tube"), Parameter("initial_configuration", value=[float(v) for v in q])]))
    np.testing.assert_array_equal(node.q, q)
    with pytest.raises(ParameterError, match=r"1 or 10 of them\), got 6 values"):  # the rig's q
        SimNode(context=ros.context, parameter_overrides=[
            Parameter("robot", value="rcm_3tube"), Parameter("initial_configuration", value=[float(v) for v in q[4:]])])
    tilted = q.copy()
    tilted[1] = 0.6  # beyond the port's 30 deg
    with pytest.raises(ParameterError, match="must be 10 values forming a feasible q"):
        SimNode(context=ros.context, parameter_overrides=[
            Parameter("robot", value="rcm_3tube"), Parameter("initial_configuration", value=tilted.tolist())])


def test_fk_node_reports_a_base_robot_in_rcm(ros):
    fk = ros.add(FkNode(context=ros.context, parameter_overrides=[
        Parameter("robot", value="rcm_1tube"), Parameter("model", value="dominant_stiffness")]))
    robot = load_robot("rcm_1tube")
    node = ros.node("rcm_fk_probe")
    tips: list[PoseStamped] = []
    node.create_subscription(PoseStamped, "tip_pose", tips.append, 10)
    pub = node.create_publisher(JointState, "joint_states", 10)
    assert ros.wait_for(lambda: pub.get_subscription_count() >= 1)
    time.sleep(0.3)
    q = C.sample(robot, 1, np.random.default_rng(0))[0]
    pub.publish(JointState(name=robot.joint_names[4:], position=[float(v) for v in q[4:]]))  # no base: rejected
    pub.publish(JointState(name=robot.joint_names, position=[float(v) for v in q]))
    assert ros.wait_for(lambda: len(tips) >= 1 and fk.rejected == 1, timeout=5)
    p = tips[-1].pose.position
    assert tips[-1].header.frame_id == "rcm"
    np.testing.assert_allclose([p.x, p.y, p.z], make_model("dominant_stiffness", robot).tip_position(q), atol=1e-12)


def test_bridge_refuses_a_robot_with_joints_it_has_no_axis_for(ros):
    from ctr_hw_bridge.bridge import BridgeCore, unmapped_joints
    from ctr_hw_bridge.bridge_node import BridgeNode

    rig = load_robot("rig_3tube")
    assert unmapped_joints(rig) == [] and unmapped_joints(R3) == NAMES[:4]
    with pytest.raises(ValueError, match=r"no GRBL axis drives joints \['rcm_rotation_x', 'rcm_rotation_y', "
                                         r"'rcm_rotation_z', 'rcm_insertion'\] \(an RCM base"):
        BridgeCore(R3)
    BridgeCore(rig)  # the rig itself is accepted
    with pytest.raises(ParameterError, match=r"parameter robot='rcm_3tube': .*no GRBL axis drives joints \['rcm_rot"):
        BridgeNode(context=ros.context, parameter_overrides=[Parameter("robot", value="rcm_3tube"),
                                                             Parameter("dry_run", value=True)])


def test_policy_node_drives_a_base_robot_to_a_target_in_rcm(ros):
    """policy_node on rcm_3tube (model-based dls, guard on): targets in frame rcm, the base and tubes move."""
    from geometry_msgs.msg import PointStamped

    from ctr_policy.policy_node import PolicyNode

    sim = ros.add(SimNode(context=ros.context, parameter_overrides=[Parameter("robot", value="rcm_3tube")]))
    pol = ros.add(PolicyNode(context=ros.context, parameter_overrides=[
        Parameter("robot", value="rcm_3tube"), Parameter("policy", value="dls")]))
    assert pol.p["frame_id"] == "rcm"
    probe = Probe(ros, NAMES, "rcm_policy_probe")
    pub = probe.node.create_publisher(PointStamped, "target", 10)
    assert ros.wait_for(lambda: len(probe.tips) > 3 and pub.get_subscription_count() >= 1)
    goal_q = C.project(R3, R3.home_configuration + np.array([0.08, -0.06, 0.3, 0.006, -0.004, -0.002, 0.0,
                                                             0.3, -0.2, 0.1]))
    goal = make_model("constant_curvature", R3).tip_position(goal_q)
    start = sim.q.copy()

    def send(frame: str) -> None:
        msg = PointStamped()
        msg.header.frame_id = frame
        msg.header.stamp = probe.node.get_clock().now().to_msg()
        msg.point.x, msg.point.y, msg.point.z = (float(v) for v in goal)
        pub.publish(msg)

    send("ctr_base")  # the port moves with the base: its frame is not where a base robot's targets live
    assert ros.wait_for(lambda: "frame 'ctr_base' is not 'rcm'" in probe.diag_text(), timeout=5)
    send("rcm")

    def err() -> float:
        p = probe.tips[-1].pose.position
        return float(np.linalg.norm(np.array([p.x, p.y, p.z]) - goal))

    assert err() > 5e-3
    assert ros.wait_for(lambda: err() < 1e-3, timeout=20), f"error {err() * 1e3:.2f} mm"
    assert np.abs(sim.q[:4] - start[:4]).max() > 0.01  # the base moved, not only the tubes
    assert C.is_feasible(R3, sim.q)


def test_policy_node_refuses_a_policy_for_another_robot(ros):
    from ctr_policy.controllers import SHIPPED_POLICY
    from ctr_policy.policy_node import PolicyNode

    if not SHIPPED_POLICY.is_dir():
        pytest.skip("no shipped rig policy")
    # a policy trained on the rig would command joints this robot lacks
    with pytest.raises(ParameterError, match=r"the policy drives 'rig_3tube' with joints \['tube1_translation'"):
        PolicyNode(context=ros.context, parameter_overrides=[Parameter("robot", value="rcm_3tube"),
                                                             Parameter("policy", value=str(SHIPPED_POLICY))])


def test_recorder_keeps_a_base_robot_session_by_name(ros, tmp_path):
    """record_node is robot-agnostic: the base's joints and the rcm frame arrive in the bag as published."""
    from ctr_teleop.bags import open_bag
    from ctr_teleop.bags.analysis import load_session
    from ctr_teleop.bags.typedefs import deserialize
    from ctr_teleop.record_node import RecordNode

    sim = ros.add(SimNode(context=ros.context, parameter_overrides=[Parameter("robot", value="rcm_3tube")]))
    bag = tmp_path / "rcm_session"
    rec = ros.add(RecordNode(["-o", str(bag), "joint_states", "tip_pose"], context=ros.context))
    drv = Probe(ros, NAMES, "rcm_rec_driver")
    assert ros.wait_for(lambda: len(drv.states) > 3 and drv.cmd.get_subscription_count() >= 1)
    assert ros.wait_for(lambda: all(rec._subs.get(rec.resolve_topic_name(t)) for t in ("joint_states", "tip_pose")))
    time.sleep(0.3)
    target = sim.q.copy()
    target[3] += 0.004  # 0.4 s of insertion
    drv.command(NAMES, target)
    assert ros.wait_for(lambda: np.allclose(sim.q, target, atol=1e-12), timeout=5)
    time.sleep(0.2)
    rec.stop()
    s = load_session(open_bag(bag))
    assert s.states.names == NAMES
    r = s.states.position[:, 3]
    assert r[0] == pytest.approx(target[3] - 0.004, abs=1e-12) and r[-1] == pytest.approx(target[3], abs=1e-12)
    tips = [m for m in open_bag(bag).messages() if m.topic == "/tip_pose"]
    frames = {deserialize(m.data, m.msgtype).header.frame_id for m in tips}
    assert frames == {"rcm"}
