"""The tracked loop over DDS: policy_node on tracker_node's tip (Aurora emulator, real ndicapi over a pty).

A silent tracker (frozen stream, missing tool) must stop the policy's commands (stale input) and
valid poses must resume them; and the simulated rig chain (`ctr-sim-hardware`: GRBL emulators,
Aurora emulator, perturbed plant, bridge, tracker, policy as separate processes) must run.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from hw_rig import tracked_plant

from ctr_description import constraints, load_robot
from ctr_sim.kinematics import ConstantCurvature

ndicapy = pytest.importorskip("ndicapy")
RIG = load_robot("rig_3tube")


def test_policy_stops_commanding_while_the_tracker_is_silent_and_resumes_on_valid_poses(ros, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped, PoseStamped
    from rclpy.parameter import Parameter
    from scipy.spatial.transform import Rotation
    from sensor_msgs.msg import JointState

    from ctr_hw_bridge.tracker_node import TrackerNode
    from ctr_policy.policy_node import PolicyNode

    rot, trans = Rotation.from_euler("z", 40, degrees=True), np.array([0.01, 0.0, -0.3])
    commands: list[float] = []
    tips: list[float] = []
    diags: list[tuple[float, str]] = []
    with tracked_plant(ros, tmp_path, rot, trans, 2, "stale_probe") as (em, link, probe):
        probe.create_subscription(JointState, "joint_commands", lambda m: commands.append(time.monotonic()), 100)
        probe.create_subscription(PoseStamped, "tip_pose", lambda m: tips.append(time.monotonic()), 100)
        probe.create_subscription(DiagnosticArray, "/diagnostics", lambda m: diags.extend(
            (time.monotonic(), s.message) for s in m.status if s.name.endswith(": policy")), 100)
        target_pub = probe.create_publisher(PointStamped, "target", 10)
        ros.add(TrackerNode(context=ros.context, parameter_overrides=[
            Parameter("port", value=link), Parameter("rate", value=40.0), Parameter("stale_timeout", value=0.2),
            Parameter("registration_file", value=str(tmp_path / "reg.yaml"))]))
        ros.add(PolicyNode(context=ros.context, parameter_overrides=[
            Parameter("policy", value="dls"), Parameter("stale_timeout", value=0.3)]))
        assert ros.wait_for(lambda: len(tips) > 10, 15.0)
        # a far target keeps the policy commanding every tick while its inputs are fresh
        q = constraints.sample(RIG, 1, np.random.default_rng(4))[0]
        target = PointStamped()
        target.header.frame_id = "ctr_base"
        target.point.x, target.point.y, target.point.z = map(float, ConstantCurvature(RIG).tip_position(q))
        target_pub.publish(target)

        def count(a: list[float], t0: float, t1: float) -> int:
            return sum(1 for t in a if t0 <= t < t1)

        def silenced(fault: str, stop, restart) -> None:
            assert ros.wait_for(lambda: count(commands, time.monotonic() - 0.5, 1e18) > 25, 10.0), fault
            t0 = time.monotonic()
            stop()
            time.sleep(1.6)
            t1 = time.monotonic()
            # tracker silent within its stale timeout (0.2 s), policy stale 0.3 s later: none after 0.8 s
            assert count(tips, t0 + 0.5, t1) == 0, fault
            assert count(commands, t0 + 0.8, t1) == 0, (fault, count(commands, t0 + 0.8, t1))
            assert any(t >= t0 and m.startswith("stale input") for t, m in diags), fault
            restart()
            assert ros.wait_for(lambda: count(commands, t1, 1e18) > 25, 10.0), f"{fault}: commands did not resume"
            assert any(t >= t1 and "tracking resumed" in m for t, m in diags), fault

        silenced("frozen", lambda: setattr(em.sensor, "frozen", True), lambda: setattr(em.sensor, "frozen", False))
        silenced("missing", lambda: setattr(em.sensor, "dropout_rate", 1.0),
                 lambda: setattr(em.sensor, "dropout_rate", 0.0))


def test_the_simulated_rig_chain_runs_as_processes(ros_env, tmp_path):
    """ctr-sim-hardware: 7 processes, homing and arming over the bridge's services, the tip tracked through them."""
    import re
    import subprocess
    import sys
    from pathlib import Path

    exe = str(Path(sys.executable).parent / "ctr-sim-hardware")
    # model_ik: the policy's IK on the nominal model, commanded at once, so the plant moves through the bridge and
    # the boards at their speed (the closed loop on the tracked tip is measured by bench/tracker_loop.py)
    r = subprocess.run([exe, "--targets", "1", "--settle", "6", "--links", str(tmp_path), "--mode", "model_ik"],
                       env=ros_env, capture_output=True, text=True, timeout=150)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "homed and armed" in r.stdout and "exited early" not in r.stdout, r.stdout
    vs_true = float(re.search(r"tracked tip vs true tip: median ([\d.]+) mm", r.stdout).group(1))
    start, final = (float(v) for v in re.search(r"true tip error ([\d.]+) -> ([\d.]+) mm after", r.stdout).groups())
    # the tracker measures the plant's tip through the emulator (σ 0.25 mm/axis: 0.4 mm RMS, a frame or two late)
    assert vs_true < 1.0, r.stdout
    # the policy drove the plant to the target through the bridge and the GRBL boards (within the model's error)
    assert final < 0.3 * start, r.stdout
    logs = {p.name for p in (tmp_path / "logs").iterdir()}
    assert {"grbl_translation.log", "grbl_rotation.log", "aurora_emulator.log", "ctr_sim_plant.log",
            "ctr_hw_bridge.log", "ctr_tracker.log", "ctr_policy.log"} == logs
