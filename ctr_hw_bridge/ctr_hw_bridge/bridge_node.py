"""``bridge_node``: ROS 2 shell around `BridgeCore` and two `BoardClient` s (translation, rotation).

Topics: subscribes ``joint_commands`` (sensor_msgs/JointState, absolute SI positions matched by
name); publishes ``joint_states`` (measured machine positions converted to joints, only while
the position is known, healthy and both boards' reports are fresh) and ``/diagnostics``.
Services (std_srvs): ``home`` (Trigger), ``arm`` (SetBool), ``stop`` (Trigger).

Every decision about what may happen is taken by `safety_states.SafetyStates` (see its table);
this node only carries out the actions it returns, under one lock that also covers accepting a
joint command, so nothing can slip between a ``stop`` and the boards. The hold-and-flush
sequence (``stop``, the watchdog, ``arm false`` while moving, a fault on the other board):
 1. drop the targets and send ``!`` (feed hold) to the boards at once;
 2. wait until each reports ``Hold:0`` (decelerated to rest) or ``Idle``;
 3. send 0x18 (soft reset) to flush the planner; GRBL keeps its position after a reset at rest;
 4. a board that comes back in ``Alarm`` has lost its position: the node requires ``home``.
The bridge never unlocks a board with ``$X``: every alarm or reset is recovered by ``$H``.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from ctr_description.node_params import ParameterError, declare, robot_parameter

from .block_shaping import BlockShaper
from .board_client import BoardClient
from .bridge import BridgeCore, CommandRejected
from .grbl_protocol import Alarm, RigMapping
from .homing import homing_safe_pose, homing_violation, parse_cycles, safe_from_everywhere
from .safety_states import Act, Decision, Mode

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
REST = ("Idle", "Alarm", "Sleep")
PULL_OFF_MM = 1.0  # $27 as ctr-grbl settings configures it (machine units: mm / deg)


class DryRunBoard:
    """Stands in for a board in dry-run mode: logs what it would send, moves instantly."""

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
        self.config_note = None

    def start(self):
        return self

    def shutdown(self) -> None:
        pass

    def submit_target(self, target) -> None:
        self.lines_sent += 1
        self.log(f"[dry run] {self.name}: move to {target.axes} F{target.feed:.3f}")

    def clear_motion(self) -> None:
        pass

    def forget_position(self) -> None:
        pass

    def planned_position(self):
        return None

    def halt(self) -> bool:
        self.log(f"[dry run] {self.name}: ! (feed hold)")
        return True

    def soft_reset(self) -> bool:
        return True


class BridgeNode(Node):
    """The hardware bridge node (see module docstring)."""

    def __init__(self, **kwargs) -> None:
        super().__init__("ctr_hw_bridge", **kwargs)

        def par(name, default, description, **rule):
            return declare(self, name, default, description=description, **rule)

        self.robot = robot_parameter(self)
        try:
            self.core = BridgeCore(self.robot)
        except ValueError as exc:  # a robot the rig cannot drive (no calibration, joints without an axis)
            raise ParameterError("robot", self.robot.name, str(exc)) from None
        self.translation_port = par("translation_port", "/dev/ttyACM0", "translation board: device or pyserial URL")
        self.rotation_port = par("rotation_port", "/dev/ttyACM1", "rotation board: device or pyserial URL")
        baud = par("baud_rate", 115200, "serial baud rate", positive=True)
        self.status_rate = par("status_rate", 10.0, "status polls per second at rest (Hz)", minimum=0.5,
                               maximum=200.0)
        self.watchdog_timeout = par("watchdog_timeout", 0.5, "hold a moving rig after this long without a "
                                    "command (s); 0 = off", minimum=0.0, maximum=60.0)
        self.dry_run = par("dry_run", False, "log the moves, open no port")
        banner_timeout = par("banner_timeout", 2.5, "wait for the GRBL banner on open (s)", minimum=0.05,
                             maximum=60.0)
        self.homing_timeout = par("homing_timeout", 150.0, "per-board $H timeout (s); worst case 31 s",
                                  minimum=1.0, maximum=3600.0)
        reconnect = par("reconnect_period", 1.0, "reopen a lost port every (s)", minimum=0.05, maximum=60.0)
        self.hold_timeout = par("hold_timeout", 5.0, "wait for rest after a feed hold (s)", minimum=0.1,
                                maximum=120.0)
        horizon = par("lookahead", 0.25, "most motion queued on a board (s)", minimum=0.04, maximum=2.0)
        window = par("stream_window", 0.1, "longest a target is held back to merge sharply turning blocks (s); "
                     "0 = every command goes out as it comes", minimum=0.0, maximum=1.0)
        max_turn = par("stream_max_turn", 0.1, "largest turn of the queued path sent at once (rad)",
                       minimum=0.0, maximum=math.pi)
        self.max_command_age = par("max_command_age", 0.5, "refuse joint commands older than this (s)",
                                   positive=True, maximum=60.0)
        cycles_text = par("homing_cycles", "Z,XY", "the firmware's homing cycles in order (config.h)")
        self.allow_unverified_homing = par(
            "allow_unverified_homing", False, "home although the pose cannot be checked against the cycles",
            on_change=lambda v: setattr(self, "allow_unverified_homing", v))
        try:
            self.homing_cycles = parse_cycles(cycles_text)
        except ValueError as exc:
            raise ParameterError("homing_cycles", cycles_text, str(exc)) from None
        if self.watchdog_timeout == 0.0:
            self.get_logger().warning("watchdog_timeout:=0: the watchdog is OFF; motion continues without commands")

        self.mapping: RigMapping = self.core.mapping
        self.safety = self.core.safety
        self._cycles_safe = safe_from_everywhere(self.mapping, self.homing_cycles, PULL_OFF_MM)
        self.shutting_down = False
        self._lock = threading.RLock()  # every safety transition + accepting a command
        self.last_command_time = 0.0
        self._hold_wall_time = 0.0  # commands issued before the last hold are never executed
        self.watchdog_trips = 0
        self._last_known_q: np.ndarray | None = None  # last measured pose while homed
        self._last_heading: np.ndarray | None = None  # the last target accepted (the pose is in between)
        self._prev: tuple[float, np.ndarray] | None = None
        self._dry_q: np.ndarray | None = None
        self.boards: dict[str, BoardClient | DryRunBoard] = {}
        ports = {"translation": self.translation_port, "rotation": self.rotation_port}
        for b in self.mapping.boards:
            if self.dry_run:
                self.boards[b] = DryRunBoard(b, self.get_logger().info)
            else:
                self.boards[b] = BoardClient(b, ports[b], baud, self.status_rate, banner_timeout, reconnect,
                                             on_event=self._on_board_event, horizon=horizon,
                                             line_check=self._make_line_check(b),
                                             shaper=BlockShaper(window, max_turn))

        self.js_pub = self.create_publisher(JointState, "joint_states", 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        # depth 1: only the newest set-point matters; a bridge that falls behind a 100 Hz stream (a loaded
        # machine) would otherwise work through a queue of commands that each age past max_command_age
        self.sub = self.create_subscription(JointState, "joint_commands", self._on_command, 1,
                                            callback_group=MutuallyExclusiveCallbackGroup())
        # services on a node of their own, spun by a multi-threaded executor (`BridgeSpinner`)
        self.service_node = Node("ctr_hw_bridge_services", namespace=self.get_namespace(), context=self.context)
        services = ReentrantCallbackGroup()
        self.service_node.create_service(Trigger, "home", self._srv_home, callback_group=services)
        self.service_node.create_service(SetBool, "arm", self._srv_arm, callback_group=services)
        self.service_node.create_service(Trigger, "stop", self._srv_stop, callback_group=services)
        timers = MutuallyExclusiveCallbackGroup()
        self.create_timer(1.0 / self.status_rate, self._publish_states, callback_group=timers)
        self.create_timer(0.05, self._watchdog, callback_group=MutuallyExclusiveCallbackGroup())
        self.create_timer(1.0, self.publish_diagnostics, callback_group=timers)
        for board in self.boards.values():
            board.start()
        self.get_logger().info(
            f"bridge for '{self.robot.name}': boards {ports if not self.dry_run else '(dry run)'}; "
            f"watchdog {self.watchdog_timeout:.2f} s; homing cycles {cycles_text} "
            f"({'safe from every pose' if self._cycles_safe else 'not safe from every pose'}); not homed")

    def _make_line_check(self, board: str):
        def check(line: str, target) -> None:
            self.core.check_line(board, line, target.q)
        return check

    # ----------------------------------------------------------------- measurements
    def measured(self, max_age: float | None = None) -> np.ndarray | None:
        """Joint vector from the boards' latest MPos, or None if any report is missing/stale."""
        if self.dry_run:
            return self._dry_q if self._dry_q is not None else self.robot.home_configuration
        max_age = max_age if max_age is not None else max(3.0 / self.status_rate, 0.3)
        now = time.monotonic()
        mpos = {}
        for name, b in self.boards.items():
            st = b.status
            if not b.connected or st is None or st.mpos is None or now - b.status_time > max_age:
                return None
            mpos[name] = st.mpos
        return np.array(self.mapping.to_joints(mpos))

    def _planned_start(self) -> np.ndarray | None:
        """Where the motion already sent ends, per board (else the latest fresh report)."""
        if self.dry_run:
            return self.measured()
        mpos = {}
        for name, b in self.boards.items():
            p = b.planned_position() if b.connected else None
            if p is None:
                return None
            mpos[name] = p
        return np.array(self.mapping.to_joints(mpos))

    def _publish_states(self) -> None:
        if not (self.safety.homed and self.safety.healthy):
            return  # positions are meaningless before homing and stale after a fault
        q = self.measured()
        if q is None:
            return
        self._last_known_q = q
        now = time.monotonic()
        msg = JointState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.name = list(self.core.joint_names)
        msg.position = [float(v) for v in q]
        if self._prev is not None and now > self._prev[0]:
            msg.velocity = [float(v) for v in (q - self._prev[1]) / (now - self._prev[0])]
        self._prev = (now, q)
        self.js_pub.publish(msg)

    # ----------------------------------------------------------------- commands
    def _command_age(self, msg: JointState, info) -> float | None:
        """Seconds since the command was issued (header stamp, else the DDS source time)."""
        st = msg.header.stamp
        if st.sec != 0 or st.nanosec != 0:
            issued = st.sec + st.nanosec * 1e-9
            return self.get_clock().now().nanoseconds * 1e-9 - issued
        src = info.get("source_timestamp") if isinstance(info, dict) else None
        if src:
            return time.time() - src * 1e-9
        return None

    def _stale(self, msg: JointState, info) -> str | None:
        """Why a command is too old (or from the future) to execute, None if it is fresh."""
        age = self._command_age(msg, info)
        if age is None:
            return None
        if age > self.max_command_age:
            return f"command issued {age:.3f} s ago (max_command_age {self.max_command_age} s)"
        if age < -0.25:
            return f"command stamped {-age:.3f} s in the future (clocks out of step?)"
        if time.time() - age < self._hold_wall_time:
            return "command issued before the last hold: waiting for a fresh one"
        return None

    def _on_command(self, msg: JointState, info) -> None:
        try:
            with self._lock:  # aged after waiting here (a hold in progress), not before
                stale = self._stale(msg, info)
                if stale:
                    self.core.rejected += 1
                    self.core.last_rejection = stale
                    raise CommandRejected(stale)
                move = self.core.command(msg.name, msg.position, self._planned_start())
                for board, target in move.targets.items():
                    self.boards[board].submit_target(target)
                self._last_heading = move.q
                self.last_command_time = time.monotonic()
                if self.dry_run:
                    self._dry_q = move.q
        except CommandRejected as exc:
            self.get_logger().warning(f"joint command rejected: {exc}", throttle_duration_sec=1.0)

    def _any_moving(self) -> bool:
        for b in self.boards.values():
            st = b.status
            if b.motion_pending or (st is not None and st.state in ("Run", "Jog")):
                return True
        return False

    # ----------------------------------------------------------------- carrying out decisions
    def _act_now(self, d: Decision, boards: list[str] | None = None) -> None:
        """The immediate actions of a decision (called with the lock held): hold or reset at once."""
        names = boards or list(self.boards)
        for act in d.actions:
            if act in (Act.HALT, Act.HALT_OTHERS):
                for n in names:
                    self.boards[n].halt()
                self._hold_wall_time = time.time()
            elif act is Act.ABORT_HOMING:
                for n in names:
                    self.boards[n].soft_reset()  # GRBL ignores '!' during $H; a reset aborts it
            elif act is Act.START_WATCHDOG:
                self.core.forget_target()
                self.last_command_time = time.monotonic()

    def _hold_and_flush(self, names: list[str]) -> tuple[list[str], str | None]:
        """Steps 2-4 of the sequence (module docstring); returns (problems, why position was lost)."""
        problems: list[str] = []
        lost: list[str] = []
        if self.dry_run:
            return problems, None
        for n in names:
            b = self.boards[n]
            if b.connected and not b.wait_status(
                    lambda s: s.state in REST or (s.state == "Hold" and s.substate == 0), self.hold_timeout):
                problems.append(f"{n}: did not come to rest within {self.hold_timeout:.1f} s")
        for n in names:
            b = self.boards[n]
            if not b.connected:
                continue
            if not b.reset_and_wait():
                problems.append(f"{n}: no banner after soft reset")
                lost.append(n)
                continue
            b.wait_status(lambda s: True, 1.0)
            if b.status is not None and b.status.state == "Alarm":
                lost.append(n)
        with self._lock:
            self.core.forget_target()
        if problems:
            self.get_logger().error("hold and flush: " + "; ".join(problems))
        why = f"{', '.join(lost)} board in alarm after the flush: position lost, home again" if lost else None
        return problems, why

    def _run_hold(self, d: Decision, names: list[str] | None = None) -> list[str]:
        problems, lost = self._hold_and_flush(names or list(self.boards))
        with self._lock:
            self.safety.hold_done(d.state.seq, lost)
        self.publish_diagnostics()
        return problems + ([lost] if lost else [])

    def _wait_not_busy(self, timeout: float) -> None:
        end = time.monotonic() + timeout
        while self.safety.mode is Mode.BUSY and time.monotonic() < end:
            time.sleep(0.01)

    # ----------------------------------------------------------------- watchdog
    def _watchdog(self) -> None:
        if self.watchdog_timeout <= 0 or self.dry_run:
            return
        with self._lock:
            if not self.safety.armed:
                return
            idle = time.monotonic() - self.last_command_time
            if idle <= self.watchdog_timeout:
                return
            d = self.safety.watchdog(self._any_moving())
            if not d.accepted:
                return
            self._act_now(d)
            self.watchdog_trips += 1
        self.get_logger().warning(f"watchdog: no joint command for {idle:.2f} s while moving; motion held")
        threading.Thread(target=self._run_hold, args=(d,), daemon=True).start()

    # ----------------------------------------------------------------- services
    def _srv_stop(self, request, response):
        with self._lock:
            d = self.safety.stop()
            self._act_now(d)
        problems: list[str] = []
        if Act.HOLD_AND_FLUSH in d.actions:
            problems = self._run_hold(d)
        else:
            self._wait_not_busy(self.hold_timeout + 5.0)
        response.success = not problems
        response.message = (f"stopped: {self.safety.state.describe()}" if not problems
                            else "stop: " + "; ".join(problems))
        self.publish_diagnostics()
        return response

    def _srv_arm(self, request, response):
        if not request.data:
            with self._lock:
                d = self.safety.disarm(self._any_moving())
                self._act_now(d)
            if Act.HOLD_AND_FLUSH in d.actions:
                self._run_hold(d)
            response.success = True
            response.message = f"disarmed: {self.safety.state.describe()}"
            return response
        not_ready = None
        if any(not b.connected for b in self.boards.values()):
            not_ready = "a board is not connected"
        elif not self.dry_run:
            for n, b in self.boards.items():  # ask for a fresh report rather than trust the poll
                if not b.wait_status(lambda s: s.mpos is not None, 1.0):
                    not_ready = f"no status report from the {n} board within 1 s"
                    break
        with self._lock:
            if not_ready is None and self.measured(max_age=1.5) is None:
                not_ready = "no fresh status report from both boards"
            d = self.safety.arm(not_ready)
            if d.accepted:
                self._act_now(d)
        response.success = d.accepted
        response.message = "armed" if d.accepted else f"refused to arm: {d.refused}"
        self.publish_diagnostics()
        return response

    def _srv_home(self, request, response):
        missing = [f"{n} board not connected ({b.port})" for n, b in self.boards.items() if not b.connected]
        with self._lock:
            was_homed = self.safety.homed and self.safety.healthy
            q_known = self.measured() if was_homed else None
            d = self.safety.home("; ".join(missing) or None)
            if d.accepted:
                for b in self.boards.values():
                    b.clear_motion()
        if not d.accepted:
            response.success = False
            response.message = f"refused to home: {d.refused}"
            return response
        problem = self._home_sequence(q_known)
        with self._lock:
            done = self.safety.home_done(d.state.seq, problem)
        if problem is None and not done.accepted:
            problem = f"aborted ({self.safety.state.describe()})"
        response.success = problem is None
        q = self.measured()
        if problem is None:
            response.message = f"homed; q = {np.round(q, 5).tolist() if q is not None else '?'}; disarmed"
            self.get_logger().info(response.message)
        else:
            response.message = f"homing failed: {problem}"
            self.get_logger().error(response.message)
        self.publish_diagnostics()
        return response

    def _home_sequence(self, q_known: np.ndarray | None) -> str | None:
        """Pre-position if homing from here would leave the constraints, then $H on both boards."""
        if self.dry_run:
            self._dry_q = self.robot.home_configuration
            return None
        for b in self.boards.values():
            b.wait_status(lambda s: True, 1.0)  # a fresh report: the polled one may predate a start
        if self._any_moving():  # $H is refused while a board runs: come to rest and flush first
            with self._lock:
                for b in self.boards.values():
                    b.halt()
            problems, _ = self._hold_and_flush(list(self.boards))
            if problems:
                return "; ".join(problems)
            q_known = self.measured(max_age=1.0) if q_known is not None else None
        problem = self._homing_safety(q_known)
        if problem:
            return problem
        for b in self.boards.values():
            b.wait_status(lambda s: True, 1.0)
            if b.alarm is not None or (b.status is not None and b.status.state in ("Alarm", "Hold")):
                time.sleep(max(0.0, b.alarm_time + 0.6 - time.monotonic()))  # GRBL's 500 ms alarm report
                # a critical alarm waits for a reset; a board held at rest ('!') plans no line until one
                b.reset_and_wait()
            b.alarm = None
        if self.safety.mode is not Mode.BUSY:
            return f"aborted ({self.safety.state.describe()})"
        results = {}

        def run(name, board):
            results[name] = board.command("$H", self.homing_timeout)

        threads = [threading.Thread(target=run, args=(n, b)) for n, b in self.boards.items()]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        problems = []
        for n, res in results.items():
            if not res.ok:
                problems.append(f"{n} board: {res.describe()}")
            elif self.boards[n].alarm is not None:
                problems.append(f"{n} board: ALARM:{self.boards[n].alarm.code}")
        for b in self.boards.values():
            b.forget_position()
        if problems:
            return "; ".join(problems)
        for b in self.boards.values():
            b.wait_status(lambda s: s.state == "Idle", 2.0)
        self._last_heading = None
        return None

    def _homing_safety(self, q_known: np.ndarray | None) -> str | None:
        """None if homing may start now (after a pre-positioning move if one was needed)."""
        if q_known is not None:
            if homing_violation(self.mapping, q_known, self.homing_cycles, PULL_OFF_MM) is None:
                return None
            safe = homing_safe_pose(self.mapping, q_known, self.homing_cycles, PULL_OFF_MM)
            if safe is None:
                return "no homing-safe pose to move to first"
            self.get_logger().info(f"homing from here would break the tube order: moving to {np.round(safe, 5)} first")
            return self._preposition(q_known, safe)
        if self._cycles_safe:
            return None
        if self._last_known_q is not None:
            # the carriages stopped between the last measured pose and the target they were heading for
            ends = [self._last_known_q, self._last_heading if self._last_heading is not None else self._last_known_q]
            why = next((w for f in np.linspace(0.0, 1.0, 6)
                        if (w := homing_violation(self.mapping, ends[0] + f * (ends[1] - ends[0]),
                                                  self.homing_cycles, PULL_OFF_MM))), None)
            if why is None:
                return None
            why = f"from the last known pose: {why}"
        else:
            why = "the pose is unknown (not homed since start-up)"
        if self.allow_unverified_homing:
            self.get_logger().warning(f"homing unverified ({why}): allowed by allow_unverified_homing")
            return None
        return (f"{why}; the homing cycles {'+'.join(''.join(c) for c in self.homing_cycles)} are not safe from "
                "every pose (GRBL's default homes Z first: l2 must exceed l3,max + min_tip_gap). Make sure the "
                "tubes are in a homing-safe pose and set allow_unverified_homing:=true, or build GRBL with "
                "HOMING_CYCLE_0 = X|Y|Z and set homing_cycles:=XYZ")

    def _preposition(self, q_from: np.ndarray, q_safe: np.ndarray) -> str | None:
        """Move to ``q_safe`` (part of the HOME action) and wait until the boards are there."""
        move = self.core.plan(q_safe, q_from)
        with self._lock:
            if self.safety.mode is not Mode.BUSY:
                return "aborted before pre-positioning"
            for board, target in move.targets.items():
                self.boards[board].submit_target(target)
        steps = np.array(self.mapping.steps())
        end = time.monotonic() + move.duration + 5.0
        while time.monotonic() < end:
            if self.safety.mode is not Mode.BUSY:
                return f"aborted while pre-positioning ({self.safety.state.describe()})"
            q = self.measured()
            if q is not None and np.all(np.abs(q - q_safe) <= 2 * steps) and not self._any_moving():
                return None
            time.sleep(0.02)
        return f"pre-positioning did not reach {np.round(q_safe, 5).tolist()} within {move.duration + 5.0:.1f} s"

    # ----------------------------------------------------------------- board events
    def _on_board_event(self, board: str, kind: str, payload) -> None:
        log = self.get_logger().get_child(board)
        if kind == "alarm":
            a: Alarm = payload
            self._fault(f"ALARM:{a.code} on the {board} board: {a.meaning}", board, a.position_lost, alarm=a)
        elif kind == "disconnected":
            self._fault(f"{board} board port lost ({payload})", board, True)
        elif kind == "reset":
            self._fault(f"{board} board: {payload}; home again", board, True)
        elif kind == "connected":
            log.info(f"{board} board connected: {payload}")
            self._fault(f"{board} board reconnected (an Uno resets when its port opens): home again", board,
                        True, reconnected=True)
        elif kind == "configured":
            log.info(f"{board} board: {payload}")
        elif kind == "config_failed":
            log.warning(f"{board} board: {payload}")
        elif kind == "refused":
            log.error(f"{board} board: {payload}")
        elif kind == "error":
            code, meaning, line = payload
            log.error(f"{board} board: error:{code} ({meaning}) for '{line}'")
        elif kind == "unknown":
            log.warning(f"{board} board: malformed reply {str(payload)[:80]!r}", throttle_duration_sec=1.0)
        elif kind == "connect_failed":
            log.warning(f"{board} board: {payload}")  # the client reports each new failure once

    def _fault(self, reason: str, board: str, position_lost: bool, alarm: Alarm | None = None,
               reconnected: bool = False) -> None:
        """A fault event (or a reconnection, which is one only if the position was known)."""
        if self.shutting_down:
            return
        others = [n for n in self.boards if n != board]
        with self._lock:
            d = self.safety.board_connected() if reconnected else self.safety.fault(reason, position_lost)
            self._act_now(d, others)
        if reconnected and not d.actions:
            return
        self.get_logger().error(f"{reason}; motion stopped, disarmed, joint_states suspended")

        def settle() -> None:
            if Act.HALT_OTHERS in d.actions:
                self._hold_and_flush([n for n in others if self.boards[n].connected])
            b = self.boards[board]
            if b.connected and alarm is not None and alarm.code in (1, 2):
                time.sleep(0.6)  # GRBL reports the alarm for 500 ms and drops a reset sent meanwhile
                b.reset_and_wait()  # out of 'Reset to continue' into the alarm lock
            self.publish_diagnostics()

        threading.Thread(target=settle, daemon=True).start()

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
            if isinstance(b, BoardClient):
                sh = b.shaper.stats
                kv["targets_merged"] = f"{sh.merged} of {sh.submitted}"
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
            if b.config_note:
                kv["config"] = b.config_note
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
        s, c = self.safety.state, self.core
        level = {Mode.FAULT: ERROR, Mode.UNHOMED: WARN}.get(s.mode, OK)
        st.level, st.message = level, s.describe()
        kv = {"state": s.mode.value, "why": s.why, "homed": str(self.safety.homed), "armed": str(self.safety.armed),
              "healthy": str(self.safety.healthy), "dry_run": str(self.dry_run),
              "watchdog_trips": str(self.watchdog_trips), "rejected_commands": str(c.rejected),
              "last_rejection": c.last_rejection or "", "reason": s.why if s.mode is Mode.FAULT else ""}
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
        self.service_node.destroy_node()
        super().destroy_node()


