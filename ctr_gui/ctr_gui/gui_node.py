"""The GUI node (`ros2 run ctr_gui gui_node`): a thin rclpy shell around the Qt window.

rclpy is spun from a Qt timer on the GUI thread (SingleThreadedExecutor, never blocking), so
every callback may touch widgets directly. Topics (relative, so `--namespace` selects a robot):
publishes `joint_commands` (sensor_msgs/JointState, SI, throttled, on change, and repeated every
`keepalive_period` until joint_states show it reached, so the bridge's watchdog lets it finish),
`target` (geometry_msgs/PointStamped, m, in ctr_base, or rcm for a robot on an RCM base) and
`/diagnostics`; subscribes `joint_states`, `tip_pose`, `backbone`, `target` (drawn, from any
source) and `/diagnostics`. Stop calls every std_srvs/Trigger service named `stop` under the
namespace; Arm/Disarm calls the std_srvs/SetBool services named `arm`; Calibrate the std_srvs/Trigger
services named `calibrate` (policy_node's calibration sweep; the GUI stops its own commands first). Parameters: `robot`,
`model` (for the workspace), `max_rate` (Hz, 30), `check_workspace` (true), `frame_id` (the
robot's tip frame: ctr_base, or rcm), `keepalive_period` (s, 0.2; 0 = off).

    gui_node [--robot NAME|FILE] [--namespace NS] [--max-rate HZ] [--screenshot FILE [--wait S]]
             [--ros-args ...]
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
from collections.abc import Sequence

import numpy as np

GUI_NODE_NAME = "ctr_gui"


def spin_pending(executor, max_callbacks: int = 200) -> int:
    """Run the callbacks that are ready now (never waits); returns how many ran."""
    from rclpy.executors import ShutdownException, TimeoutException

    done = 0
    while done < max_callbacks:
        try:
            handler, _entity, _node = executor.wait_for_ready_callbacks(timeout_sec=0.0)
        except (TimeoutException, ShutdownException):
            break
        handler()
        if handler.exception() is not None:
            raise handler.exception()
        done += 1
    return done


class WorkspaceLoader:
    """Loads `ctr_sim.workspace.Workspace` for the robot in a background thread; `get()` is None until ready."""

    def __init__(self, robot, model: str, enabled: bool = True):
        self._ws = None
        self.error: str | None = None
        self._thread = None
        if enabled:
            self._thread = threading.Thread(target=self._load, args=(robot, model), daemon=True)
            self._thread.start()
        else:
            self.error = "disabled"

    def _load(self, robot, model: str) -> None:
        try:
            from ctr_sim.workspace import Workspace

            self._ws = Workspace.for_robot(robot, model=model)
        except Exception as exc:  # no workspace model: targets go out unchecked (and the panel says so)
            self.error = f"{type(exc).__name__}: {exc}"

    def get(self):
        return self._ws


def _make_node_class():
    """GuiNode is defined lazily so that importing this module does not need rclpy."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped, PoseStamped
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_srvs.srv import SetBool, Trigger
    from visualization_msgs.msg import Marker

    from ctr_description.joints import JointInputError, q_from_named
    from ctr_description.node_params import declare, model_parameter, robot_parameter
    from ctr_description.ros_common import ERROR, OK, WARN, diagnostic_array, joint_state, status

    levels = {"info": OK, "warn": WARN, "error": ERROR}

    class GuiNode(Node):
        """ROS side of the GUI: the `Backend` of `widgets.MainWindow`."""

        def __init__(self, robot: str | None = None, max_rate: float | None = None, **kwargs):
            overrides = list(kwargs.pop("parameter_overrides", []))
            from rclpy.parameter import Parameter

            if robot is not None:
                overrides.append(Parameter("robot", value=robot))
            if max_rate is not None:
                overrides.append(Parameter("max_rate", value=float(max_rate)))
            super().__init__(GUI_NODE_NAME, parameter_overrides=overrides, **kwargs)
            from ctr_sim.kinematics import MODELS

            self.robot = robot_parameter(self)
            self.model_name = model_parameter(self, MODELS)
            self.max_rate = declare(self, "max_rate", 30.0, positive=True, maximum=1000.0,
                                    description="joint_commands/target rate limit (Hz)")
            self.check_workspace = declare(self, "check_workspace", True,
                                           description="check Cartesian targets against the reachable workspace")
            self.frame_id = declare(self, "frame_id", self.robot.tip_parent_frame,
                                    description="frame of published targets (ctr_base; rcm for a robot on a base)")
            self.stability_guard = declare(
                self, "stability_guard", True,
                description="stop a move before the tubes would snap, checked on the Cosserat model")
            self.stability_margin = declare(self, "stability_margin", 0.1, minimum=0.0, maximum=100.0,
                                            description="least Cosserat stability measure of a command")
            self.keepalive = declare(self, "keepalive_period", 0.2, minimum=0.0, maximum=10.0,
                                     description="repeat the last joint command this often until reached (s; 0: off)")
            self.window = None  # set by GuiApp
            self.bad_states = 0
            self.last_problem = ("info", "")
            self.cmd_pub = self.create_publisher(JointState, "joint_commands", 10)
            self.target_pub = self.create_publisher(PointStamped, "target", 10)
            self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
            self.create_subscription(JointState, "joint_states", self._on_joint_state, 10)
            self.create_subscription(PoseStamped, "tip_pose", self._on_tip, 10)
            self.create_subscription(Marker, "backbone", self._on_backbone, 10)
            self.create_subscription(PointStamped, "target", self._on_target, 10)
            self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
            self._svc_clients: dict[tuple[str, str], object] = {}
            self.create_timer(2.0, self._discover)
            self.create_timer(1.0, self._publish_diagnostics)

        # --- Backend ------------------------------------------------------------------------
        def publish_command(self, q: np.ndarray) -> None:
            self.cmd_pub.publish(joint_state(self.robot, self.get_clock().now().to_msg(), q))

        def publish_target(self, p: np.ndarray) -> None:
            msg = PointStamped()
            msg.header.stamp = self.get_clock().now().to_msg()
            msg.header.frame_id = self.frame_id
            msg.point.x, msg.point.y, msg.point.z = (float(v) for v in p)
            self.target_pub.publish(msg)

        def _find_services(self, basename: str, srv_type: str) -> list[str]:
            from .core import pick_services

            return pick_services(self.get_service_names_and_types(), basename, srv_type, self.get_namespace())

        def arm_services(self) -> list[str]:
            return self._find_services("arm", "std_srvs/srv/SetBool")

        def _client(self, srv, name: str):
            key = (srv.__name__, name)
            if key not in self._svc_clients:
                self._svc_clients[key] = self.create_client(srv, name)
            return self._svc_clients[key]

        def call_stop(self) -> list[str]:
            names = self._find_services("stop", "std_srvs/srv/Trigger")
            for name in names:
                fut = self._client(Trigger, name).call_async(Trigger.Request())
                fut.add_done_callback(lambda f, n=name: self._service_done(n, f))
            self.get_logger().warning(f"STOP pressed: calling {names or 'no stop services (none found)'}")
            return names

        def calibrate_services(self) -> list[str]:
            return self._find_services("calibrate", "std_srvs/srv/Trigger")

        def call_calibrate(self) -> list[str]:
            names = self.calibrate_services()
            for name in names:
                fut = self._client(Trigger, name).call_async(Trigger.Request())
                fut.add_done_callback(lambda f, n=name: self._service_done(n, f))
            return names

        def call_arm(self, on: bool) -> list[str]:
            names = self.arm_services()
            for name in names:
                fut = self._client(SetBool, name).call_async(SetBool.Request(data=bool(on)))
                fut.add_done_callback(lambda f, n=name: self._service_done(n, f))
            return names

        def report(self, level: str, text: str) -> None:
            """GUI-side problems (rejected entries, interlocks) go to the log and /diagnostics."""
            self.last_problem = (level, text)
            if level == "error":
                self.get_logger().error(text)
            elif level == "warn":
                self.get_logger().warning(text)
            if level in ("warn", "error"):
                self._publish_diagnostics()

        def _service_done(self, name: str, fut) -> None:
            try:
                res = fut.result()
                text, level = f"{name}: {'ok' if res.success else 'FAILED'} {res.message}", (
                    "info" if res.success else "error")
            except Exception as exc:
                text, level = f"{name}: call failed: {exc}", "error"
            if self.window is not None:
                self.window.message(text, level)

        # --- measured data ----------------------------------------------------------------
        def _on_joint_state(self, msg: JointState) -> None:
            try:
                q = q_from_named(self.robot, msg.name, msg.position)
            except JointInputError as exc:
                self.bad_states += 1
                if self.bad_states in (1, 10, 100) or self.bad_states % 1000 == 0:
                    self.get_logger().warning(f"joint_states ignored ({self.bad_states} so far): {exc}")
                return
            if self.window is not None:
                self.window.on_joint_state(q)

        def _on_tip(self, msg: PoseStamped) -> None:
            p = msg.pose.position
            v = np.array([p.x, p.y, p.z])
            if self.window is not None and np.all(np.isfinite(v)):
                self.window.on_tip(v)

        def _on_target(self, msg: PointStamped) -> None:
            v = np.array([msg.point.x, msg.point.y, msg.point.z])
            if self.window is not None and np.all(np.isfinite(v)):
                self.window.on_target_msg(v)

        def _on_backbone(self, msg: Marker) -> None:
            pts = np.array([[p.x, p.y, p.z] for p in msg.points]).reshape(-1, 3)
            if self.window is not None and np.all(np.isfinite(pts)):
                self.window.on_backbone(pts)

        def _on_diag(self, msg: DiagnosticArray) -> None:
            own = f"{self.get_name()}:"
            st = [(s.name, s.level[0] if isinstance(s.level, bytes) else int(s.level), s.message)
                  for s in msg.status if not s.name.startswith(own)]
            if st and self.window is not None:
                self.window.on_diagnostics(st)

        def _discover(self) -> None:
            if self.window is not None:
                self.window.set_arm_available(self.arm_services())
                self.window.set_calibrate_available(self.calibrate_services())

        def _publish_diagnostics(self) -> None:
            level, text = self.last_problem
            st = status(f"{self.get_name()}: slider GUI", levels.get(level, OK), text or "running",
                        hardware_id=self.robot.name, published=getattr(self.window, "n_published", 0),
                        bad_joint_states=self.bad_states)
            self.diag_pub.publish(diagnostic_array(self.get_clock().now().to_msg(), [st]))

    return GuiNode


