"""Over DDS, the loop on a tracked tip: a ±20 % plant, the Aurora emulator at 40 Hz with σ = 0.25 mm per axis on a
pty, tracker_node through ndicapi, policy_node. With the newest tip and joints every tick (tip_input=latest, the
behaviour before ctr_policy.tip_estimator) the true tip circles the target by millimetres; with the default
model_offset it settles on it."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hw_rig import tracked_plant

from ctr_description import constraints, load_robot
from ctr_sim.kinematics import ConstantCurvature
from ctr_sim.plant import perturbed_robot

ndicapy = pytest.importorskip("ndicapy")
RIG = load_robot("rig_3tube")


@pytest.mark.serial  # a closed loop over DDS settling for fixed seconds: run alone (pytest.ini)
def test_policy_node_converges_on_the_true_tip_through_a_slow_noisy_tracker(ros, tmp_path):
    from geometry_msgs.msg import PointStamped, PoseStamped
    from rclpy.parameter import Parameter
    from scipy.spatial.transform import Rotation

    from ctr_hw_bridge.tracker_node import TrackerNode
    from ctr_policy.policy_node import PolicyNode

    rot, trans = Rotation.from_euler("xyz", [180.0, 0.0, 30.0], degrees=True), np.array([0.02, -0.01, -0.15])
    true_tip: list[tuple[float, np.ndarray]] = []

    def on_true(m: PoseStamped) -> None:
        p = m.pose.position
        true_tip.append((time.monotonic(), np.array([p.x, p.y, p.z])))

    with tracked_plant(ros, tmp_path, rot, trans, 3, "tracked_loop_probe", on_true, rate=40.0) as (_, link, probe):
        target_pub = probe.create_publisher(PointStamped, "target", 10)
        tracker = ros.add(TrackerNode(context=ros.context, parameter_overrides=[
            Parameter("port", value=link), Parameter("rate", value=40.0),
            Parameter("registration_file", value=str(tmp_path / "reg.yaml"))]))
        # targets the perturbed plant reaches, a few millimetres and degrees from home
        rng = np.random.default_rng(5)
        home = constraints.project(RIG, RIG.home_configuration)
        qs = constraints.project(RIG, home + rng.uniform(-1, 1, (2, 6)) * [0.008, 0.004, 0.003, 0.4, 0.4, 0.4])
        goals = ConstantCurvature(perturbed_robot(RIG, 1, 0.2)).tip_position(qs)

        def settle(tip_input: str, goal: np.ndarray, seconds: float) -> float:
            """Mean true-tip error (m) over the last second of `seconds` on goal, with a fresh policy_node."""
            policy = ros.add(PolicyNode(context=ros.context, parameter_overrides=[
                Parameter("policy", value="dls"), Parameter("stability_guard", value=False),
                Parameter("tip_input", value=tip_input)]))
            assert ros.wait_for(lambda: policy.inputs_fresh() and target_pub.get_subscription_count() >= 1, 30.0), \
                ({k: None if getattr(policy, k) is None else round(time.monotonic() - getattr(policy, f"{k}_time"), 2)
                  for k in ("q", "tip")}, target_pub.get_subscription_count(), len(true_tip), ros._thread.is_alive())
            msg = PointStamped()
            msg.header.frame_id = "ctr_base"
            msg.point.x, msg.point.y, msg.point.z = map(float, goal)
            target_pub.publish(msg)
            time.sleep(seconds)
            end = time.monotonic()
            errors = [np.linalg.norm(p - goal) for t, p in list(true_tip) if t > end - 1.0]
            ros.remove(policy)  # the next one starts afresh on the same chain
            return float(np.mean(errors))

        assert ros.wait_for(lambda: tracker.monitor._last_frame is not None and len(true_tip) > 10, 15.0)
        before = settle("latest", goals[0], 5.0)
        after = settle("model_offset", goals[1], 5.0)
        assert after < 0.3e-3, f"model_offset: true tip {after * 1e3:.3f} mm off (latest: {before * 1e3:.3f} mm)"
        assert before > max(2 * after, 0.5e-3), f"latest {before * 1e3:.3f} mm, model_offset {after * 1e3:.3f} mm"


@pytest.mark.parametrize(("params", "want"), [
    ({"tip_input": "fused"}, "parameter tip_input='fused': must be one of"),
    ({"tip_time_constant": -0.1}, "parameter tip_time_constant=-0.1"),
    ({"tip_delay": 2.0}, "parameter tip_delay=2.0"),
])
def test_policy_node_refuses_bad_tip_input_parameters(ros, params, want):
    from rclpy.parameter import Parameter

    from ctr_description.node_params import ParameterError
    from ctr_policy.policy_node import PolicyNode

    over = [Parameter("policy", value="dls")] + [Parameter(k, value=v) for k, v in params.items()]
    with pytest.raises(ParameterError, match=want.replace("(", r"\(")):
        PolicyNode(context=ros.context, parameter_overrides=over)