class BridgeSpinner:
    """Spins the bridge in two threads: topics and timers, and services.

    The topics and timers run on a single-threaded executor: the multi-threaded one of these rclpy
    wheels adds a median 17 ms (300 ms worst) to every joint command (measured side by side). The
    services run on a multi-threaded executor of their own, so that ``stop`` is served at once
    while ``home`` waits for GRBL's homing cycle.
    """

    def __init__(self, node: BridgeNode) -> None:
        self.node = node
        self.io = SingleThreadedExecutor(context=node.context)
        self.io.add_node(node)
        self.services = MultiThreadedExecutor(num_threads=3, context=node.context)
        self.services.add_node(node.service_node)
        self._run = True
        self._threads = [threading.Thread(target=self._spin, args=(ex,), daemon=True, name=f"bridge {n}")
                         for n, ex in (("io", self.io), ("services", self.services))]

    def _spin(self, executor) -> None:
        try:
            while self._run and self.node.context.ok():
                executor.spin_once(timeout_sec=0.05)
        except ExternalShutdownException:
            pass

    def start(self) -> BridgeSpinner:
        for t in self._threads:
            t.start()
        return self

    def stop(self) -> None:
        self._run = False
        for t in self._threads:
            t.join(timeout=5.0)
        self.io.remove_node(self.node)
        self.services.remove_node(self.node.service_node)
        self.io.shutdown()
        self.services.shutdown()


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run ctr_hw_bridge bridge_node``."""
    from ctr_description.node_runtime import start_node

    node = start_node(BridgeNode, args)
    spinner = BridgeSpinner(node).start()
    try:
        while rclpy.ok():
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        for b in node.boards.values():
            if b.connected:
                b.halt()
        spinner.stop()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
