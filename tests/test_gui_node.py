"""The GUI node, offscreen (pytest-qt), driven through its widgets and checked over DDS."""

from __future__ import annotations

import math
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped
from PySide6.QtCore import Qt
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from ctr_description import constraints as C
from ctr_description import load_robot
from ctr_gui.gui_node import GuiApp

RIG = load_robot("rig_3tube")
L = RIG.lengths


class Probe:
    """Listens to what the GUI publishes; can play a robot (joint_states, stop/arm services)."""

    def __init__(self, ros):
        self.node = ros.node("gui_probe")
        self.commands: list[tuple[float, JointState]] = []
        self.targets: list[PointStamped] = []
        self.node.create_subscription(JointState, "joint_commands",
                                      lambda m: self.commands.append((time.monotonic(), m)), 100)
        self.node.create_subscription(PointStamped, "target", self.targets.append, 100)
        self.state_pub = self.node.create_publisher(JointState, "joint_states", 10)

    def distinct(self) -> list[np.ndarray]:
        """Commands with the keep-alive repeats (consecutive equal ones) dropped."""
        out: list[np.ndarray] = []
        for k in range(len(self.commands)):
            if not out or not np.array_equal(out[-1], self.q(k)):
                out.append(self.q(k))
        return out

    def q(self, k: int = -1) -> np.ndarray:
        m = self.commands[k][1]
        return np.array([m.position[list(m.name).index(n)] for n in RIG.joint_names])


def make_gui(ros, qtbot, **kw) -> tuple[GuiApp, Probe]:
    probe = Probe(ros)
    gui = GuiApp(robot="rig_3tube", context=ros.context, check_workspace=False, **kw)
    qtbot.addWidget(gui.window)
    gui.window.show()
    qtbot.waitUntil(lambda: gui.node.count_subscribers("joint_commands") >= 1
                    and probe.node.count_publishers("joint_commands") >= 1, timeout=10000)
    qtbot.wait(300)  # let the probe's subscription match the GUI's publisher
    return gui, probe


@pytest.fixture
def gui(ros, qtbot):
    app, probe = make_gui(ros, qtbot)
    yield app, probe
    app.close()


def row(app, index):
    return app.window.joints.rows[index]


def test_slider_publishes_si_joint_state(gui, qtbot):
    app, probe = gui
    row(app, 3).slider.setValue(450)  # tube 1 rotation: 45.0 deg
    qtbot.waitUntil(lambda: len(probe.commands) >= 1, timeout=5000)
    m = probe.commands[-1][1]
    assert list(m.name) == RIG.joint_names
    q = probe.q()
    assert q[3] == pytest.approx(math.pi / 4, abs=1e-12)
    np.testing.assert_allclose(q[:3], np.array([0.1047, 0.05, 0.022]) - L, atol=1e-12)  # home, metres
    row(app, 0).slider.setValue(9000)  # tube 1 extension: exposed length 90.00 mm
    qtbot.waitUntil(lambda: abs(probe.q()[0] - (0.090 - L[0])) < 1e-12, timeout=5000)
    assert row(app, 0).entry.text() == "90.00"
    row(app, 4).entry.setText("-30")  # tube 2 rotation typed in degrees
    qtbot.keyClick(row(app, 4).entry, Qt.Key.Key_Return)
    qtbot.waitUntil(lambda: abs(probe.q()[4] + math.pi / 6) < 1e-12, timeout=5000)
    assert row(app, 4).slider.value() == -300


