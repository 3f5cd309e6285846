"""``bridge_node``: ROS 2 shell around `BridgeCore` and two `BoardClient` s (translation, rotation).

Topics: subscribes ``joint_commands`` (sensor_msgs/JointState, absolute SI positions matched by
name); publishes ``joint_states`` (measured machine positions converted to joints, only while
homed, healthy and both boards' reports are fresh) and ``/diagnostics``.
Services (std_srvs): ``home`` (Trigger), ``arm`` (SetBool), ``stop`` (Trigger).

Stop sequence (``stop``, the watchdog, an alarm on the other board, a lost port):
 1. drop unsent targets and send ``!`` (feed hold) to both boards at once;
 2. wait until each reports ``Hold:0`` (decelerated to rest) or ``Idle``;
 3. send 0x18 (soft reset) to flush the planner; GRBL keeps its position after a reset at rest;
 4. if a board still ended in ``Alarm`` with its position intact (ALARM:2), send ``$X``;
    after ALARM:1/3/6-9 the position is lost and the node requires ``home``.
``stop`` also disarms; the watchdog does not (the next command moves again).
"""

from __future__ import annotations

import os
import threading
import time

import numpy as np

from .board_client import BoardClient
from .bridge import BridgeCore, CommandRejected
from .grbl_protocol import SOFT_RESET, Alarm, RigMapping

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR


class DryRunBoard:
    """Stands in for a board in dry-run mode: logs the G-code it would send, moves instantly."""

    def __init__(self, name: str, log) -> None:
        self.name = name
        self.port = "(dry run)"
        self.log = log
        self.connected = True
        self.status = None
        self.status_time = time.monotonic()
        self.alarm = None
        self.last_error = None
        self.lines_sent = 0
        self.motion_pending = False

    def start(self):
        return self

    def shutdown(self) -> None:
        pass

    def submit_motion(self, line: str) -> None:
        self.lines_sent += 1
        self.log(f"[dry run] {self.name}: {line}")

    def clear_motion(self) -> None:
        pass

    def feed_hold(self) -> bool:
        self.log(f"[dry run] {self.name}: ! (feed hold)")
        return True

    def realtime(self, byte: bytes) -> bool:
        return True


