"""Simulated CTR: follows joint_commands at the joint velocity limits and publishes its state.

Each tick moves the joints for the time since the last one (a late timer does not slow the rig).

Infeasible commanded positions are projected onto the feasible set (Euclidean nearest point,
see ctr_description.constraints.project) and reported; unusable commands (wrong/missing joint
names, NaN/inf) are dropped and reported. The node keeps running in every case.
The plant may differ from the description the controllers use (ctr_sim.plant): tubes perturbed
within ±perturb, noisy joint_states and tip_pose, published latency_ticks late.
"""

from __future__ import annotations

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from ctr_description import constraints
from ctr_description.joints import JointInputError, q_from_named
from ctr_description.node_params import ParameterError, declare
from ctr_description.node_runtime import run_node
from ctr_description.ros_common import ERROR, OK, WARN, diagnostic_array, joint_state, status

from .joint_motion import step_toward
from .kinematics import make_model
from .node_params import plant_parameters, robot_and_model
from .plant import DelayLine
from .shape_publisher import ShapePublisher
from .stability_guard import SNAP_JUMP

PROBLEM_HOLD_S = 5.0  # a rejected/projected command keeps the diagnostics at WARN/ERROR this long


MAX_CATCH_UP = 5  # periods of motion one late tick makes up at most