def test_interlocked_move_is_limited_and_never_published_infeasible(gui, qtbot):
    app, probe = gui
    row(app, 0).slider.setValue(1000)  # tube 1 to 10 mm: must stay 0.1 mm beyond tube 2 (50 mm)
    qtbot.waitUntil(lambda: len(probe.commands) >= 1, timeout=5000)
    qtbot.wait(200)
    assert (probe.q()[0] + L[0]) * 1e3 == pytest.approx(50.1, abs=1e-9)
    assert row(app, 0).slider.value() == 5010 and row(app, 0).entry.text() == "50.10"
    assert "tube 1 tip must stay >= 0.10 mm beyond the tip of tube 2" in app.window.msg.text()
    for t in np.linspace(5000, 0, 40):  # sweep tube 2 down through tube 3's tip and the slider floor
        row(app, 1).slider.setValue(int(t))
        qtbot.wait(5)
    row(app, 2).slider.setValue(2200)
    qtbot.wait(300)
    assert (probe.q()[1] + L[1]) * 1e3 == pytest.approx(22.1, abs=1e-9)
    for k in range(len(probe.commands)):
        assert C.is_feasible(RIG, probe.q(k)), probe.q(k)
    n = len(probe.distinct())
    for bad in ("nan", "inf", "abc", "500"):  # bad entries: message, nothing new sent
        row(app, 0).entry.setText(bad)
        qtbot.keyClick(row(app, 0).entry, Qt.Key.Key_Return)
        assert "not sent" in app.window.msg.text() or "not a" in app.window.msg.text()
        assert "c62828" in app.window.msg.styleSheet()  # red
    qtbot.wait(300)
    assert len(probe.distinct()) == n


def test_throttle_holds_and_the_last_value_arrives(ros, qtbot):
    from rclpy.parameter import Parameter

    app, probe = make_gui(ros, qtbot, max_rate=10.0, parameter_overrides=[Parameter("keepalive_period", value=0.0)])
    try:
        t0 = time.monotonic()
        for k in range(60):  # ~100 Hz of slider events for 0.6 s
            row(app, 3).slider.setValue(k * 10)
            qtbot.wait(10)
        duration = time.monotonic() - t0
        qtbot.waitUntil(lambda: abs(probe.q()[3] - math.radians(59.0)) < 1e-12, timeout=3000)  # trailing edge
        qtbot.wait(300)
        stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for _, m in probe.commands]
        assert len(stamps) <= duration * 10 + 2, (len(stamps), duration)
        # stamps are taken when published, a few ms after the throttle let the value go on a loaded machine
        assert np.all(np.diff(stamps) >= 0.1 - 1e-2), np.diff(stamps)
        n = len(probe.commands)
        row(app, 3).slider.setValue(590)  # unchanged: nothing new
        app.window.btn_home.click()
        app.window.btn_home.click()  # the second Home is no change
        qtbot.wait(400)
        assert len(probe.commands) == n + 1
    finally:
        app.close()


def test_keepalive_repeats_the_last_command_until_measured_there(gui, qtbot):
    """The bridge's watchdog holds a move after 0.5 s without commands: the GUI repeats until reached."""
    app, probe = gui
    row(app, 3).slider.setValue(900)  # one jump of 90 deg, then nothing from the operator
    qtbot.waitUntil(lambda: len(probe.commands) >= 4, timeout=3000)  # repeats without a robot answering
    gaps = np.diff([t for t, _ in probe.commands])
    assert np.all(gaps < 0.4), gaps  # well inside the 0.5 s watchdog
    for k in range(len(probe.commands)):
        np.testing.assert_array_equal(probe.q(k), probe.q(0))
    assert app.window.n_keepalive >= 3
    q_cmd = probe.q()
    q_meas = q_cmd.copy()
    q_meas[3] -= 0.2  # still on the way: the repeats go on
    probe.state_pub.publish(JointState(name=RIG.joint_names, position=[float(v) for v in q_meas]))
    n = len(probe.commands)
    qtbot.waitUntil(lambda: len(probe.commands) >= n + 2, timeout=3000)
    q_meas[3] = q_cmd[3] + 1e-4  # arrived (within 0.2 deg): quiet
    probe.state_pub.publish(JointState(name=RIG.joint_names, position=[float(v) for v in q_meas]))
    qtbot.waitUntil(lambda: app.window.measured_q is not None and abs(app.window.measured_q[3] - q_meas[3]) < 1e-9,
                    timeout=3000)
    qtbot.wait(300)
    n = len(probe.commands)
    qtbot.wait(700)
    assert len(probe.commands) == n