class BridgeNode(Node):
    """The hardware bridge node (see module docstring)."""

    def __init__(self, **kwargs) -> None:
        super().__init__("ctr_hw_bridge", **kwargs)
        p = self.declare_parameter
        from ctr_description.loader import load_robot

        robot_name = p("robot", "rig_3tube").value
        self.translation_port = p("translation_port", "/dev/ttyACM0").value
        self.rotation_port = p("rotation_port", "/dev/ttyACM1").value
        baud = int(p("baud_rate", 115200).value)
        self.status_rate = float(p("status_rate", 10.0).value)
        self.watchdog_timeout = float(p("watchdog_timeout", 0.5).value)
        self.dry_run = bool(p("dry_run", False).value)
        banner_timeout = float(p("banner_timeout", 2.5).value)
        self.homing_timeout = float(p("homing_timeout", 120.0).value)
        reconnect = float(p("reconnect_period", 1.0).value)
        self.hold_timeout = float(p("hold_timeout", 5.0).value)

        self.robot = load_robot(robot_name)
        self.core = BridgeCore(self.robot)
        self.mapping: RigMapping = self.core.mapping
        self.shutting_down = False
        self._lock = threading.RLock()
        self._seq_lock = threading.Lock()
        self.last_command_time = 0.0
        self.watchdog_trips = 0
        self.reason: str | None = None  # why the node is unhealthy / last interlock event
        self._prev: dict[str, tuple[float, tuple]] = {}
        self._dry_q: np.ndarray | None = None
        self.boards: dict[str, BoardClient | DryRunBoard] = {}
        ports = {"translation": self.translation_port, "rotation": self.rotation_port}
        for b in self.mapping.boards:
            if self.dry_run:
                self.boards[b] = DryRunBoard(b, self.get_logger().info)
            else:
                self.boards[b] = BoardClient(b, ports[b], baud, self.status_rate, banner_timeout, reconnect,
                                             on_event=self._on_board_event)

        self.js_pub = self.create_publisher(JointState, "joint_states", 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.sub = self.create_subscription(JointState, "joint_commands", self._on_command, 50,
                                            callback_group=MutuallyExclusiveCallbackGroup())
        services = ReentrantCallbackGroup()
        self.create_service(Trigger, "home", self._srv_home, callback_group=services)
        self.create_service(SetBool, "arm", self._srv_arm, callback_group=services)
        self.create_service(Trigger, "stop", self._srv_stop, callback_group=services)
        timers = MutuallyExclusiveCallbackGroup()
        self.create_timer(1.0 / max(self.status_rate, 1.0), self._publish_states, callback_group=timers)
        self.create_timer(0.05, self._watchdog, callback_group=MutuallyExclusiveCallbackGroup())
        self.create_timer(1.0, self.publish_diagnostics, callback_group=timers)
        for board in self.boards.values():
            board.start()
        self.get_logger().info(
            f"bridge for '{self.robot.name}': boards {ports if not self.dry_run else '(dry run)'}; "
            f"watchdog {self.watchdog_timeout:.2f} s; not homed, not armed")

    # ----------------------------------------------------------------- measurements
    def measured(self, max_age: float | None = None) -> np.ndarray | None:
        """Joint vector from the boards' latest MPos, or None if any report is missing/stale."""
        if self.dry_run:
            return self._dry_q if self._dry_q is not None else self.robot.home_configuration
        max_age = max_age if max_age is not None else max(3.0 / max(self.status_rate, 1e-3), 0.3)
        now = time.monotonic()
        mpos = {}
        for name, b in self.boards.items():
            st = b.status
            if not b.connected or st is None or st.machine_position() is None or now - b.status_time > max_age:
                return None
            mpos[name] = st.machine_position()
        return np.array(self.mapping.to_joints(mpos))

    def _publish_states(self) -> None:
        if not (self.core.homed and self.core.healthy):
            return  # positions are meaningless before homing and stale after an alarm or lost port
        q = self.measured()
        if q is None:
            return
        now = time.monotonic()
        msg = JointState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.name = list(self.core.joint_names)
        msg.position = [float(v) for v in q]
        prev = self._prev.get("q")
        if prev is not None and now > prev[0]:
            msg.velocity = [float(v) for v in (q - np.array(prev[1])) / (now - prev[0])]
        self._prev["q"] = (now, tuple(q))
        self.js_pub.publish(msg)

    # ----------------------------------------------------------------- commands
    def _on_command(self, msg: JointState) -> None:
        self.last_command_time = time.monotonic()
        with self._lock:
            try:
                move = self.core.command(msg.name, msg.position, self.measured())
            except CommandRejected as exc:
                self.get_logger().warning(f"joint command rejected: {exc}", throttle_duration_sec=1.0)
                return
            for board, line in move.lines.items():
                self.boards[board].submit_motion(line)
            if self.dry_run:
                self._dry_q = move.q

    def _any_moving(self) -> bool:
        for b in self.boards.values():
            st = b.status
            if b.motion_pending or (st is not None and st.state in ("Run", "Jog")):
                return True
        return False

    def _watchdog(self) -> None:
        if self.watchdog_timeout <= 0 or self.dry_run or not self.core.armed or self.core.busy:
            return
        idle = time.monotonic() - self.last_command_time
        if idle > self.watchdog_timeout and self._any_moving():
            self.watchdog_trips += 1
            self.reason = f"watchdog: no joint command for {idle:.2f} s while moving; motion held"
            self.get_logger().warning(self.reason)
            threading.Thread(target=self.hold_and_flush, args=("watchdog",), daemon=True).start()

    # ----------------------------------------------------------------- sequences
    def hold_and_flush(self, why: str, boards: list[str] | None = None) -> list[str]:
        """The stop sequence (module docstring) on ``boards`` (default all); returns problems."""
        problems: list[str] = []
        names = boards or list(self.boards)
        with self._seq_lock:
            self.core.busy = why
            try:
                for n in names:
                    self.boards[n].feed_hold()
                if self.dry_run:
                    return problems
                for n in names:
                    b = self.boards[n]
                    if not b.connected:
                        continue
                    ok = b.wait_status(lambda s: s.state in ("Idle", "Alarm", "Sleep")
                                       or (s.state == "Hold" and s.substate == 0), self.hold_timeout)
                    if not ok:
                        problems.append(f"{n}: did not come to rest within {self.hold_timeout:.1f} s")
                for n in names:
                    b = self.boards[n]
                    if not b.connected:
                        continue
                    t0 = time.monotonic()
                    b.realtime(SOFT_RESET)
                    if not b.wait_banner(t0, 3.0):
                        problems.append(f"{n}: no banner after soft reset")
                        continue
                    b.wait_status(lambda s: True, 1.0)
                    st = b.status
                    if st is not None and st.state == "Alarm":
                        if self.core.homed and (b.alarm is None or not b.alarm.position_lost):
                            res = b.command("$X", 2.0)
                            if not res.ok:
                                problems.append(f"{n}: unlock failed: {res.describe()}")
                        else:
                            self.core.homed = False
                self.core.forget_target()
            finally:
                self.core.busy = None
        if problems:
            self.get_logger().error(f"{why}: " + "; ".join(problems))
        return problems

    def _srv_stop(self, request, response):
        self.core.armed = False
        problems = self.hold_and_flush("stop")
        response.success = not problems
        response.message = ("stopped: feed hold, reset, unlocked; disarmed" if not problems
                            else "stop: " + "; ".join(problems))
        self.publish_diagnostics()
        return response

    def _srv_arm(self, request, response):
        if not request.data:
            was_moving = self._any_moving()
            self.core.armed = False
            if was_moving:
                self.hold_and_flush("disarm")
            response.success = True
            response.message = "disarmed"
            return response
        why = None
        if not self.core.homed:
            why = "not homed: call 'home' first"
        elif not self.core.healthy:
            why = f"unhealthy: {self.reason}"
        elif any(not b.connected for b in self.boards.values()):
            why = "a board is not connected"
        q = self.measured()
        if why is None and q is None:
            why = "no fresh status report from both boards"
        if why is None:
            self.core.forget_target()
            self.last_command_time = time.monotonic()
            self.core.armed = True
        response.success = why is None
        response.message = "armed" if why is None else f"refused to arm: {why}"
        self.publish_diagnostics()
        return response

    def _srv_home(self, request, response):
        if self.core.busy:
            response.success = False
            response.message = f"busy: {self.core.busy}"
            return response
        self.core.armed = False
        problems: list[str] = []
        if self.dry_run:
            self.core.homed = True
            self.core.healthy = True
            self._dry_q = self.robot.home_configuration
            response.success, response.message = True, "homed (dry run)"
            return response
        with self._seq_lock:
            self.core.busy = "homing"
            try:
                for n, b in self.boards.items():
                    if not b.connected:
                        problems.append(f"{n} board not connected ({b.port})")
                if not problems:
                    for b in self.boards.values():
                        b.clear_motion()
                        if b.alarm is not None or (b.status is not None and b.status.state == "Alarm"):
                            t0 = time.monotonic()
                            b.realtime(SOFT_RESET)  # leave a critical alarm ('Reset to continue')
                            b.wait_banner(t0, 3.0)
                        b.alarm = None
                    results = {}

                    def run(name, board):
                        results[name] = board.command("$H", self.homing_timeout)

                    threads = [threading.Thread(target=run, args=(n, b)) for n, b in self.boards.items()]
                    for t in threads:
                        t.start()
                    for t in threads:
                        t.join()
                    for n, res in results.items():
                        if not res.ok:
                            problems.append(f"{n} board: {res.describe()}")
                        elif self.boards[n].alarm is not None:
                            problems.append(f"{n} board: ALARM:{self.boards[n].alarm.code}")
                if not problems:
                    for b in self.boards.values():
                        b.wait_status(lambda s: s.state == "Idle", 2.0)
                    self.core.homed = True
                    self.core.healthy = True
                    self.core.forget_target()
                    self.reason = None
                else:
                    self.core.homed = False
            finally:
                self.core.busy = None
        response.success = not problems
        q = self.measured()
        response.message = (f"homed; q = {np.round(q, 5).tolist() if q is not None else '?'}; disarmed"
                            if not problems else "homing failed: " + "; ".join(problems))
        (self.get_logger().info if not problems else self.get_logger().error)(response.message)
        self.publish_diagnostics()
        return response

    # ----------------------------------------------------------------- board events
    def _on_board_event(self, board: str, kind: str, payload) -> None:
        if kind == "alarm":
            a: Alarm = payload
            self._fault(f"ALARM:{a.code} on the {board} board: {a.meaning}", board, position_lost=a.position_lost)
        elif kind == "disconnected":
            self._fault(f"{board} board port lost ({payload})", board, position_lost=True)
        elif kind == "connected":
            self.get_logger().info(f"{board} board connected: {payload}")
            if self.core.homed:
                # a (re)opened Uno has reset: its position is gone
                self._fault(f"{board} board reconnected after a reset; home again", board, position_lost=True)
        elif kind == "error":
            code, meaning, line = payload
            self.get_logger().error(f"{board} board: error:{code} ({meaning}) for '{line}'")
        elif kind == "unknown":
            self.get_logger().warning(f"{board} board: malformed reply {payload!r}", throttle_duration_sec=1.0)
        elif kind == "connect_failed":
            self.get_logger().warning(f"{board} board: {payload}", throttle_duration_sec=5.0)

    def _fault(self, reason: str, board: str, position_lost: bool) -> None:
        if self.shutting_down:
            return
        if self.core.busy == "homing" and "ALARM" not in reason:
            return
        was_armed = self.core.armed
        self.core.armed = False
        self.core.healthy = False
        if position_lost:
            self.core.homed = False
        self.reason = reason
        self.get_logger().error(f"{reason}; motion stopped, disarmed, joint_states suspended")

        def stop_others() -> None:
            others = [n for n in self.boards if n != board and self.boards[n].connected]
            if others and (was_armed or self._any_moving()):
                self.hold_and_flush(f"fault on {board}", others)
            b = self.boards[board]
            if b.connected and isinstance(b, BoardClient) and b.alarm is not None and b.alarm.code in (1, 2):
                t0 = time.monotonic()
                b.realtime(SOFT_RESET)  # out of 'Reset to continue' into the alarm lock
                b.wait_banner(t0, 3.0)
            self.publish_diagnostics()

        threading.Thread(target=stop_others, daemon=True).start()

    # ----------------------------------------------------------------- diagnostics
    def publish_diagnostics(self) -> None:
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        for n, b in self.boards.items():
            st = DiagnosticStatus()
            st.name = f"ctr_hw_bridge: {n} board"
            st.hardware_id = str(b.port)
            state = b.status.state if b.status is not None else "unknown"
            if b.status is not None and b.status.substate is not None:
                state += f":{b.status.substate}"
            kv = {"port": str(b.port), "connected": str(b.connected), "state": state,
                  "lines_sent": str(b.lines_sent)}
            if b.status is not None and b.status.mpos is not None:
                kv["mpos"] = ",".join(f"{v:.3f}" for v in b.status.mpos)
            if b.alarm is not None:
                kv["alarm"] = f"ALARM:{b.alarm.code}"
                kv["alarm_meaning"] = b.alarm.meaning
            if b.last_error is not None:
                code, meaning, line = b.last_error
                kv["last_error"] = f"error:{code}"
                kv["last_error_meaning"] = meaning
                kv["last_error_line"] = line
            if not b.connected:
                st.level, st.message = ERROR, f"not connected: {getattr(b, 'connect_error', None) or 'lost'}"
            elif b.alarm is not None or state.startswith("Alarm"):
                st.level = ERROR
                st.message = (f"ALARM:{b.alarm.code}: {b.alarm.meaning}" if b.alarm is not None
                              else "alarm lock: home required")
            else:
                st.level, st.message = OK, state
            st.values = [KeyValue(key=k, value=v) for k, v in kv.items()]
            arr.status.append(st)
        st = DiagnosticStatus()
        st.name = "ctr_hw_bridge: interlocks"
        st.hardware_id = self.robot.name
        c = self.core
        if not c.healthy:
            st.level, st.message = ERROR, f"unhealthy: {self.reason}"
        elif not c.homed:
            st.level, st.message = WARN, "not homed"
        elif not c.armed:
            st.level, st.message = OK, "homed, disarmed"
        else:
            st.level, st.message = OK, "armed"
        kv = {"homed": str(c.homed), "armed": str(c.armed), "healthy": str(c.healthy),
              "dry_run": str(self.dry_run), "watchdog_trips": str(self.watchdog_trips),
              "rejected_commands": str(c.rejected), "last_rejection": c.last_rejection or "",
              "reason": self.reason or ""}
        if c.last_rejection and st.level == OK:
            st.level = WARN
            st.message += f"; last command rejected: {c.last_rejection}"
        st.values = [KeyValue(key=k, value=v) for k, v in kv.items()]
        arr.status.append(st)
        try:
            self.diag_pub.publish(arr)
        except Exception:
            if not self.shutting_down:
                raise

    def destroy_node(self) -> None:
        self.shutting_down = True
        for b in self.boards.values():
            b.shutdown()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run ctr_hw_bridge bridge_node``."""
    from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor

    rclpy.init(args=args)
    node = BridgeNode()
    executor = MultiThreadedExecutor(num_threads=4)
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for b in node.boards.values():
            if b.connected:
                b.feed_hold()
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    main()
