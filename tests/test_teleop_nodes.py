"""Teleop nodes over DDS: haptic clutching, spacemouse rate control, keyboard nudges, scripted paths."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped, PoseStamped, Twist
from rclpy.parameter import Parameter
from sensor_msgs.msg import Joy

from ctr_teleop.haptic_node import HapticNode
from ctr_teleop.keyboard_node import KeyboardNode
from ctr_teleop.path_node import PathNode
from ctr_teleop.spacemouse_node import SpacemouseNode


class Listener:
    def __init__(self, ros):
        self.node = ros.node("teleop_probe")
        self.targets: list[PointStamped] = []
        self.node.create_subscription(PointStamped, "target", self.targets.append, 100)

    def last(self) -> np.ndarray:
        p = self.targets[-1].point
        return np.array([p.x, p.y, p.z])


def pose(p) -> PoseStamped:
    m = PoseStamped()
    m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in p)
    return m


def test_haptic_clutch_moves_scaled_and_release_holds(ros):
    node = ros.add(HapticNode(context=ros.context, parameter_overrides=[
        Parameter("scale", value=0.5), Parameter("axis_map", value=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]),
        Parameter("max_speed", value=1.0)]))
    lis = Listener(ros)
    dev = lis.node.create_publisher(PoseStamped, "phantom/pose", 10)
    btn = lis.node.create_publisher(Joy, "phantom/button", 10)
    assert ros.wait_for(lambda: len(lis.targets) > 5 and dev.get_subscription_count() and btn.get_subscription_count())
    start = lis.last()
    d0 = np.array([0.1, 0.2, 0.3])
    dev.publish(pose(d0))
    time.sleep(0.1)
    dev.publish(pose(d0 + np.array([0.01, 0, 0])))  # not clutched: no motion
    time.sleep(0.2)
    np.testing.assert_allclose(lis.last(), start, atol=1e-12)
    dev.publish(pose(d0))
    time.sleep(0.1)
    btn.publish(Joy(buttons=[1]))
    assert ros.wait_for(lambda: node.mapper.engaged)
    dev.publish(pose(d0 + np.array([0.01, -0.006, 0.004])))
    expected = start + 0.5 * np.array([0.01, -0.006, 0.004])
    assert ros.wait_for(lambda: np.allclose(lis.last(), expected, atol=1e-9), timeout=5)
    btn.publish(Joy(buttons=[0]))
    assert ros.wait_for(lambda: not node.mapper.engaged)
    dev.publish(pose(d0 + np.array([0.05, 0.05, 0.05])))  # released: the target holds
    time.sleep(0.3)
    np.testing.assert_allclose(lis.last(), expected, atol=1e-9)
    assert lis.targets[-1].header.frame_id == "ctr_base"


def test_haptic_target_is_clamped_to_the_workspace(ros):
    node = ros.add(HapticNode(context=ros.context, parameter_overrides=[Parameter("scale", value=1.0),
                                                                       Parameter("max_speed", value=10.0)]))
    lis = Listener(ros)
    dev = lis.node.create_publisher(PoseStamped, "phantom/pose", 10)
    btn = lis.node.create_publisher(Joy, "phantom/button", 10)
    assert ros.wait_for(lambda: dev.get_subscription_count() and btn.get_subscription_count() and lis.targets)
    dev.publish(pose([0, 0, 0]))
    time.sleep(0.1)
    btn.publish(Joy(buttons=[1]))
    assert ros.wait_for(lambda: node.mapper.engaged)
    dev.publish(pose([0.3, 0, 0]))  # 300 mm sideways: far outside the +-70 mm workspace
    time.sleep(0.4)
    assert node.out.workspace.contains(lis.last())
    assert node.out.clamped_count > 0


def test_spacemouse_integrates_velocity_and_stops_when_input_stops(ros):
    ros.add(SpacemouseNode(context=ros.context, parameter_overrides=[
        Parameter("scale", value=0.01), Parameter("deadband", value=0.0), Parameter("input_timeout", value=0.2),
        Parameter("clamp_to_workspace", value=False)]))
    lis = Listener(ros)
    tw = lis.node.create_publisher(Twist, "spacenav/twist", 10)
    assert ros.wait_for(lambda: tw.get_subscription_count() and lis.targets)
    start = lis.last()
    t0 = time.monotonic()
    while time.monotonic() - t0 < 0.5:
        m = Twist()
        m.linear.z = 1.0  # 10 mm/s
        tw.publish(m)
        time.sleep(0.02)
    time.sleep(0.4)  # input stops: target must stop
    moved = lis.last() - start
    assert 0.003 < moved[2] < 0.008 and abs(moved[0]) < 1e-12
    held = lis.last()
    time.sleep(0.3)
    np.testing.assert_array_equal(lis.last(), held)


def test_keyboard_nudges_from_a_stream(ros):
    r, w = os.pipe()
    stream = os.fdopen(r, "r")
    ros.add(KeyboardNode(stream=stream, context=ros.context,
                         parameter_overrides=[Parameter("clamp_to_workspace", value=False)]))
    lis = Listener(ros)
    assert ros.wait_for(lambda: len(lis.targets) > 2)
    start = lis.last()
    os.write(w, b"4rr3a")  # step 5 mm, +z twice, step 1 mm, -x
    assert ros.wait_for(lambda: np.allclose(lis.last() - start, [-0.001, 0, 0.010], atol=1e-12), timeout=5)
    os.close(w)


@pytest.mark.parametrize("preset,model", [("line", "constant_curvature"), ("circle", "constant_curvature"),
                                          ("circle", "cosserat")])
def test_path_node_publishes_the_preset_at_its_speed(ros, preset, model):
    from ctr_teleop.paths import thesis_presets

    node = ros.add(PathNode(context=ros.context, parameter_overrides=[
        Parameter("path", value=preset), Parameter("speed", value=0.02), Parameter("start_delay", value=0.0),
        Parameter("model", value=model)]))
    np.testing.assert_allclose(node.path.points, thesis_presets(model=model)[preset].points)  # placed for the model
    lis = Listener(ros)
    assert ros.wait_for(lambda: len(lis.targets) > 50, timeout=10)
    pts = np.array([[m.point.x, m.point.y, m.point.z] for m in lis.targets])
    ts = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in lis.targets])
    speeds = np.linalg.norm(np.diff(pts, axis=0), axis=1) / np.maximum(np.diff(ts), 1e-9)
    assert np.median(speeds) == pytest.approx(0.02, rel=0.05)
    d = np.linalg.norm(pts[:, None] - node.path.at(np.linspace(0, node.path.duration, 3000))[None], axis=2).min(1)
    assert d.max() < 1e-4  # every target lies on the path


def test_path_node_starts_its_clock_at_its_first_tick(ros):
    """Start-up time between construction and the first spin does not eat the start delay: the first
    targets are the path's start (before, a fresh process's first target was 0.7 s along the path)."""
    lis = Listener(ros)
    node = PathNode(context=ros.context, parameter_overrides=[
        Parameter("path", value="line"), Parameter("speed", value=0.005), Parameter("start_delay", value=2.0)])
    time.sleep(2.5)  # longer than the start delay, before anything spins the node
    ros.add(node)
    assert ros.wait_for(lambda: len(lis.targets) > 5, timeout=10)
    first = np.array([lis.targets[0].point.x, lis.targets[0].point.y, lis.targets[0].point.z])
    np.testing.assert_allclose(first, node.path.at(0.0), atol=1e-9)


def test_path_node_holds_its_start_until_target_has_a_subscriber(ros):
    """Over DDS a controller can match seconds after the path node starts: the path waits for it (before, its
    first target could be far along the path, a jump the hybrid planned for while the target ran on)."""
    node = ros.add(PathNode(context=ros.context, parameter_overrides=[
        Parameter("path", value="line"), Parameter("speed", value=0.02), Parameter("start_delay", value=0.0)]))
    time.sleep(1.5)  # spinning, with nobody on `target`: 30 mm along the line at 20 mm/s if it did not wait
    assert node.t0 is None and node.elapsed() == 0.0
    lis = Listener(ros)
    assert ros.wait_for(lambda: len(lis.targets) > 40, timeout=10)
    first = np.array([lis.targets[0].point.x, lis.targets[0].point.y, lis.targets[0].point.z])
    assert np.linalg.norm(first - node.path.at(0.0)) < 2e-3  # at most 0.1 s along (the reader's side matching)
    pts = np.array([[m.point.x, m.point.y, m.point.z] for m in lis.targets])
    assert np.linalg.norm(pts[-1] - pts[0]) > 5e-3  # and then the path runs


def test_path_node_rejects_a_bad_file(ros, tmp_path):
    from ctr_description.node_params import NodeConfigError

    f = tmp_path / "p.csv"
    f.write_text("1,2\n")
    with pytest.raises(NodeConfigError, match=r"not three numbers|not \[x, y, z\]|waypoint"):
        PathNode(context=ros.context, parameter_overrides=[Parameter("path", value=str(f))])
