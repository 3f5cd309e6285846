"""`policy_node`: Cartesian targets -> joint commands through a trained policy, in closed loop with the robot.

Subscribes `target` (PointStamped, frame ctr_base; `rcm` on a robot with an RCM base; the newest is kept:
a target superseded before the node saw it is not acted on), `joint_states`, `tip_pose`; publishes
`joint_commands` (always feasible) and `/diagnostics` (state: idle, tracking, reached, unreachable,
stale input; current error; latency and inference time). Service `stop` (std_srvs/Trigger).
Targets with NaN/inf or another frame are rejected; targets outside the reachable workspace are
moved to the nearest reachable point (`out_of_workspace: clamp`) or rejected (`reject`), and the
operator is told which. Stale joint_states or tip_pose stop the commanding until they return.
Every command passes the stability guard (`stability_guard`, `stability_margin`): a step that would
snap the tubes or come within the margin of a snap on the Cosserat model is shortened or held, and
`/diagnostics` says so (keys stability, guard_limited). `stability_ensemble` K > 1 checks every move
(and a hybrid's Cosserat plans) on K plants, the nominal tubes and K - 1 seeded ones ±20 % off.
What the controller is given as the tip (`tip_input`, ctr_policy.tip_estimator): the model's tip at the
newest joints plus a low-pass-filtered offset to the measured tip (`model_offset`, the default: a
tracker's slower, older, noisier tip neither makes the loop act twice on one error nor chases its
noise), each tip sample once with the joints at its stamp (`measured`), or the newest of both every
tick (`latest`: only right for a tip as fresh as the joints).
`online_calibration` fits the model's tubes to the tracked tips as the robot moves (in a worker
thread, ctr_policy.online_calibration) and controls on the fitted tubes once they predict held-out
samples better; `/diagnostics` says when (key calibration). Service `calibrate` (std_srvs/Trigger; or
`calibrate_on_start`) runs a calibration sweep first (ctr_policy.calibration_sweep): the robot visits
seeded poses with near-aligned tubes, every move checked snap-free on plants ±20 % off, then the tubes
are fitted to the tips it measured there; targets are held meanwhile (state calibrating).
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseStamped
from rclpy.node import Node
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from ctr_description.constraints import project
from ctr_description.joints import JointInputError, q_from_named
from ctr_description.node_params import ParameterError, declare, model_parameter, robot_parameter
from ctr_description.node_runtime import run_node
from ctr_description.ros_common import ERROR, OK, WARN, diagnostic_array, joint_state, status
from ctr_sim.kinematics import MODELS
from ctr_sim.stability_guard import GuardResult, StabilityGuard
from ctr_sim.workspace import Workspace

from .closed_loop import MODES, Tracker, default_mode, make_tracker_controller
from .command_pacing import CommandPacing
from .controllers import FeedbackDLSController, HybridController, PolicyLoadError
from .tip_estimator import TIP_INPUTS, TipInput

IDLE, TRACKING, REACHED, UNREACHABLE, STALE_INPUT = "idle", "tracking", "reached", "unreachable", "stale input"
CALIBRATING = "calibrating"
SWEEP_ENSEMBLE = 8  # plants a calibration sweep's moves are checked on (the tubes are not known yet)
SWEEP_LEAD_S = 0.3  # how far ahead of the joint readings a sweep's command lies, in seconds of the robot's speed
SWEEP_SETTLE_S = 0.5  # joints at rest this long short of a sweep's pose: as near as the robot goes
SWEEP_STALL_S = 3.0  # a sweep whose robot has not moved for this long ends (disarmed, or held by something else)
OVERRUN_PERIODS = 5  # a tick whose controller took longer than this many periods is reported


class PolicyNode(Node):
    """`ros2 run ctr_policy policy_node`."""

    def __init__(self, **kwargs):
        super().__init__("ctr_policy", **kwargs)
        robot = robot_parameter(self)
        p = {"robot": robot.name, "model": model_parameter(self, MODELS)}
        p["policy"] = declare(self, "policy", "shipped",
                              description="'shipped' (the shipped policy of the robot and model), a training output "
                                          "folder, or 'dls' (model-based, no learning)")
        p["mode"] = declare(self, "mode", "auto", choices=("auto", *MODES),
                            description="how targets become commands; auto: hybrid on the Cosserat model, "
                                        "closed_loop on the others")
        if p["mode"] == "auto":
            p["mode"] = default_mode(p["model"])
        p["rate"] = declare(self, "rate", 100.0, positive=True, maximum=1000.0, description="command rate (Hz)")
        p["tolerance"] = declare(self, "tolerance", 0.001, positive=True, maximum=0.1,
                                 description="a target counts as reached within this distance (m)")
        p["step_limit"] = declare(self, "step_limit", 3000, minimum=1,
                                  description="commands per target before it is declared unreachable")
        p["stale_timeout"] = declare(self, "stale_timeout", 0.5, positive=True, maximum=60.0,
                                     description="joint_states/tip_pose older than this stop the commanding (s)")
        p["out_of_workspace"] = declare(
            self, "out_of_workspace", "clamp", choices=("clamp", "reject"),
            description="unreachable targets: moved to the nearest reachable point, or rejected")
        p["stability_guard"] = declare(
            self, "stability_guard", True,
            description="check every command on the Cosserat model: never command a configuration that would "
                        "snap or lies within stability_margin of a snap")
        p["stability_margin"] = declare(self, "stability_margin", 0.1, minimum=0.0, maximum=100.0,
                                        description="least Cosserat stability measure of a command (1: straight tubes)")
        p["stability_ensemble"] = declare(
            self, "stability_ensemble", 1, minimum=1, maximum=64,
            description="plants the guard (and a hybrid's Cosserat plan) check every move on: the nominal one and "
                        "the others with tubes +-20 %; > 1 is robust to parameter error, and more cautious")
        p["plan_in_background"] = declare(
            self, "plan_in_background", True,
            description="a hybrid's Cosserat plans (0.3-0.5 s) on a worker thread, the refinement going on "
                        "meanwhile; false: the tick waits for its plan, and no commands go out")
        p["raise_stability"] = declare(
            self, "raise_stability", 3.0, minimum=0.0, maximum=100.0,
            description="Cosserat: while the target moves and the stability measure is under this, the "
                        "refinement (hybrid, dls) also moves in its null space away from the fold; 0: off")
        try:
            controller = make_tracker_controller(p["policy"], p["mode"], robot.name, p["model"])
            if isinstance(controller, HybridController):
                controller.ensemble = int(p["stability_ensemble"])
                controller.background = bool(p["plan_in_background"])
            refinement = controller.dls if isinstance(controller, HybridController) else controller
            if isinstance(refinement, FeedbackDLSController):
                refinement.raise_stability = float(p["raise_stability"])
            self.tracker = Tracker(controller, p["mode"], robot=robot, model=p["model"], period=1.0 / float(p["rate"]))
            if isinstance(controller, HybridController) and getattr(self.tracker.model, "name", "") == "cosserat":
                controller.prepare(self.tracker.model, self.tracker.limits.robot)
        except (PolicyLoadError, OSError, ValueError, KeyError, TypeError) as exc:
            raise ParameterError("policy", p["policy"], f"cannot load it: {exc}") from None
        self.robot = self.tracker.robot
        if self.robot.joint_names != robot.joint_names:  # its commands would be dropped by the robot
            raise ParameterError("robot", p["robot"], f"the policy drives '{self.robot.name}' with joints "
                                 f"{self.robot.joint_names}, not this robot's {robot.joint_names}")
        # targets and tips live where the robot reports its tip: ctr_base, or the remote centre `rcm` on a base
        p["frame_id"] = declare(self, "frame_id", self.robot.tip_parent_frame,
                                description="frame targets must be given in (default: the robot's tip frame, "
                                            "ctr_base, or rcm on an RCM base)")
        if not p["frame_id"]:
            raise ParameterError("frame_id", p["frame_id"], "must be a non-empty frame name")
        if self.robot.digest != robot.digest:
            self.get_logger().warning(f"policy was trained on '{self.robot.name}', parameter robot={p['robot']!r}: "
                                      f"the policy's robot is used")
        p["tip_input"] = declare(
            self, "tip_input", "model_offset", choices=TIP_INPUTS,
            description="the tip the controller acts on: model_offset (the model's tip at the newest joints plus the "
                        "low-pass-filtered offset to tip_pose), measured (each tip_pose once, with the joints at its "
                        "stamp; no command in between), latest (newest joints and tip every tick)")
        p["tip_time_constant"] = declare(
            self, "tip_time_constant", 0.2, minimum=0.0, maximum=60.0,
            description="model_offset: time constant of the offset's low-pass (s; 0: the newest sample's offset)")
        p["tip_delay"] = declare(self, "tip_delay", 0.0, minimum=0.0, maximum=1.0,
                                 description="how much older a tip_pose sample is than its header.stamp (s): "
                                             "its joints are looked up at stamp - tip_delay")
        self.tip_input = TipInput(p["tip_input"], self.tracker.model.tip_position, float(p["tip_time_constant"]),
                                  float(p["tip_delay"]), horizon=max(1.0, 2.0 * float(p["stale_timeout"])))
        self.workspace = Workspace.for_robot(self.robot, p["model"])
        self.guard = StabilityGuard(self.robot, float(p["stability_margin"]), enabled=bool(p["stability_guard"]),
                                    ensemble=int(p["stability_ensemble"]))
        p["online_calibration"] = declare(
            self, "online_calibration", False,
            description="fit the model's tube parameters (precurvature, curved length, stiffness ratios) to the "
                        "tracked tip as the robot moves, in a worker thread, and control on the fitted tubes once "
                        "they predict held-out samples better than the description")
        p["calibration_min_samples"] = declare(self, "calibration_min_samples", 150, minimum=20, maximum=400,
                                               description="poses (half a step apart) before the first fit")
        p["calibration_period"] = declare(self, "calibration_period", 20.0, positive=True, maximum=3600.0,
                                          description="seconds between fits (three at most)")
        p["calibrate_on_start"] = declare(
            self, "calibrate_on_start", False,
            description="run the calibration sweep (service calibrate) once joint_states and tip_pose first arrive")
        p["calibration_poses"] = declare(self, "calibration_poses", 20, minimum=1, maximum=200,
                                         description="poses a calibration sweep visits (on the rig about 1.3 s each)")
        p["calibration_max_relative"] = declare(
            self, "calibration_max_relative", 1.5, positive=True, maximum=float(np.pi / 2),
            description="largest rotation of one tube relative to another in a calibration sweep (rad)")
        self.p = p
        self.calibration = None
        if p["online_calibration"]:
            self.calibration = self.make_calibration(int(p["calibration_min_samples"]), 3)
        self.sweep_phase: str | None = None  # planning, moving, fitting (None: no calibration sweep)
        self.sweep_run = None
        self.sweep_worker = None
        self.sweep_result = None
        self.sweep_moved: tuple[np.ndarray, float] | None = None  # joints when they last moved, and when
        self.sweep_sent: np.ndarray | None = None  # the sweep's last command: where the commanded path goes on from
        self.sweep_started = False
        self.calibration_outcome = ""  # how the last calibration sweep ended
        self.q: np.ndarray | None = None
        self.tip: np.ndarray | None = None
        self.q_time = self.tip_time = -1e9
        self.target: np.ndarray | None = None
        self.target_stamp: Time | None = None
        self.answered = True
        self.state = IDLE
        self.error = float("nan")
        self.steps_on_target = 0
        self.count_anchor: np.ndarray | None = None
        self.last_command: np.ndarray | None = None
        self.acted_target: np.ndarray | None = None  # the target of the last controller step
        self.latencies: deque[float] = deque(maxlen=5000)
        self.compute: deque[float] = deque(maxlen=5000)
        self.notes: deque[tuple[int, str]] = deque(maxlen=1)
        self.limited_commands = 0  # commands the stability guard shortened or held
        self.cmd_pub = self.create_publisher(JointState, "joint_commands", 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        # targets are set points: the newest is kept (depth 1), so that after a stall the node answers the
        # newest target instead of working through a backlog a period behind (p99 latency 27 -> 16 ms)
        self.create_subscription(PointStamped, "target", self.on_target, 1)
        self.create_subscription(JointState, "joint_states", self.on_joints, 10)
        self.create_subscription(PoseStamped, "tip_pose", self.on_tip, 10)
        self.create_service(Trigger, "stop", self.on_stop)
        self.create_service(Trigger, "calibrate", self.on_calibrate)
        self.period = 1.0 / float(p["rate"])
        self.pacing = CommandPacing(self.period)
        self.tick_start = time.monotonic()
        self.timer = self.create_timer(self.period, self.on_timer)
        # the one answer to a target that came too soon after a command (command_pacing): one timer, kept and
        # re-armed (period, reset) rather than created and destroyed per target, so that no executor (the
        # EventsExecutor holds a timer until its next update) ever fires a destroyed one
        self.deferred = self.create_timer(self.period, self.on_deferred, autostart=False)
        self.create_timer(1.0, self.publish_diagnostics)
        self.get_logger().info(f"policy node: {p['mode']} with {type(controller).__name__} ({p['policy']}) "
                               f"on '{self.robot.name}' at {p['rate']:g} Hz")

    # --- inputs -------------------------------------------------------------------------------
    def stamp_s(self, stamp) -> float:
        """A header stamp in seconds of this node's clock; an unset (zero) stamp is the time of receipt."""
        if stamp.sec == 0 and stamp.nanosec == 0:
            return self.get_clock().now().nanoseconds * 1e-9
        return stamp.sec + stamp.nanosec * 1e-9

    def on_joints(self, msg: JointState) -> None:
        try:
            self.q = q_from_named(self.robot, msg.name, msg.position)
            self.q_time = time.monotonic()
        except JointInputError as exc:
            self.report(ERROR, f"joint_states dropped: {exc}")
            return
        self.tip_input.joints(self.stamp_s(msg.header.stamp), self.q)

    def on_tip(self, msg: PoseStamped) -> None:
        tip = np.array([msg.pose.position.x, msg.pose.position.y, msg.pose.position.z])
        if not np.all(np.isfinite(tip)):
            self.report(ERROR, "tip_pose dropped: non-finite position")
            return
        self.tip = tip
        self.tip_time = time.monotonic()
        self.tip_input.measure(self.stamp_s(msg.header.stamp), tip)
        if self.calibration is not None and self.tip_input.q_at_tip is not None:
            self.calibration.offer(self.tip_input.q_at_tip, tip)

    def on_target(self, msg: PointStamped) -> None:
        p = np.array([msg.point.x, msg.point.y, msg.point.z])
        if not np.all(np.isfinite(p)):
            self.report(ERROR, f"target rejected: non-finite coordinates {p.tolist()}")
            return
        stamp = msg.header.stamp
        if stamp.sec < 0 or not 0 <= stamp.nanosec < 1_000_000_000:
            self.report(ERROR, f"target rejected: invalid header.stamp ({stamp.sec} s, {stamp.nanosec} ns)")
            return
        if msg.header.frame_id != self.p["frame_id"]:
            self.report(ERROR, f"target rejected: frame '{msg.header.frame_id[:64]}' is not '{self.p['frame_id']}' "
                        "(no transforms are applied)")
            return
        if not self.workspace.contains(p):
            if self.p["out_of_workspace"] == "reject":
                self.state = UNREACHABLE
                self.report(WARN, f"target {np.round(p * 1e3, 2).tolist()} mm is outside the reachable workspace: "
                            "rejected (out_of_workspace=reject); holding the previous target")
                return
            q = self.workspace.nearest(p)
            self.report(WARN, f"target {np.round(p * 1e3, 2).tolist()} mm is outside the reachable workspace: "
                        f"moved to the nearest reachable point {np.round(q * 1e3, 2).tolist()} mm")
            p = q
        new_goal = self.target is None or np.linalg.norm(p - self.target) > 0.0
        self.target = p
        self.target_stamp = Time.from_msg(msg.header.stamp)
        if self.sweep_phase is not None:  # held until the calibration ends (not a latency: nothing answers it)
            return
        if new_goal:
            self.answered = False
            # answered at once unless a command just went out (command_pacing): the latency is not bound to
            # the timer's phase, and the command rate stays at `rate` however fast targets arrive
            wait = self.pacing.new_target(time.monotonic())
            if wait == 0.0:
                self.on_tick()
            elif self.deferred.is_canceled():
                self.deferred.timer_period_ns = max(int(wait * 1e9), 1)
                self.deferred.reset()

    def on_stop(self, request, response):
        self.target = None
        if self.sweep_phase is not None:
            self.end_calibration(WARN, "calibration sweep stopped by the stop service")
        self.state = IDLE
        fresh = self.q is not None and time.monotonic() - self.q_time <= float(self.p["stale_timeout"])
        if fresh:
            self.tick_start = time.monotonic()
            self.publish_command(project(self.robot, self.q))  # hold where the robot is (feasible, like every command)
            response.message = "stopped: holding the current configuration until a new target arrives"
        else:
            response.message = "stopped: no fresh joint_states, so no hold command was sent; no new commands"
        response.success = True
        return response

    # --- control ------------------------------------------------------------------------------
    def inputs_fresh(self) -> bool:
        now = time.monotonic()
        return self.q is not None and self.tip is not None and max(now - self.q_time, now - self.tip_time) <= float(
            self.p["stale_timeout"])

    def on_timer(self) -> None:
        if self.pacing.timer(time.monotonic()):
            self.on_tick()

    def on_deferred(self) -> None:
        """The one-shot answer to a target that came less than the least spacing after a command."""
        self.deferred.cancel()
        if self.pacing.due(time.monotonic()):
            self.on_tick()

    def on_tick(self) -> None:
        self.tick_start = time.monotonic()
        if self.calibration is not None:
            self.adopt(self.calibration.poll())
        if self.p["calibrate_on_start"] and not self.sweep_started and self.inputs_fresh():
            ok, text = self.start_calibration()
            if not ok:
                self.report(ERROR, f"calibrate_on_start: {text}")
        if self.sweep_phase is not None:
            self.calibration_tick()
            return
        if self.target is None:
            return
        if not self.inputs_fresh():
            if self.state != STALE_INPUT:
                self.state = STALE_INPUT
                missing = [n for n, t in (("joint_states", self.q_time), ("tip_pose", self.tip_time))
                           if time.monotonic() - t > float(self.p["stale_timeout"])]
                self.report(ERROR, f"stale input ({', '.join(missing)} older than {self.p['stale_timeout']} s): "
                            "stopped commanding")
            return
        if self.state == STALE_INPUT:
            self.report(OK, "inputs fresh again: tracking resumed")
        inp = self.tip_input.control_input()
        if inp is None:  # the first tip sample came before any joint reading: wait for the next one
            return
        if not inp.fresh and self.acted_target is not None and np.array_equal(self.acted_target, self.target):
            return  # `measured`: this tip sample was acted on already, for this very target
        self.acted_target = self.target.copy()
        err = float(np.linalg.norm(self.target - inp.tip))
        self.error = err
        if self.count_anchor is None or err <= self.p["tolerance"] or (
                np.linalg.norm(self.target - self.count_anchor) > self.p["tolerance"]):
            self.steps_on_target = 0
            self.count_anchor = self.target.copy()
        if err <= self.p["tolerance"]:
            self.state = REACHED
        elif self.steps_on_target >= int(self.p["step_limit"]):
            if self.state != UNREACHABLE:
                self.state = UNREACHABLE
                self.report(WARN, f"target not reached within {self.p['step_limit']} steps (error "
                            f"{err * 1e3:.2f} mm): holding; a new target resumes tracking")
            return
        else:
            self.state = TRACKING
        if self.p["mode"] == "model_ik" and self.answered and self.last_command is not None:
            self.publish_command(self.last_command)
            return
        res = self.tracker.step(inp.q, inp.tip, self.target)
        t0 = time.perf_counter()
        # the robot moves on the straight joint-space line from where it is (GRBL's G1, sim_node):
        # that line is checked, in sub-steps of at most the thesis step limits
        guarded = self.guard.check_path(self.q, res.command)
        along = False
        if guarded.fraction == 0.0 and np.any(res.command != self.q):
            # held: the controller would ask for the same step again; offer its part along the fold
            slid = self.guard.check_path(self.q, self.guard.slide(self.q, res.command)[0])
            if slid.fraction > 0.0:
                guarded, along = GuardResult(slid.command, 0.0, slid.stability, guarded.reason), True
        spent = res.compute_s + time.perf_counter() - t0
        self.compute.append(spent)
        if spent > OVERRUN_PERIODS / float(self.p["rate"]) and not self.notes:
            # a hybrid's joint-space plan on the Cosserat model (0.3-0.5 s): the robot held its last command
            self.notes.append((WARN, f"the controller took {spent * 1e3:.0f} ms for one tick "
                                     f"({spent * float(self.p['rate']):.0f} periods): no commands meanwhile"))
        self.steps_on_target += 1
        if guarded.limited:
            self.limited_commands += 1
            if not self.notes:  # one note per diagnostics period is enough
                kept = ("moved along the fold instead" if along else "held the robot" if guarded.fraction == 0
                        else f"kept {100 * guarded.fraction:.3g} % of the step")
                self.notes.append((WARN, f"stability guard: {guarded.reason}; {kept}"))
        self.publish_command(project(self.robot, guarded.command))  # feasible to round-off, like every command

    # --- calibration sweep ----------------------------------------------------------------------
    def make_calibration(self, min_samples: int, max_fits: int):
        """The background calibration the node fits its tubes with (online_calibration or a sweep)."""
        from .online_calibration import BackgroundCalibration

        return BackgroundCalibration(self.robot, self.tracker.model.name, self.tracker.limits.step, min_samples,
                                     float(self.p["calibration_period"]), max_fits=max_fits,
                                     table=isinstance(self.tracker.controller, HybridController))

    def on_calibrate(self, request, response):
        response.success, response.message = self.start_calibration()
        return response

    def start_calibration(self) -> tuple[bool, str]:
        """Plan a calibration sweep from where the robot is (a worker thread: seconds of solves)."""
        import threading

        from .calibration_sweep import SweepError, plan_sweep

        self.sweep_started = True
        if self.sweep_phase is not None:
            return False, f"already calibrating ({self.sweep_phase})"
        if not self.inputs_fresh():
            return False, "no fresh joint_states and tip_pose: the sweep needs both (nothing was moved)"
        if self.calibration is None:  # online_calibration off: one fit, at the end of the sweep
            self.calibration = self.make_calibration(int(self.p["calibration_min_samples"]), 0)
        q0, step, speed = self.q.copy(), self.tracker.limits.step.copy(), self.robot.velocity_limits.copy()
        poses, rel = int(self.p["calibration_poses"]), float(self.p["calibration_max_relative"])

        def plan() -> None:
            try:
                self.sweep_result = plan_sweep(self.robot, q0, step, poses, rel, float(self.p["stability_margin"]),
                                               SWEEP_ENSEMBLE, speed=speed)
            except (SweepError, ValueError) as exc:
                self.sweep_result = exc

        self.sweep_result, self.sweep_phase, self.state = None, "planning", CALIBRATING
        self.sweep_worker = threading.Thread(target=plan, daemon=True, name="calibration_sweep")
        self.sweep_worker.start()
        text = (f"calibration sweep: planning {poses} poses (relative rotations within {rel:g} rad, every move "
                f"checked on {SWEEP_ENSEMBLE} plants); targets are held until it ends")
        self.report(OK, text)
        return True, text

    def calibration_tick(self) -> None:
        """One tick of a calibration sweep: wait for the plan, command the next step, or wait for the fit."""
        from .calibration_sweep import SweepRun

        if self.sweep_phase == "planning":
            if self.sweep_worker.is_alive():
                return
            plan = self.sweep_result
            if isinstance(plan, Exception):
                self.end_calibration(ERROR, f"calibration sweep not run: {plan}")
                return
            # commands SWEEP_LEAD_S of the robot's speed ahead of its readings: it moves at that speed even
            # where they come late (a rig's boards), each pose reached within a period's motion
            v = self.robot.velocity_limits
            self.sweep_run = SweepRun(self.robot, plan, v * SWEEP_LEAD_S, reach=v * self.period,
                                      settle=round(SWEEP_SETTLE_S / self.period))
            self.sweep_moved, self.sweep_sent = (self.q.copy(), time.monotonic()), None
            self.sweep_phase = "moving"
            self.report(OK, f"calibration sweep: visiting {len(plan.poses)} poses (about {plan.seconds:.0f} s at the "
                            f"robot's speed limits), least stability {plan.stability:.2f} on {plan.ensemble} plants")
        if self.sweep_phase == "moving":
            if not self.inputs_fresh():
                return  # paused: nothing is commanded on stale readings
            last_q, since = self.sweep_moved
            if np.any(np.abs(self.q - last_q) > self.sweep_run.reach):
                self.sweep_moved = (self.q.copy(), time.monotonic())
            elif time.monotonic() - since > SWEEP_STALL_S:
                self.end_calibration(ERROR, f"calibration sweep aborted: the robot has not followed its commands for "
                                            f"{SWEEP_STALL_S:g} s (is it armed?); nothing fitted, the description kept")
                return
            cmd = self.sweep_run.command(self.q)
            if cmd is None:
                self.sweep_phase = "fitting"
                self.calibration.request()
                run = self.sweep_run
                self.report(OK, f"calibration sweep: done ({run.skipped} poses skipped, {run.short} reached short); "
                                f"fitting the tubes to {self.calibration.cal.n_samples} poses")
                return
            # the commanded path goes on from the last command (the guard follows its branch there), not from
            # the late readings a lead ahead of which the commands lie
            base = self.q if self.sweep_sent is None else self.sweep_sent
            guarded = self.guard.check_path(base, cmd)
            if guarded.limited:
                self.limited_commands += 1
                if not self.notes:
                    self.notes.append((WARN, f"calibration sweep: stability guard: {guarded.reason}"))
            self.sweep_run.sent(guarded.fraction)
            self.sweep_sent = project(self.robot, guarded.command)
            self.publish_command(self.sweep_sent)
            return
        r = self.calibration.answered  # fitting
        if r is None:
            return
        if r.adopted:
            self.end_calibration(OK, "calibration sweep: controlling on the fitted tubes")
        elif np.isfinite(r.median_calibrated):
            self.end_calibration(OK, f"calibration sweep: the description kept (held-out median error "
                                     f"{r.median_nominal * 1e3:.3f} mm with it, {r.median_calibrated * 1e3:.3f} mm "
                                     "fitted: not better enough)")
        else:
            self.end_calibration(WARN, f"calibration sweep: no fit ({r.message}); the description kept")

    def end_calibration(self, level: int, text: str) -> None:
        """Back to tracking (the newest target, if any) after a calibration sweep, and say how it ended."""
        self.sweep_phase, self.sweep_run = None, None
        self.tracker.controller.reset()  # its plans and memory are of where the robot was before the sweep
        self.steps_on_target, self.count_anchor, self.acted_target = 0, None, None
        self.state = IDLE if self.target is None else TRACKING
        self.answered = True
        self.calibration_outcome = text
        self.report(level, text)

    def adopt(self, fit) -> None:
        """Control on fitted tubes (an online calibration's Adoption; None: nothing new): the model, the
        controller's plans, the tip input's model and the guard all move to them, on the branch the old
        model followed."""
        if fit is None:
            return
        from .online_calibration import continue_branch

        described, self.tracker.model = self.tracker.model, fit.model
        if self.q is not None:  # on the branch the tubes are on, not where a cold solve of the new tubes lands
            continue_branch(fit.model, described, self.q)
        self.tracker.controller.recalibrated(fit.table)
        self.tip_input.predict = fit.model.tip_position
        self.tip_input.reset()
        if self.q is not None:
            self.guard = self.guard.rebased(fit.model.robot, self.q[None])
        r = fit.report
        self.report(OK, f"online calibration: controlling on fitted tubes ({r.samples} poses; held-out median "
                        f"error {r.median_nominal * 1e3:.2f} mm with the description, "
                        f"{r.median_calibrated * 1e3:.2f} mm fitted)")

    def publish_command(self, q: np.ndarray) -> None:
        stamp = self.get_clock().now()
        self.cmd_pub.publish(joint_state(self.robot, stamp.to_msg(), q))
        self.last_command = q
        self.pacing.commanded(self.tick_start)
        if not self.answered and self.target_stamp is not None:
            self.latencies.append((stamp - self.target_stamp).nanoseconds * 1e-9)
            self.answered = True

    # --- reporting ----------------------------------------------------------------------------
    def report(self, level: int, text: str) -> None:
        if level == ERROR:
            self.get_logger().error(text)
        elif level == WARN:
            self.get_logger().warning(text)
        else:
            self.get_logger().info(text)
        self.notes.append((level, text))
        self.publish_diagnostics()

    def stats(self) -> dict[str, float]:
        """Latency (target stamp -> first command) and controller time percentiles, in ms, over the last
        5000 ticks; and how many of those ticks overran."""
        lat = np.array(self.latencies) * 1e3
        comp = np.array(self.compute) * 1e3
        def pct(a, q):
            return (float(np.percentile(a, q)) if len(a) else float("nan"))
        return {"latency_p50_ms": pct(lat, 50), "latency_p99_ms": pct(lat, 99),
                "inference_mean_ms": float(comp.mean()) if len(comp) else float("nan"),
                "inference_p99_ms": pct(comp, 99), "inference_max_ms": float(comp.max()) if len(comp) else float("nan"),
                # ticks whose controller time exceeded OVERRUN_PERIODS periods (the p99 hides a few long ones)
                "overruns": int(np.sum(comp > OVERRUN_PERIODS * 1e3 / float(self.p["rate"])))}

    def calibration_status(self) -> dict[str, object]:
        """Diagnostics keys of the online calibration (none when it is off)."""
        if self.calibration is None:
            return {}
        c = self.calibration
        now = f"sweep {self.sweep_phase}" if self.sweep_phase else "fitted" if c.current is not None else "description"
        return {"calibration": now,
                "calibration_poses": c.cal.n_samples, "calibration_fits": len(c.reports)}

    def destroy_node(self) -> None:
        if self.calibration is not None:
            self.calibration.close()
        super().destroy_node()

    def publish_diagnostics(self) -> None:
        level = {STALE_INPUT: ERROR, UNREACHABLE: WARN}.get(self.state, OK)
        note_level, note = self.notes[-1] if self.notes else (OK, "")
        st = status(f"{self.get_name()}: policy", max(level, note_level) if note else level,
                    f"{self.state}" + (f"; {note}" if note else ""), hardware_id=self.robot.name,
                    state=self.state, error_mm=round(self.error * 1e3, 4), mode=self.p["mode"],
                    stability=round(self.guard.stability, 4), guard_limited=self.limited_commands,
                    tip_input=self.p["tip_input"], **self.tip_input.diagnostics(), **self.calibration_status(),
                    **{k: round(v, 4) for k, v in self.stats().items()})
        self.notes.clear()
        self.diag_pub.publish(diagnostic_array(self.get_clock().now().to_msg(), [st]))


def main(args=None) -> None:
    run_node(PolicyNode, args)


if __name__ == "__main__":
    main()
