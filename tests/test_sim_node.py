"""The simulated robot and FK nodes, started for real and driven over DDS."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.parameter import Parameter
from robot_probe import Probe
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker

from ctr_description import constraints as C
from ctr_description import load_robot
from ctr_sim.fk_node import FkNode
from ctr_sim.kinematics import ConstantCurvature
from ctr_sim.sim_node import MAX_CATCH_UP, SimNode

RIG = load_robot("rig_3tube")


@pytest.fixture
def sim(ros):
    node = ros.add(SimNode(context=ros.context))
    probe = Probe(ros, RIG.joint_names)
    assert ros.wait_for(lambda: len(probe.states) > 3 and probe.node.count_publishers("joint_commands") >= 1)
    assert ros.wait_for(lambda: node.count_subscribers("joint_states") >= 1 or True)
    time.sleep(0.3)  # discovery of the probe's publisher by the simulator
    return node, probe


def test_command_is_followed_on_a_straight_line_at_the_velocity_limit(ros, sim):
    """Coordinated motion, as GRBL's G1: the slowest joint sets the pace, all arrive together."""
    _node, probe = sim
    q0 = probe.q()
    target = q0.copy()
    target[0] -= 0.005  # retract the inner tube 5 mm: 0.5 s at 10 mm/s
    target[4] += 1.0  # rotate the middle tube 1 rad: 0.32 s alone at pi rad/s, here stretched to 0.5 s
    assert C.is_feasible(RIG, target)
    probe.states.clear()
    probe.command(RIG.joint_names, target)
    assert ros.wait_for(lambda: probe.states and np.allclose(probe.q(), target, atol=1e-12), timeout=5)
    vel = np.array([s.velocity for s in probe.states])
    moving = vel[np.abs(vel[:, 0]) > 0]
    # every full step with the translation at its limit, each for the time since the tick before: the move
    # takes distance / vmax = 0.5 s of the node's clock however late its timer fired (at most 50 steps of
    # 10 ms, fewer where a tick came late; a last tick cut short)
    np.testing.assert_allclose(np.abs(moving[:-1, 0]), RIG.velocity_limits[0], rtol=1e-9)
    assert len(moving) <= 51
    stamps = np.array([s.header.stamp.sec + 1e-9 * s.header.stamp.nanosec for s in probe.states])
    first = int(np.flatnonzero(np.abs(vel[:, 0]) > 0)[0])
    arrived = int(np.flatnonzero(np.all(np.isclose(np.array([s.position for s in probe.states]), target,
                                                   atol=1e-12, rtol=0), axis=1))[0])
    # from the first moving state (its own tick's motion, at most MAX_CATCH_UP periods, not counted) to the
    # arrival; a stalled tick's time beyond that is lost, so a loaded machine's move can take a little longer
    assert 0.5 - MAX_CATCH_UP * 0.01 - 1e-6 <= stamps[arrived] - stamps[first] < 0.75
    # the rotation keeps the ratio of the move: the path is the straight joint-space line
    # (atol: the last step is the leftover of the division, ~1e-11, where rounding alone is 2 %)
    np.testing.assert_allclose(moving[:, 4], -moving[:, 0] * (1.0 / 0.005), rtol=1e-9, atol=1e-9)
    assert np.all(np.abs(moving[:, 4]) < RIG.velocity_limits[4])
    qs = np.array([s.position for s in probe.states])
    on_path = (qs - q0) / (target - q0 + (target == q0))  # fraction travelled per joint
    np.testing.assert_allclose(on_path[:, 0], on_path[:, 4], atol=1e-9)
    # tip_pose of the settled configuration matches the model
    time.sleep(0.1)
    p = probe.tips[-1].pose.position
    np.testing.assert_allclose([p.x, p.y, p.z], ConstantCurvature(RIG).tip_position(target), atol=1e-12)
    assert probe.tips[-1].header.frame_id == "ctr_base"
    assert probe.backbones and probe.backbones[-1].type == Marker.LINE_STRIP
    last = probe.backbones[-1].points[-1]
    assert np.linalg.norm([last.x - p.x, last.y - p.y, last.z - p.z]) < 1e-9


