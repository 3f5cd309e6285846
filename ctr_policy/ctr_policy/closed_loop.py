"""Closed-loop target tracking with any controller: one command per tick, or a model roll-out (no ROS).

A `Tracker` turns (measured q, measured tip, target) into the next feasible joint command:
- closed_loop: the controller acts on the measurements every tick (the [Thesis]'s use of the policy);
- hybrid: the same, with constrained damped least squares on the measured tip (its Jacobian
  corrected online from the observed motion) taking over near the target;
- model_ik: the controller is rolled out on the internal kinematic model until it converges,
  and the final configuration is the command (the robot then moves there at its own speed).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ctr_description.constraints import is_feasible, project

from .control_state import ControlState
from .controllers import (
    Controller,
    FeedbackDLSController,
    HybridController,
    PolicyController,
    control_setup,
    controller_config,
    shipped_policy,
)

MODES = ("closed_loop", "model_ik", "hybrid")


def default_mode(model: str | None) -> str:
    """The mode `auto` means for a controller's kinematic model: on the Cosserat model (the rig's exact
    mechanics, where the tubes snap) the hybrid, whose plans keep off the folds; else closed_loop."""
    return "hybrid" if model == "cosserat" else "closed_loop"


def make_tracker_controller(policy: str, mode: str, robot: str | None = None, model: str | None = None) -> Controller:
    """The controller behind a mode: `policy` is a training folder, 'shipped' (the shipped policy of `robot`
    and `model`, controllers.shipped_policy) or 'dls' (no learning: DLS on the measured tip with an
    online-corrected Jacobian)."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if policy == "dls":
        return FeedbackDLSController()
    pol = PolicyController.from_dir(shipped_policy(robot, model) if policy in ("", "shipped") else policy)
    return HybridController(pol) if mode in ("hybrid", "model_ik") else pol


@dataclass
class StepResult:
    command: np.ndarray  # feasible q to send
    error: float  # |target - measured tip| before the step (m)
    compute_s: float  # controller time: observation, network, action scaling (model_ik: the whole roll-out)


class Tracker:
    """Turns measurements into commands with a controller, its kinematic model and limits (no environment)."""

    def __init__(self, controller: Controller, mode: str = "closed_loop", model_ik_steps: int = 200,
                 model_ik_tolerance: float = 5e-5, robot: str | None = None, model: str | None = None,
                 period: float = 0.01):
        """robot: used by controllers without a training config (dls); a policy keeps its training robot.
        model: the internal kinematic model (DLS Jacobians, model_ik roll-outs), default as trained.
        period: control period (s) that turns consecutive targets into the goal velocity."""
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        self.controller = controller
        self.mode = mode
        self.robot, self.model, self.limits = control_setup(controller_config(controller, robot, model))
        self.model_ik_steps = model_ik_steps
        self.model_ik_tolerance = model_ik_tolerance
        self.period = period
        self.last_goal: np.ndarray | None = None
        from .fast_inference import FastPolicy

        self.fast = FastPolicy.build(controller, self.limits)  # compiled one-state path where supported
        if self.fast is not None:  # compile/load it now, not on the first control tick
            q0 = project(self.robot, self.robot.home_configuration)
            tip0 = self.model.tip_position(q0)
            self.fast.delta(q0, tip0, tip0 + 1e-3)

    def controller_delta(self, q: np.ndarray, tip: np.ndarray, goal: np.ndarray,
                         goal_velocity: np.ndarray | None = None) -> np.ndarray:
        """The controller's joint increment (2n,) for one state, by its general (batched) path."""
        state = ControlState.single(q, tip, goal, goal_velocity)
        return self.controller.delta(state, self.model, self.limits)[0]

    def goal_velocity(self, goal: np.ndarray) -> np.ndarray:
        """Velocity of the goal from the previous step's (m/s); zero for the first."""
        v = np.zeros(3) if self.last_goal is None else (goal - self.last_goal) / self.period
        self.last_goal = np.array(goal, dtype=float)
        return v

    def step(self, q_meas: np.ndarray, tip_meas: np.ndarray, goal: np.ndarray) -> StepResult:
        """Next command from the measurements (closed_loop / hybrid), or the model roll-out (model_ik)."""
        q_meas = np.asarray(q_meas, dtype=float)
        goal = np.asarray(goal, dtype=float)
        err = float(np.linalg.norm(goal - tip_meas))
        velocity = self.goal_velocity(goal)
        t0 = time.perf_counter()
        if self.mode == "model_ik":
            cmd = self.solve(q_meas, goal)
        elif self.fast is not None:
            cmd = q_meas + self.fast.delta(q_meas, tip_meas, goal)
        else:
            cmd = q_meas + self.controller_delta(q_meas, tip_meas, goal, velocity)
        dt = time.perf_counter() - t0
        cmd = project(self.robot, cmd)
        if not is_feasible(self.robot, cmd):  # projection guarantees this; never send otherwise
            raise RuntimeError(f"projected command {cmd.tolist()} is infeasible")
        return StepResult(cmd, err, dt)

    def solve(self, q_start: np.ndarray, goal: np.ndarray, tip_start: np.ndarray | None = None) -> np.ndarray:
        """Roll the controller out on the internal model from q_start until within tolerance; final q."""
        self.controller.reset()  # what it learnt of the plant says nothing of the model
        q = project(self.robot, np.asarray(q_start, dtype=float))
        tip = self.model.tip_position(q) if tip_start is None else np.asarray(tip_start, dtype=float)
        for _ in range(self.model_ik_steps):
            if np.linalg.norm(goal - tip) < self.model_ik_tolerance:
                break
            q = project(self.robot, q + self.controller_delta(q, tip, goal))
            tip = self.model.tip_position(q)
        return q