@pytest.mark.parametrize("button", ["stop", "disarm"])
def test_keepalive_never_resumes_a_stopped_move(gui, qtbot, button):
    app, probe = gui
    row(app, 3).slider.setValue(900)
    qtbot.waitUntil(lambda: app.window.n_keepalive >= 2, timeout=3000)  # repeating, nothing measured
    if button == "stop":
        app.window.btn_stop.click()
    else:
        app.window._arm(False)
    qtbot.wait(300)
    n = len(probe.commands)
    qtbot.wait(700)
    assert len(probe.commands) == n


def test_measured_states_are_shown_but_not_republished(gui, qtbot):
    app, probe = gui
    q_meas = C.project(RIG, RIG.home_configuration)
    for k in range(25):
        q_meas = q_meas.copy()
        q_meas[3] = 0.01 * k
        m = JointState(name=RIG.joint_names, position=[float(v) for v in q_meas])
        probe.state_pub.publish(m)
        qtbot.wait(20)
    qtbot.waitUntil(lambda: row(app, 3).measured.text() == "measured: 13.75 deg", timeout=3000)
    assert row(app, 3).entry.text() == "0.00"  # initialised once from the first state, not following
    qtbot.wait(300)
    assert probe.commands == [] and app.window.n_published == 0
    app.window.btn_sync.click()  # explicit operator action: adopt the measured state and send it
    qtbot.waitUntil(lambda: len(probe.commands) == 1, timeout=3000)
    assert probe.q()[3] == pytest.approx(0.24)


def test_cartesian_panel_publishes_target(gui, qtbot):
    app, probe = gui
    cart = app.window.cart
    qtbot.waitUntil(lambda: probe.node.count_publishers("target") >= 1, timeout=5000)
    for e, v in zip(cart.entries, ("10", "-5.5", "60"), strict=True):
        e.setText(v)
    cart.send.click()
    qtbot.waitUntil(lambda: len(probe.targets) == 1, timeout=5000)
    t = probe.targets[-1]
    assert t.header.frame_id == "ctr_base"
    assert (t.point.x, t.point.y, t.point.z) == pytest.approx((0.010, -0.0055, 0.060), abs=1e-12)
    qtbot.mouseClick(cart.nudges[2][1], Qt.MouseButton.LeftButton)  # +z by the 1 mm step
    qtbot.waitUntil(lambda: len(probe.targets) == 2, timeout=5000)
    assert probe.targets[-1].point.z == pytest.approx(0.061, abs=1e-12)
    cart.entries[0].setText("nan")
    cart.send.click()
    assert "NaN" in app.window.msg.text()
    cart.follow.setChecked(True)  # follow: every edit streams (throttled)
    cart.entries[0].setText("")
    qtbot.keyClicks(cart.entries[0], "12")
    qtbot.waitUntil(lambda: probe.targets[-1].point.x == pytest.approx(0.012), timeout=5000)


class BallWorkspace:
    """Stand-in for ctr_sim.workspace.Workspace: a ball of radius 30 mm around (0, 0, 50) mm."""

    c = np.array([0.0, 0.0, 0.05])

    def contains(self, p):
        return np.linalg.norm(np.asarray(p) - self.c, axis=-1) <= 0.03

    def nearest(self, p):
        v = np.asarray(p, dtype=float) - self.c
        n = np.linalg.norm(v, axis=-1, keepdims=True)
        return np.where(n <= 0.03, self.c + v, self.c + v / n * 0.03)


def test_cartesian_workspace_feedback(gui, qtbot):
    app, probe = gui
    app.window.workspace_getter = BallWorkspace
    cart = app.window.cart
    qtbot.waitUntil(lambda: probe.node.count_publishers("target") >= 1, timeout=5000)
    for e, v in zip(cart.entries, ("0", "0", "150"), strict=True):
        e.setText(v)
    cart.send.click()
    qtbot.waitUntil(lambda: len(probe.targets) == 1, timeout=5000)
    assert probe.targets[-1].point.z == pytest.approx(0.08)
    assert "outside the reachable workspace" in cart.reach.text()
    cart.entries[2].setText("60")
    cart.send.click()
    assert cart.reach.text() == "workspace: reachable"


def _trigger_server(calls: list, name: str, message: str):
    """A std_srvs/Trigger callback that records its calls under `name` and answers `message`."""
    def on_call(req, res):
        calls.append(name)
        res.success, res.message = True, message
        return res
    return on_call