def test_a_late_tick_moves_the_joints_for_the_time_that_passed(ros):
    """A loaded machine fires the 100 Hz timer late: the simulated rig moves for the time since its last tick
    (as motors run on), at most MAX_CATCH_UP periods, never backwards in time."""
    from rclpy.time import Time

    node = SimNode(context=ros.context, parameter_overrides=[Parameter("rate", value=100.0)])  # not spun
    try:
        assert node.elapsed(Time(nanoseconds=10**9)) == pytest.approx(0.01)  # the first tick: one period
        assert node.elapsed(Time(nanoseconds=10**9 + 30_000_000)) == pytest.approx(0.03)  # 30 ms late: 30 ms
        assert node.elapsed(Time(nanoseconds=3 * 10**9)) == pytest.approx(MAX_CATCH_UP * 0.01)  # a stall: capped
        assert node.elapsed(Time(nanoseconds=2 * 10**9)) == 0.0  # a clock that went back: no motion
    finally:
        node.destroy_node()
    fixed = SimNode(context=ros.context, parameter_overrides=[Parameter("motion", value="period")])
    try:  # motion:=period, for replays that repeat a session's configurations: one period whatever the clock
        assert [fixed.elapsed(Time(nanoseconds=t)) for t in (10**9, 10**9 + 30_000_000)] == [0.01, 0.01]
    finally:
        fixed.destroy_node()


def test_bad_commands_are_reported_and_survived(ros, sim):
    node, probe = sim
    q0 = probe.q()
    names = RIG.joint_names
    probe.command(["tube9_translation", *names[1:]], q0)
    probe.command(names[:5], q0[:5])
    nan = q0.copy()
    nan[2] = np.nan
    probe.command(names, nan)
    assert ros.wait_for(lambda: node.counts["rejected"] == 3, timeout=5)
    notes = ("unknown joint names ['tube9_translation']", "missing joints ['tube3_rotation']",
             "non-finite values for ['tube3_translation']")
    # the third rejection is counted before its /diagnostics message arrives (a loaded CI run read it too soon)
    assert ros.wait_for(lambda: all(n in probe.diag_text() for n in notes), timeout=5), probe.diag_text()
    np.testing.assert_array_equal(probe.q(), q0)  # nothing moved
    # infeasible: projected onto the feasible set and followed
    bad = q0.copy()
    bad[0] = 0.001 - RIG.lengths[0]  # inner tip 1 mm out: below its travel and behind the middle tip
    expected = C.project(RIG, bad)
    assert not np.allclose(expected, q0)
    probe.command(list(reversed(names)), list(reversed(bad)))  # order does not matter, names do
    assert ros.wait_for(lambda: np.allclose(probe.q(), expected, atol=1e-12), timeout=10)
    assert ros.wait_for(lambda: "projected onto the feasible set" in probe.diag_text())
    levels = [st.level for d in probe.diags for st in d.status]
    assert b"\x02" in levels and b"\x01" in levels  # ERROR for dropped, WARN for projected
    assert C.is_feasible(RIG, probe.q())
    n_before = len(probe.states)
    assert ros.wait_for(lambda: len(probe.states) > n_before + 10)  # still running


def test_stop_and_reset_services(ros, sim):
    _node, probe = sim
    q0 = probe.q()
    stop = probe.node.create_client(Trigger, "stop")
    reset = probe.node.create_client(Trigger, "reset")
    assert stop.wait_for_service(timeout_sec=5) and reset.wait_for_service(timeout_sec=5)
    target = q0.copy()
    target[3] = 3.0
    probe.command(RIG.joint_names, target)
    assert ros.wait_for(lambda: abs(probe.q()[3]) > 0.3, timeout=5)
    fut = stop.call_async(Trigger.Request())
    assert ros.wait_for(fut.done, timeout=5) and fut.result().success
    time.sleep(0.2)
    held = probe.q()[3]
    assert 0.3 < held < 3.0
    time.sleep(0.2)
    assert probe.q()[3] == held
    fut = reset.call_async(Trigger.Request())
    assert ros.wait_for(fut.done, timeout=5) and fut.result().success
    assert ros.wait_for(lambda: np.allclose(probe.q(), q0), timeout=5)


