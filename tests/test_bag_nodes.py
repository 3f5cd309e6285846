"""record_node and play_node over DDS: a live session round trip, a SIGKILLed recorder at 1 kHz."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped, PoseStamped
from rclpy.parameter import Parameter
from rosbags.rosbag2 import Reader
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from ctr_description import constraints as C
from ctr_description import load_robot
from ctr_sim.kinematics import ConstantCurvature
from ctr_sim.sim_node import SimNode
from ctr_teleop.bags import IncompleteBagError, open_bag, recover_bag
from ctr_teleop.bags.cli import main as cli
from ctr_teleop.bags.typedefs import deserialize
from ctr_teleop.play_node import PlayNode
from ctr_teleop.record_node import DEFAULT_TOPICS, RecordNode

# closed-loop tracking and timing bars at 100 Hz over DDS: `make test` runs these alone (pytest.ini)
pytestmark = pytest.mark.serial

RIG = load_robot("rig_3tube")
FK = ConstantCurvature(RIG)


def waypoints() -> list[np.ndarray]:
    q0 = C.project(RIG, RIG.home_configuration)
    q1 = q0.copy()
    q1[0] -= 0.004  # retract the inner tube 4 mm (0.4 s at 10 mm/s)
    q1[3] += 0.6
    q2 = q1.copy()
    q2[3] -= 1.0
    q2[1] -= 0.002
    out = [q0, C.project(RIG, q1), C.project(RIG, q2)]
    assert all(C.is_feasible(RIG, q) for q in out) and not np.allclose(out[1], out[2])
    return out


def _tip(msg) -> np.ndarray:
    p = msg.pose.position
    return np.array([p.x, p.y, p.z])


PERIOD = [Parameter("motion", value="period")]  # one period per tick: the replay repeats the configurations


def test_round_trip_live_session_replayed_into_a_fresh_simulator(ros, tmp_path):
    bag = tmp_path / "session"
    ros.add(SimNode(context=ros.context, parameter_overrides=PERIOD))
    rec = ros.add(RecordNode(["-o", str(bag)], context=ros.context))
    drv = ros.node("driver")
    cmd = drv.create_publisher(JointState, "joint_commands", 10)
    tgt = drv.create_publisher(PointStamped, "target", 10)
    assert ros.wait_for(lambda: all(rec._subs.get(rec.resolve_topic_name(t)) for t in DEFAULT_TOPICS), 10)
    assert ros.wait_for(lambda: cmd.get_subscription_count() >= 2 and tgt.get_subscription_count() >= 1, 10)
    time.sleep(0.3)
    sent = 0
    for q in [*waypoints()[1:], waypoints()[0]]:
        end = time.monotonic() + 0.9  # long enough to settle at the velocity limits
        while time.monotonic() < end:
            m = JointState(name=RIG.joint_names, position=[float(v) for v in q])
            m.header.stamp = drv.get_clock().now().to_msg()
            cmd.publish(m)
            t = PointStamped()
            t.header.frame_id = "ctr_base"
            t.point.x, t.point.y, t.point.z = map(float, FK.tip_position(q))
            tgt.publish(t)
            sent += 1
            time.sleep(0.02)
    time.sleep(0.4)
    rec.stop()

    # read it back with rosbags: real rosbag2 v9 MCAP, offered QoS recorded, nothing dropped
    with Reader(bag) as r:
        conns = {c.topic: c for c in r.connections}
        assert set(conns) == {"/target", "/joint_commands", "/joint_states", "/tip_pose", "/diagnostics"}
        assert conns["/tip_pose"].msgtype == "geometry_msgs/msg/PoseStamped"
        assert conns["/joint_commands"].ext.offered_qos_profiles  # what the driver offered
        assert conns["/joint_commands"].msgcount == sent and conns["/target"].msgcount == sent
        recorded = [(t, c.topic, deserialize(d, c.msgtype)) for c, t, d in r.messages()]
    t_cmd0 = next(t for t, topic, _ in recorded if topic == "/joint_commands")
    rec_tips = np.array([[(t - t_cmd0) * 1e-9, *_tip(m)] for t, topic, m in recorded if topic == "/tip_pose"])

    # replay the commands (remapped) into a fresh simulator in its own namespace, with /clock
    ros.add(SimNode(context=ros.context, namespace="replay", parameter_overrides=PERIOD))
    probe = ros.node("probe")
    tips: list[tuple[float, np.ndarray]] = []
    cmds: list[float] = []
    clocks: list[int] = []
    probe.create_subscription(PoseStamped, "/replay/tip_pose", lambda m: tips.append((time.time_ns(), _tip(m))), 1000)
    probe.create_subscription(JointState, "/replay/joint_commands", lambda m: cmds.append(time.time_ns()), 1000)
    probe.create_subscription(Clock, "/clock", lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec), 100)
    assert ros.wait_for(lambda: len(tips) > 5)
    player = ros.add(PlayNode([str(bag), "--topics", "joint_commands", "--clock", "50",
                               "--wait-for-topics", "/replay/joint_commands"], context=ros.context,
                              cli_args=["--ros-args", "-r", "joint_commands:=/replay/joint_commands"]))
    assert ros.wait_for(player.done.is_set, timeout=15)
    time.sleep(0.4)
    assert player.stats.published == sent and len(cmds) == sent
    info = open_bag(bag).info
    assert clocks and info.start <= min(clocks) and max(clocks) <= info.end and clocks == sorted(clocks)

    rep = np.array([[(t - cmds[0]) * 1e-9, *p] for t, p in tips])

    def path(samples: np.ndarray) -> np.ndarray:
        """The distinct tip positions in order (idle repeats dropped)."""
        keep = np.r_[True, np.linalg.norm(np.diff(samples[:, 1:], axis=0), axis=1) > 1e-12]
        return samples[keep]

    a, b = path(rec_tips), path(rep)
    assert np.sum(np.linalg.norm(np.diff(a[:, 1:], axis=0), axis=1)) > 0.005  # the session really moved the tip
    # Every waypoint is held until the robot settles, so the replayed simulator passes through exactly
    # the recorded configurations, in order. (On a loaded machine a few tip_pose samples of either run
    # can be overwritten in the publisher's keep-last queue before they are taken, so match in order
    # rather than index by index.)
    j = 0
    matched = []
    for k, p in enumerate(a[:, 1:]):
        while j < len(b) and np.linalg.norm(b[j, 1:] - p) > 1e-9:
            j += 1
        if j < len(b):
            matched.append((k, j))
    assert len(matched) >= 0.9 * len(a), (len(matched), len(a), len(b))
    # ... at the recorded times (after the initial pose): the replay keeps the recorded spacing up to a few
    # sim ticks, and runs as a whole at most a little late (both references are receive times, and a
    # loaded CI machine can delay the first command's delivery or a sim tick by tens of milliseconds).
    offsets = np.array([b[j, 0] - a[k, 0] for k, j in matched[1:]])
    shift = np.median(offsets)
    assert abs(shift) < 0.15, shift
    jitter = np.median(np.abs(offsets - shift))
    assert jitter < 0.03, (jitter, shift)
    # and the same settled end point, exactly
    np.testing.assert_allclose(rep[-1, 1:], rec_tips[-1, 1:], atol=1e-9)
    np.testing.assert_allclose(rep[-1, 1:], FK.tip_position(waypoints()[0]), atol=1e-9)
    # the report of the live session, made offline as a user would (after the nodes are gone)
    ros.remove_all()
    assert cli(["report", str(bag)]) == 0 and (bag / "report" / "tracking_error.png").is_file()


@pytest.mark.timeout(90)
def test_sigkilled_recorder_at_1khz_is_recoverable(ros, ros_env, tmp_path):
    bag = tmp_path / "killed"
    topic = "/kill_test/joint_states"
    proc = subprocess.Popen([sys.executable, "-m", "ctr_teleop.record_node", topic, "-o", str(bag)], env=ros_env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        node = ros.node("fast_publisher")
        from rclpy.qos import QoSProfile

        pub = node.create_publisher(JointState, topic, QoSProfile(depth=1000))
        assert ros.wait_for(lambda: pub.get_subscription_count() >= 1, timeout=20)
        time.sleep(0.3)
        n = 2000
        t0 = time.monotonic()
        msg = JointState(name=RIG.joint_names)
        for i in range(n):  # 1 kHz for 2 s
            wait = t0 + i * 1e-3 - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            msg.header.stamp.sec = i
            msg.position = [float(i)] * 6
            pub.publish(msg)
        time.sleep(0.6)  # > flush_interval: everything received is on disk
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    with pytest.raises(IncompleteBagError, match="ctr-bag recover"):
        open_bag(bag)
    assert open_bag(bag, salvage=True).info.message_count == n
    rep = recover_bag(bag)
    assert rep.recovered == n, rep.summary()
    with Reader(bag) as r:
        seqs = [deserialize(d, c.msgtype).header.stamp.sec for c, _, d in r.messages()]
    assert seqs == list(range(n))  # all of them, in order: none dropped at 1 kHz
    assert cli(["report", str(bag)]) == 0
    assert f"{n} messages were recovered" in (bag / "report" / "report.md").read_text()


def test_recorded_targets_replayed_into_simulator_and_policy_reproduce_the_session(ros, tmp_path):
    """Record sim + policy following a path, replay only `target` into a fresh sim + policy, compare tips."""
    from ctr_policy.policy_node import PolicyNode
    from ctr_teleop.path_node import PathNode

    home_tip = FK.tip_position(C.project(RIG, RIG.home_configuration))
    wp = tmp_path / "wp.csv"
    pts = (home_tip, home_tip + np.array([-0.008, 0.005, 0.003]), home_tip + np.array([-0.012, -0.002, 0.006]))
    wp.write_text("\n".join(",".join(f"{v:.6f}" for v in p) for p in pts))
    bag = tmp_path / "policy_session"
    pol = [Parameter("policy", value="dls")]
    ros.add(SimNode(context=ros.context))
    ros.add(PolicyNode(context=ros.context, parameter_overrides=pol))
    rec = ros.add(RecordNode(["-o", str(bag), "target", "tip_pose"], context=ros.context))
    announcer = ros.node("target_announcer").create_publisher(PointStamped, "target", 10)  # the topic exists now
    assert ros.wait_for(lambda: rec._subs.get("/tip_pose") and rec._subs.get("/target"), 30)
    assert announcer.get_subscription_count() >= 2  # policy and recorder
    path = ros.add(PathNode(context=ros.context, parameter_overrides=[
        # 5 mm/s: at 10 mm/s the two closed loops' lags (speed x latency) differed by 1.0-1.6 mm mean on a
        # machine that ran the nodes 1.6x slower, with this code and the code before it alike
        Parameter("path", value=str(wp)), Parameter("speed", value=0.005), Parameter("start_delay", value=1.5)]))
    # the path holds its (home) start point for start_delay, so the recorder's late subscription to
    # `target` (topics are discovered from the graph) misses no motion
    time.sleep(path.path.duration + 2.5)
    ros.executor.remove_node(path)
    time.sleep(0.2)
    rec.stop()
    recorded = [(t, c.topic, deserialize(d, c.msgtype)) for c, t, d in Reader(bag).__enter__().messages()]
    t0 = next(t for t, topic, _ in recorded if topic == "/target")
    rec_tips = np.array([[(t - t0) * 1e-9, *_tip(m)] for t, topic, m in recorded if topic == "/tip_pose" and t >= t0])

    ros.add(SimNode(context=ros.context, namespace="replay"))
    ros.add(PolicyNode(context=ros.context, namespace="replay", parameter_overrides=pol))
    probe = ros.node("replay_probe")
    tips: list[tuple[int, np.ndarray]] = []
    first_target: list[int] = []
    probe.create_subscription(PoseStamped, "/replay/tip_pose", lambda m: tips.append((time.time_ns(), _tip(m))), 1000)
    probe.create_subscription(PointStamped, "/replay/target",
                              lambda m: first_target or first_target.append(time.time_ns()), 10)
    assert ros.wait_for(lambda: len(tips) > 5)
    player = ros.add(PlayNode([str(bag), "--topics", "target", "--wait-for-topics", "/replay/target"],
                              context=ros.context, cli_args=["--ros-args", "-r", "target:=/replay/target"]))
    assert ros.wait_for(player.done.is_set, timeout=40)
    time.sleep(0.5)
    rep = np.array([[(t - first_target[0]) * 1e-9, *p] for t, p in tips if t >= first_target[0]])
    moved = np.linalg.norm(rec_tips[-1, 1:] - rec_tips[0, 1:])
    assert moved > 0.008  # the session really moved the tip along the path
    # the closed loop is re-run, not copied, and its timing on a loaded machine varies by tenths of a
    # second: compare the paths the tip took (each trajectory's distance to the other, both ways)
    def dist(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.linalg.norm(x[:, None, 1:] - y[None, :, 1:], axis=2).min(axis=1)

    dev = np.concatenate([dist(rep, rec_tips), dist(rec_tips, rep)])
    assert dev.mean() < 6e-4 and dev.max() < 3e-3, (dev.mean(), dev.max())  # the path spans 13 mm
    b = np.stack([np.interp(rep[-1, 0], rep[:, 0], rep[:, k]) for k in (1, 2, 3)])
    a = rec_tips[-1, 1:]
    np.testing.assert_allclose(b, a, atol=1e-3)  # both end at the path's end (within the tolerance)