class SimNode(Node):
    """The simulated robot (`ros2 run ctr_sim sim_node`)."""

    def __init__(self, **kwargs):
        super().__init__("ctr_sim", **kwargs)
        self.robot, self.model = robot_and_model(self)
        self.plant = plant_parameters(self)
        if self.plant.perturb > 0:  # the joint constraints stay the nominal robot's (they do not move)
            self.model = make_model(self.model.name, self.plant.robot(self.robot))
        self.rng = np.random.default_rng(self.plant.perturb_seed + 1)
        self.delay = DelayLine(self.plant.latency)
        n, nt = self.robot.n_joints, self.robot.n_tubes
        rate = declare(self, "rate", 100.0, positive=True, maximum=10_000.0, description="state publishing rate (Hz)")
        speed_doc = "joint speed limits, one value or one per tube (SI); [0.0]: from the robot's calibration"
        speeds = [declare(self, key, [0.0], minimum=0.0, lengths=(1, nt), description=speed_doc)
                  for key in ("max_translation_speed", "max_rotation_speed")]
        q0 = declare(self, "initial_configuration", [0.0], finite=True, lengths=(1, n),
                     description=f"initial q (order {self.robot.joint_names}); [0.0]: homed")
        n_points = declare(self, "backbone_points", 50, minimum=2, maximum=10_000,
                           description="points of the published backbone")
        backbone_rate = declare(self, "backbone_rate", 20.0, positive=True, maximum=rate,
                                description="backbone publishing rate (Hz, at most rate)")
        self.motion = declare(self, "motion", "elapsed", choices=("elapsed", "period"),
                              description="elapsed: each tick moves the joints for the time since the last one (a "
                                          "rig in real time); period: one period per tick (replays that "
                                          "repeat a session's configurations exactly; a late timer slows it)")
        self.dt = 1.0 / rate
        self.vmax = self.robot.velocity_limits.copy()
        for i, (key, v) in enumerate(zip(("max_translation_speed", "max_rotation_speed"), speeds, strict=True)):
            if v != [0.0]:
                if not all(x > 0 for x in v):
                    raise ParameterError(key, v, f"must be one value > 0 or {nt} of them ([0.0]: calibration)")
                first = self.robot.n_base_joints + i * nt  # an RCM base's joints keep their own speeds
                self.vmax[first:first + nt] = v
        if q0 == [0.0]:
            q0 = constraints.project(self.robot, self.robot.home_configuration)
        elif len(q0) != n or not constraints.is_feasible(self.robot, np.array(q0)):
            raise ParameterError("initial_configuration", q0,
                                 f"must be {n} values forming a feasible q (order {self.robot.joint_names})")
        self.q0 = np.array(q0, dtype=float)
        self.q = self.q0.copy()
        self.target = self.q.copy()
        self.velocity = np.zeros(n)
        self.counts = {"commands": 0, "projected": 0, "rejected": 0, "snaps": 0}
        self.last_tip: np.ndarray | None = None
        self.last_problem = ""
        self.last_level = OK
        self.last_problem_time = -1e9

        self.shape = ShapePublisher(self, self.model, n_points, ground_truth=self.plant.tip_noise > 0)
        self.model.tip_pose(self.q)  # compile the model's kernels (numba) here, not in the first tick
        self.model.backbone(self.q, n_points)
        self.state_pub = self.create_publisher(JointState, "joint_states", 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(JointState, "joint_commands", self.on_command, 10)
        self.create_service(Trigger, "reset", self.on_reset)
        self.create_service(Trigger, "stop", self.on_stop)
        self._backbone_every = max(1, round(rate / backbone_rate))
        self._tick = 0
        self._last_tick = None  # the clock at the last tick (elapsed: the joints move for the time since it)
        self.create_timer(self.dt, self.on_tick)
        self.create_timer(1.0, self.publish_diagnostics)
        self.get_logger().info(
            f"simulating '{self.robot.name}' ({self.model.name}) at {rate:g} Hz, q0={np.round(self.q, 5).tolist()}")

    # --- inputs -----------------------------------------------------------------------------
    def on_command(self, msg: JointState) -> None:
        self.counts["commands"] += 1
        try:
            q = q_from_named(self.robot, msg.name, msg.position)
        except JointInputError as exc:
            self.counts["rejected"] += 1
            self._report(ERROR, f"joint_commands dropped: {exc}")
            return
        if not constraints.is_feasible(self.robot, q):
            qp = constraints.project(self.robot, q)
            self.counts["projected"] += 1
            self._report(WARN, "joint_commands infeasible (violates the joint constraints): projected onto "
                         f"the feasible set, {np.round(q, 5).tolist()} -> {np.round(qp, 5).tolist()}")
            q = qp
        self.target = q

    def on_reset(self, request, response):
        self.last_tip = None  # a reset is a jump on purpose
        self.q = self.q0.copy()
        self.target = self.q0.copy()
        self.velocity[:] = 0.0
        self.delay.clear()
        response.success = True
        response.message = "reset to the initial configuration"
        return response

    def on_stop(self, request, response):
        self.target = self.q.copy()
        self.velocity[:] = 0.0
        response.success = True
        response.message = "stopped at the current configuration"
        return response

    # --- outputs ----------------------------------------------------------------------------
    def on_tick(self) -> None:
        now = self.get_clock().now()
        self.q, self.velocity = step_toward(self.q, self.target, self.vmax, self.elapsed(now))
        stamp = now.to_msg()
        q, velocity, q_noise, tip_noise = self.delay.push(self.q, self.velocity, *self.sensor_noise())
        self.state_pub.publish(joint_state(self.robot, stamp, q + q_noise, velocity))
        self._tick += 1
        tip = self.shape.publish(q, stamp, backbone=(self._tick % self._backbone_every == 0),
                                 tip_noise=tip_noise if self.plant.tip_noise > 0 else None) - tip_noise
        if self.last_tip is not None and np.linalg.norm(tip - self.last_tip) > SNAP_JUMP:
            self.counts["snaps"] += 1
            self._report(WARN, f"the tubes snapped: the tip jumped {1e3 * np.linalg.norm(tip - self.last_tip):.1f} mm "
                         f"in one tick at q={np.round(q, 5).tolist()}")
        self.last_tip = tip

    def elapsed(self, now) -> float:
        """Seconds the joints move this tick: the time since the last tick, as a rig's motors run on while a
        loaded machine fires the timer late (at 45 Hz instead of 100 the simulated rig moved at 45 % of its
        joint speeds and lost the demo's paths), at most MAX_CATCH_UP periods (a longer stall is lost time:
        one tick's jump stays far under a snap's) and one period at the first tick; `motion:=period`: one
        period always."""
        last, self._last_tick = self._last_tick, now
        if last is None or self.motion == "period":
            return self.dt
        return min(max((now - last).nanoseconds * 1e-9, 0.0), MAX_CATCH_UP * self.dt)

    def sensor_noise(self) -> tuple[np.ndarray, np.ndarray]:
        """This tick's joint-reading and tip-sensor errors (zeros where the plant has none)."""
        nt = self.robot.n_tubes
        tr, rot = self.plant.translation_noise, self.plant.rotation_noise
        base = [rot, rot, rot, tr] if self.robot.has_base else []  # psi, phi, theta (rad), r (m)
        sd = np.array(base + [tr] * nt + [rot] * nt)
        q_noise = sd * self.rng.standard_normal(len(sd)) if sd.any() else np.zeros(len(sd))
        tip = self.plant.tip_noise * self.rng.standard_normal(3) if self.plant.tip_noise > 0 else np.zeros(3)
        return q_noise, tip

    def _report(self, level: int, text: str) -> None:
        self.last_problem = text
        self.last_level = level
        self.last_problem_time = time.monotonic()
        if level == ERROR:
            self.get_logger().error(text)
        else:
            self.get_logger().warning(text)
        self.publish_diagnostics()

    def publish_diagnostics(self) -> None:
        moving = bool(np.any(np.abs(self.target - self.q) > 1e-12))
        recent = time.monotonic() - self.last_problem_time < PROBLEM_HOLD_S
        st = status(f"{self.get_name()}: simulated robot", self.last_level if recent else OK,
                    self.last_problem if recent else ("moving" if moving else "idle"),
                    hardware_id=self.robot.name, model=self.model.name, perturb=self.plant.perturb,
                    tip_noise=self.plant.tip_noise, latency_ticks=self.plant.latency,
                    q=np.round(self.q, 6).tolist(), last_problem=self.last_problem, **self.counts)
        self.diag_pub.publish(diagnostic_array(self.get_clock().now().to_msg(), [st]))


def main(args=None) -> None:
    run_node(SimNode, args)


if __name__ == "__main__":
    main()