def test_stop_and_arm_call_the_services_found(gui, ros, qtbot):
    app, probe = gui
    calls = []
    on_stop = _trigger_server(calls, "stop", "stopped")

    def on_arm(req, res):
        calls.append(("arm", req.data))
        res.success = True
        return res

    probe.node.create_service(Trigger, "fake_robot/stop", on_stop)
    probe.node.create_service(SetBool, "fake_robot/arm", on_arm)
    qtbot.waitUntil(lambda: "/fake_robot/stop" in [n for n, _ in app.node.get_service_names_and_types()],
                    timeout=5000)
    app.window.btn_stop.click()
    qtbot.waitUntil(lambda: calls == ["stop"], timeout=5000)
    qtbot.waitUntil(lambda: "ok stopped" in app.window.msg.text(), timeout=5000)
    qtbot.waitUntil(lambda: app.window.btn_arm.isEnabled(), timeout=5000)
    app.window.btn_arm.click()
    qtbot.waitUntil(lambda: ("arm", True) in calls, timeout=5000)
    assert app.window.btn_arm.text() == "Disarm"
    app.window.btn_arm.click()
    qtbot.waitUntil(lambda: ("arm", False) in calls, timeout=5000)


def test_calibrate_stops_the_gui_commands_and_calls_the_policy_nodes_service(gui, ros, qtbot):
    app, probe = gui
    calls = []
    on_calibrate = _trigger_server(calls, "calibrate", "calibration sweep: planning")
    assert not app.window.btn_calibrate.isEnabled()  # nothing to call yet
    app.window.cart.follow.setChecked(True)
    probe.node.create_service(Trigger, "fake_policy/calibrate", on_calibrate)
    qtbot.waitUntil(lambda: app.window.btn_calibrate.isEnabled(), timeout=5000)
    assert "/fake_policy/calibrate" in app.window.btn_calibrate.toolTip()
    app.window.btn_calibrate.click()
    qtbot.waitUntil(lambda: calls == ["calibrate"], timeout=5000)
    qtbot.waitUntil(lambda: "ok calibration sweep: planning" in app.window.msg.text(), timeout=5000)
    assert not app.window.cart.follow.isChecked()  # the sweep moves the robot, not the GUI


def test_screenshot_writes_a_png_of_the_window(ros_env, tmp_path):
    out = tmp_path / "gui.png"
    gui_node = Path(sys.executable).with_name("gui_node")
    cmd = [str(gui_node)] if gui_node.exists() else [sys.executable, "-m", "ctr_gui.gui_node"]
    env = dict(ros_env)
    env.pop("QT_QPA_PLATFORM", None)  # --screenshot must go offscreen by itself
    r = subprocess.run([*cmd, "--screenshot", str(out), "--wait", "0.3"], env=env, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    width, height = struct.unpack(">II", data[16:24])
    assert width >= 800 and height >= 500


def test_with_the_simulated_robot_end_to_end(gui, ros, qtbot):
    from ctr_sim.sim_node import SimNode

    app, probe = gui
    ros.add(SimNode(context=ros.context))
    qtbot.waitUntil(lambda: app.window.measured_q is not None and app.window.backbone is not None, timeout=10000)
    qtbot.waitUntil(lambda: app.node.count_publishers("joint_commands") >= 1
                    and app.node.count_subscribers("joint_commands") >= 2, timeout=10000)
    qtbot.wait(300)
    assert probe.commands == []  # hundreds of measured states, no command
    row(app, 0).slider.setValue(10000)  # tube 1 exposed length 100 mm: 4.7 mm at 10 mm/s
    qtbot.waitUntil(lambda: row(app, 0).measured.text() == "measured: 100.00 mm", timeout=5000)
    assert len(probe.distinct()) == 1 and row(app, 0).entry.text() == "100.00"
    qtbot.wait(300)
    n = len(probe.commands)  # keep-alive repeats while the simulator moved, quiet once it got there
    qtbot.wait(600)
    assert len(probe.commands) == n
    assert app.window.tip is not None and app.window.tip[2] > 0.0
    qtbot.waitUntil(lambda: "ctr_sim: simulated robot" in app.window.diag_label.text(), timeout=3000)