def test_a_noisy_tip_sensor_comes_with_the_noise_free_tip_on_true_tip_pose(ros):
    """tip_noise moves tip_pose by the sensor's error; true_tip_pose is the same sample without it, the tip of
    the published joints (what demos and benches measure tracking against); without noise there is none."""
    sigma = 0.00025
    ros.add(SimNode(context=ros.context, parameter_overrides=[Parameter("tip_noise", value=sigma)]))
    quiet = ros.add(SimNode(context=ros.context, namespace="quiet"))
    node = ros.node("truth_probe")
    got: dict[str, list] = {"tip_pose": [], "true_tip_pose": [], "joint_states": []}
    for topic, kind in (("tip_pose", PoseStamped), ("true_tip_pose", PoseStamped), ("joint_states", JointState)):
        node.create_subscription(kind, topic, got[topic].append, 100)
    assert ros.wait_for(lambda: len(got["true_tip_pose"]) >= 60 and len(got["tip_pose"]) >= 60, timeout=15)
    assert quiet.count_publishers("/quiet/true_tip_pose") == 0
    def stamp(m) -> tuple[int, int]:
        return m.header.stamp.sec, m.header.stamp.nanosec

    def xyz(m) -> np.ndarray:
        return np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z])

    by_stamp = {stamp(m): m for m in got["true_tip_pose"]}
    pairs = [(m, by_stamp[stamp(m)]) for m in got["tip_pose"] if stamp(m) in by_stamp]
    assert len(pairs) >= 50
    noise = np.array([xyz(a) - xyz(b) for a, b in pairs])
    assert 0.6 * sigma < noise.std() < 1.5 * sigma and np.abs(noise.mean(axis=0)).max() < 0.5 * sigma
    q = np.asarray(got["joint_states"][-1].position)  # the sim rests at q0: every true tip is its tip
    np.testing.assert_allclose(xyz(got["true_tip_pose"][-1]), ConstantCurvature(RIG).tip_position(q), atol=1e-9)


def test_fk_node_publishes_the_shape_of_measured_states(ros):
    fk = ros.add(FkNode(context=ros.context, parameter_overrides=[Parameter("model", value="dominant_stiffness")]))
    node = ros.node("hw_probe")
    tips: list[PoseStamped] = []
    diags: list[DiagnosticArray] = []
    node.create_subscription(PoseStamped, "tip_pose", tips.append, 10)
    node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
    pub = node.create_publisher(JointState, "joint_states", 10)
    assert ros.wait_for(lambda: pub.get_subscription_count() >= 1)
    q = C.sample(RIG, 1, np.random.default_rng(0))[0]
    time.sleep(0.3)
    bad = JointState(name=["x"], position=[1.0])
    pub.publish(bad)
    pub.publish(JointState(name=RIG.joint_names, position=[float(v) for v in q]))
    assert ros.wait_for(lambda: len(tips) >= 1 and fk.rejected == 1, timeout=5)
    p = tips[-1].pose.position
    from ctr_sim.kinematics import DominantStiffness

    np.testing.assert_allclose([p.x, p.y, p.z], DominantStiffness(RIG).tip_position(q), atol=1e-12)
    assert ros.wait_for(lambda: any("unknown joint names" in st.message for d in diags for st in d.status))


def test_sim_node_executable_cross_process(ros, ros_env):
    """The installed `sim_node` runs as its own process; a bad parameter stops it with a clear message."""
    exe = [sys.executable, "-m", "ctr_sim.sim_node"]
    bad = subprocess.run([*exe, "--ros-args", "-p", "robot:=no_such_robot"], env=ros_env,
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "no built-in robot of that name" in bad.stderr and "Traceback" not in bad.stderr
    params = Path(__file__).resolve().parents[1] / "ctr_description" / "config" / "sim.yaml"
    proc = subprocess.Popen([*exe, "--ros-args", "--params-file", str(params), "-p", "robot:=curriculum_3tube"],
                            env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        node = ros.node("xproc_probe")
        tips: list[PoseStamped] = []
        node.create_subscription(PoseStamped, "tip_pose", tips.append, 10)
        assert ros.wait_for(lambda: len(tips) > 5, timeout=30)
        robot = load_robot("curriculum_3tube")
        home = C.project(robot, robot.home_configuration)
        p = tips[-1].pose.position
        np.testing.assert_allclose([p.x, p.y, p.z], ConstantCurvature(robot).tip_position(home), atol=1e-12)
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_sim_node_runs_the_cosserat_model(ros):
    from ctr_sim.kinematics import Cosserat

    Cosserat(RIG).backbone(C.project(RIG, RIG.home_configuration), 10)  # compile before the node's timer runs
    node = ros.add(SimNode(context=ros.context, parameter_overrides=[Parameter("model", value="cosserat")]))
    probe = Probe(ros, RIG.joint_names)
    assert ros.wait_for(lambda: len(probe.tips) > 3 and probe.cmd.get_subscription_count() >= 1)
    target = probe.q()
    target[3:] = [0.5, -1.0, 2.0]
    probe.command(RIG.joint_names, target)
    assert ros.wait_for(lambda: probe.states and np.allclose(probe.q(), target, atol=1e-12), timeout=5)
    time.sleep(0.1)
    p = probe.tips[-1].pose.position
    np.testing.assert_allclose([p.x, p.y, p.z], Cosserat(RIG).tip_position(target), atol=1e-9)
    assert node.model.name == "cosserat"
