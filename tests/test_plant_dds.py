"""Over DDS, a perturbed plant: `sim_node` with its tubes off by up to 20 % and the `policy_node` hybrid,
whose refinement on the measured tip converges where the internal model's solution is millimetres off."""

from __future__ import annotations

import time

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped, PoseStamped
from rclpy.parameter import Parameter

from ctr_description import constraints as C
from ctr_description import load_robot
from ctr_description.node_params import ParameterError
from ctr_policy.controllers import SHIPPED_POLICY
from ctr_policy.policy_node import PolicyNode
from ctr_sim.sim_node import SimNode

# closed-loop tracking and timing bars at 100 Hz over DDS: `make test` runs these alone (pytest.ini)
pytestmark = pytest.mark.serial

RIG = load_robot("rig_3tube")
PLANT = {"perturb": 0.2, "perturb_seed": 5}


def plant_target(sim: SimNode, seed: int) -> np.ndarray:
    """The plant's tip at a feasible configuration a few mm/degrees from home (reachable on the plant)."""
    rng = np.random.default_rng(seed)
    home = C.project(RIG, RIG.home_configuration)
    q = C.project(RIG, home + rng.uniform(-1, 1, 6) * [0.012, 0.006, 0.004, 0.6, 0.6, 0.6])
    return sim.model.tip_position(q)


def run_loop(ros, refine=None, seconds: float = 6.0, seeds=(1, 2)) -> list[float]:
    """Final true-tip errors (m) of the hybrid on the perturbed plant, one target after another."""
    sim = ros.add(SimNode(context=ros.context, parameter_overrides=[Parameter(k, value=v) for k, v in PLANT.items()]))
    pol = ros.add(PolicyNode(context=ros.context, parameter_overrides=[Parameter("mode", value="hybrid")]))
    if refine is not None:
        pol.tracker.controller.dls = refine
    probe = ros.node("plant_probe")
    pub = probe.create_publisher(PointStamped, "target", 10)
    assert ros.wait_for(lambda: pol.inputs_fresh() and pub.get_subscription_count() >= 1, timeout=20)
    errors = []
    for seed in seeds:
        goal = plant_target(sim, seed)
        m = PointStamped()
        m.header.frame_id = "ctr_base"
        m.header.stamp = probe.get_clock().now().to_msg()
        m.point.x, m.point.y, m.point.z = (float(v) for v in goal)
        pub.publish(m)
        time.sleep(seconds)  # let it settle (the executor spins in its own thread)
        errors.append(float(np.linalg.norm(sim.model.tip_position(sim.q) - goal)))
    return errors


@pytest.mark.skipif(not (SHIPPED_POLICY / "model.zip").exists(), reason="needs the shipped policy")
def test_hybrid_converges_on_the_measured_tip_of_a_perturbed_plant(ros):
    errors = run_loop(ros)
    assert max(errors) < 1e-4, errors  # no sensor noise: far below the 1 mm the node reports as reached


def test_sim_node_range_checks_the_plant_parameters(ros):
    for name, value in (("perturb", 0.95), ("tip_noise", -1e-3), ("latency_ticks", -1), ("rotation_noise", 1.0)):
        with pytest.raises(ParameterError, match=name):
            SimNode(context=ros.context, parameter_overrides=[Parameter(name, value=value)])


def test_policy_node_calibrates_online_on_a_perturbed_cosserat_plant(ros):
    """The exact model's tubes ±20 % off (plant 1001: tips millimetres to centimetres from the model's):
    policy_node fits them from the poses it passes through and then controls on the fitted tubes."""
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    from ctr_sim.kinematics import Cosserat
    from ctr_sim.plant import perturbed_robot

    plant = {"model": "cosserat", "perturb": 0.2, "perturb_seed": 1001}
    sim = ros.add(SimNode(context=ros.context, parameter_overrides=[Parameter(k, value=v) for k, v in plant.items()]))
    pol = ros.add(PolicyNode(context=ros.context, parameter_overrides=[
        Parameter("policy", value="dls"), Parameter("model", value="cosserat"),
        Parameter("online_calibration", value=True), Parameter("calibration_min_samples", value=40),
        Parameter("calibration_period", value=1.0)]))
    probe = ros.node("calibration_probe")
    pub = probe.create_publisher(PointStamped, "target", 10)
    notes, commands = [], []
    probe.create_subscription(DiagnosticArray, "/diagnostics",
                              lambda m: notes.extend((s.message, {v.key: v.value for v in s.values})
                                                     for s in m.status if "policy" in s.name), 50)
    probe.create_subscription(JointState, "joint_commands", lambda m: commands.append(np.array(m.position)), 100)
    assert ros.wait_for(lambda: pol.inputs_fresh() and pub.get_subscription_count() >= 1, timeout=20)
    rng = np.random.default_rng(3)
    home = C.project(RIG, RIG.home_configuration)
    k = 0
    while pol.calibration.current is None and k < 40:  # targets round home until a fit is adopted
        q = C.project(RIG, home + rng.uniform(-1, 1, 6) * [0.012, 0.006, 0.004, 0.8, 0.8, 0.8])
        m = PointStamped()
        m.header.frame_id = "ctr_base"
        m.point.x, m.point.y, m.point.z = (float(v) for v in sim.model.tip_position(q))
        pub.publish(m)
        time.sleep(1.0)
        k += 1
    fitted = pol.calibration.current
    assert fitted is not None, (pol.calibration.reports, pol.calibration.cal.n_samples)
    assert ros.wait_for(lambda: pol.tracker.model.robot is fitted, timeout=5)
    # the fitted tubes predict the plant at poses never visited far better than the description does
    truth = perturbed_robot(RIG, 1001, 0.2)
    qs = C.project(RIG, home + rng.uniform(-1, 1, (60, 6)) * [0.012, 0.006, 0.004, 0.8, 0.8, 0.8])
    tips = Cosserat(truth, warm_start=False).tip_position(qs)
    err = {name: np.median(np.linalg.norm(Cosserat(r, warm_start=False).tip_position(qs) - tips, axis=1))
           for name, r in (("description", RIG), ("fitted", fitted))}
    assert err["fitted"] < 0.3 * err["description"], err
    assert ros.wait_for(lambda: any(v.get("calibration") == "fitted" for _, v in notes), timeout=3)
    assert any("online calibration: controlling on fitted tubes" in t for t, _ in notes)
    assert commands and all(C.is_feasible(RIG, c) for c in commands)