_GUI_NODE_CLASS = None


def gui_node_class():
    """The rclpy GuiNode class (built on first use)."""
    global _GUI_NODE_CLASS
    if _GUI_NODE_CLASS is None:
        _GUI_NODE_CLASS = _make_node_class()
    return _GUI_NODE_CLASS


class GuiApp:
    """Node + executor + window, with a Qt timer spinning rclpy on the GUI thread."""

    def __init__(self, robot: str | None = None, namespace: str | None = None, context=None,
                 max_rate: float | None = None, check_workspace: bool | None = None, spin_period_ms: int = 5,
                 parameter_overrides: Sequence = ()):
        from PySide6.QtCore import QTimer
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter

        from ctr_description import constraints
        from ctr_sim.kinematics import make_model

        from .widgets import MainWindow

        kwargs = {"context": context}
        if namespace:
            kwargs["namespace"] = namespace
        overrides = list(parameter_overrides)
        if check_workspace is not None:
            overrides.append(Parameter("check_workspace", value=bool(check_workspace)))
        self.node = gui_node_class()(robot=robot, max_rate=max_rate, parameter_overrides=overrides, **kwargs)
        robot_obj = self.node.robot
        model_name = self.node.model_name
        self.workspace = WorkspaceLoader(robot_obj, model_name, self.node.check_workspace)
        model = make_model(model_name, robot_obj)
        # grey cloud of reachable tip positions behind the live view (display only)
        cloud = model.tip_position(constraints.sample(robot_obj, 3000, np.random.default_rng(0)))
        from ctr_sim.stability_guard import StabilityGuard

        guard = StabilityGuard(robot_obj, float(self.node.stability_margin), enabled=bool(self.node.stability_guard))
        self.window = MainWindow(robot_obj, self.node, self.node.max_rate, self.workspace.get, cloud,
                                 keepalive_s=self.node.keepalive, guard=guard)
        self.window.cart.set_point_mm(model.tip_position(self.window.state.q) * 1e3)  # start at the home tip
        self.node.window = self.window
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.timer = QTimer()
        self.timer.timeout.connect(self.spin)
        self.timer.start(spin_period_ms)

    def spin(self) -> None:
        try:
            spin_pending(self.executor)
        except Exception as exc:  # keep the GUI alive; say what broke
            self.window.message(f"ROS callback failed: {type(exc).__name__}: {exc}", "error")

    def close(self) -> None:
        self.timer.stop()
        self.window.tick_timer.stop()
        self.window.view_timer.stop()
        self.window.close()
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        self.executor.shutdown()


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    """Our options (argparse; errors exit 2); the --ros-args blocks are left to rclpy."""
    from rclpy.utilities import remove_ros_args

    p = argparse.ArgumentParser(prog="gui_node", description="Qt slider / Cartesian-target GUI for a CTR.",
                                allow_abbrev=False)
    p.add_argument("--robot", help="built-in robot name or robot YAML path (parameter 'robot')")
    p.add_argument("--namespace", help="ROS namespace of the robot (topics and services are relative)")
    p.add_argument("--max-rate", type=float, help="joint_commands/target rate limit in Hz (default 30)")
    p.add_argument("--screenshot", metavar="FILE", help="render offscreen, save the window as PNG, exit")
    p.add_argument("--wait", type=float, default=1.5, help="seconds to collect ROS data before --screenshot")
    return p.parse_args(remove_ros_args(["gui_node", *argv])[1:])