def test_policy_node_calibration_sweep_fits_a_perturbed_plant_before_it_tracks(ros):
    """Service `calibrate` on a ±20 % Cosserat plant: the robot visits the sweep's poses (every command
    feasible, no snap), targets sent meanwhile are held, the tubes are fitted, and then the newest target
    is tracked on the fitted tubes."""
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger

    plant = {"model": "cosserat", "perturb": 0.2, "perturb_seed": 1002}
    sim = ros.add(SimNode(context=ros.context, parameter_overrides=[Parameter(k, value=v) for k, v in plant.items()]))
    pol = ros.add(PolicyNode(context=ros.context, parameter_overrides=[
        Parameter("policy", value="dls"), Parameter("model", value="cosserat"),
        Parameter("calibration_poses", value=5)]))
    probe = ros.node("sweep_probe")
    pub = probe.create_publisher(PointStamped, "target", 10)
    client = probe.create_client(Trigger, "calibrate")
    states, notes, commands = [], [], []
    probe.create_subscription(DiagnosticArray, "/diagnostics", lambda m: [
        (states.append({v.key: v.value for v in s.values}.get("state")), notes.append(s.message))
        for s in m.status if "policy" in s.name], 50)
    probe.create_subscription(JointState, "joint_commands", lambda m: commands.append(np.array(m.position)), 100)
    assert ros.wait_for(lambda: pol.inputs_fresh() and client.service_is_ready(), timeout=20)
    answer = client.call_async(Trigger.Request())
    assert ros.wait_for(answer.done, timeout=10) and answer.result().success, answer.result()
    again = client.call_async(Trigger.Request())
    assert ros.wait_for(again.done, timeout=10)
    assert not again.result().success and "already calibrating" in again.result().message
    goal = plant_target(sim, 4)
    m = PointStamped()
    m.header.frame_id = "ctr_base"
    m.header.stamp = probe.get_clock().now().to_msg()
    m.point.x, m.point.y, m.point.z = (float(v) for v in goal)
    pub.publish(m)  # sent while the sweep runs: held until it ends
    assert ros.wait_for(lambda: pol.sweep_phase == "moving", timeout=30)
    assert ros.wait_for(lambda: pol.sweep_phase is None, timeout=120), pol.sweep_phase
    assert pol.calibration.current is not None, pol.calibration_outcome
    assert pol.tracker.model.robot is pol.calibration.current
    assert "controlling on the fitted tubes" in pol.calibration_outcome
    assert "calibrating" in states and any("calibration sweep: visiting 5 poses" in t for t in notes)
    assert len(commands) > 100 and all(C.is_feasible(RIG, c) for c in commands)
    assert sim.counts["snaps"] == 0
    # from the sweep's last pose (up to 120 mm away) the goal took 18 s on a 2-core machine: 60 s to spare
    assert ros.wait_for(lambda: np.linalg.norm(sim.model.tip_position(sim.q) - goal) < 1e-4, timeout=60), (
        np.linalg.norm(sim.model.tip_position(sim.q) - goal), pol.state)


def test_a_calibration_sweep_whose_robot_does_not_move_ends_with_an_error(ros):
    """Fresh readings of a robot that ignores its commands (a disarmed rig): the sweep does not wait for
    ever with the targets held; it ends, says why, and fits nothing."""
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger

    from ctr_description.ros_common import joint_state
    from ctr_sim.kinematics import Cosserat

    pol = ros.add(PolicyNode(context=ros.context, parameter_overrides=[
        Parameter("policy", value="dls"), Parameter("model", value="cosserat"),
        Parameter("calibration_poses", value=3)]))
    probe = ros.node("still_robot")
    js = probe.create_publisher(JointState, "joint_states", 10)
    tp = probe.create_publisher(PoseStamped, "tip_pose", 10)
    home = C.project(RIG, RIG.home_configuration)
    tip = Cosserat(RIG, warm_start=False).tip_position(home[None])[0]

    def publish() -> None:
        now = probe.get_clock().now().to_msg()
        js.publish(joint_state(RIG, now, home))
        m = PoseStamped()
        m.header.stamp, m.header.frame_id = now, "ctr_base"
        m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in tip)
        m.pose.orientation.w = 1.0
        tp.publish(m)

    probe.create_timer(0.02, publish)
    client = probe.create_client(Trigger, "calibrate")
    assert ros.wait_for(lambda: pol.inputs_fresh() and client.service_is_ready(), timeout=20)
    answer = client.call_async(Trigger.Request())
    assert ros.wait_for(answer.done, timeout=10) and answer.result().success
    assert ros.wait_for(lambda: pol.sweep_phase == "moving", timeout=30)
    assert ros.wait_for(lambda: pol.sweep_phase is None, timeout=15)
    assert "has not followed its commands" in pol.calibration_outcome
    assert pol.calibration.current is None and pol.state == "idle"