def main(argv: Sequence[str] | None = None) -> None:
    argv = list(sys.argv if argv is None else argv)
    opts = parse_args(argv[1:])
    from ctr_description.node_params import NodeConfigError
    from ctr_description.node_runtime import config_exit, require_loopback, use_loopback

    if opts.screenshot:
        os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
        use_loopback()  # a screenshot run is a local one
    try:
        require_loopback()
    except NodeConfigError as exc:
        config_exit(exc)
    import signal

    import rclpy
    from PySide6.QtCore import QTimer
    from PySide6.QtWidgets import QApplication
    from rclpy.exceptions import ParameterException

    try:
        rclpy.init(args=argv)  # rclpy picks out the --ros-args blocks itself
    except Exception as exc:  # unparsable --ros-args
        config_exit(f"cannot start: {exc}")
    app = QApplication.instance() or QApplication([argv[0]])
    try:
        gui = GuiApp(robot=opts.robot, namespace=opts.namespace, max_rate=opts.max_rate)
    except (NodeConfigError, ParameterException) as exc:
        rclpy.try_shutdown()
        config_exit(exc)
    gui.window.show()
    signal.signal(signal.SIGINT, lambda *_: app.quit())
    status = {"rc": 0}
    if opts.screenshot:
        def shoot() -> None:
            gui.window.view.draw()
            app.processEvents()
            ok = gui.window.grab().save(opts.screenshot, "PNG")
            print(f"screenshot {'saved to' if ok else 'FAILED:'} {opts.screenshot}", flush=True)
            status["rc"] = 0 if ok else 1
            app.quit()

        QTimer.singleShot(int(max(opts.wait, 0.0) * 1000), shoot)
    try:
        app.exec()
    finally:
        gui.close()
        rclpy.try_shutdown()
    if status["rc"]:
        raise SystemExit(status["rc"])


if __name__ == "__main__":
    main()
