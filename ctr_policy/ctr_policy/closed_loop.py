"""Closed-loop target tracking with any controller: one command per tick, or a model roll-out (no ROS).

A `Tracker` turns (measured q, measured tip, target) into the next feasible joint command:
- closed_loop: the controller acts on the measurements every tick (the thesis' use of the policy);
- hybrid: the same, with constrained damped least squares taking over near the target;
- model_ik: the controller is rolled out on the internal kinematic model until it converges,
  and the final configuration is the command (the robot then moves there at its own speed).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ctr_description.constraints import is_feasible, project

from .controllers import Controller, DLSController, HybridController, PolicyController
from .protocols import make_core

MODES = ("closed_loop", "model_ik", "hybrid")


def make_tracker_controller(policy: str, mode: str) -> Controller:
    """The controller behind a mode: `policy` is a training folder, 'shipped' or 'dls' (model-based only)."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if policy == "dls":
        return DLSController()
    pol = PolicyController.from_dir(None if policy in ("", "shipped") else policy)
    return HybridController(pol) if mode in ("hybrid", "model_ik") else pol


@dataclass
class StepResult:
    command: np.ndarray  # feasible q to send
    error: float  # |target - measured tip| before the step (m)
    compute_s: float  # controller time: observation, network, action scaling (model_ik: the whole roll-out)


class Tracker:
    """Holds a one-environment ReachCore whose state is overwritten by measurements each tick."""

    def __init__(self, controller: Controller, mode: str = "closed_loop", model_ik_steps: int = 200,
                 model_ik_tolerance: float = 5e-5, robot: str | None = None, model: str | None = None):
        """robot: used by controllers without a training config (dls); a policy keeps its training robot.
        model: the internal kinematic model (DLS Jacobians, model_ik roll-outs), default as trained."""
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        self.controller = controller
        self.mode = mode
        env = {k: v for k, v in (("robot", robot), ("model", model)) if v}
        self.core = make_core(controller, 1, seed=0, env=env or None, max_steps=model_ik_steps)
        self.robot = self.core.robot
        self.model_ik_steps = model_ik_steps
        self.model_ik_tolerance = model_ik_tolerance
        from .fast_inference import FastPolicy

        self.fast = FastPolicy.build(controller, self.core)  # compiled one-state path where supported
        if self.fast is not None:  # compile/load it now, not on the first control tick
            q0 = project(self.robot, self.robot.home_configuration)
            tip0 = self.core.forward(q0[None])[0]
            self.fast.delta(q0, tip0, tip0 + 1e-3)

    def _load(self, q: np.ndarray, tip: np.ndarray, goal: np.ndarray) -> None:
        c = self.core
        c.q[0] = q
        c.q_meas[0] = q
        c.tip[0] = tip
        c.tip_meas[0] = tip
        c.goal[0] = goal

    def _delta(self) -> np.ndarray:
        dq = self.controller.delta(self.core)[0]
        return dq

    def step(self, q_meas: np.ndarray, tip_meas: np.ndarray, goal: np.ndarray) -> StepResult:
        """Next command from the measurements (closed_loop / hybrid), or the model roll-out (model_ik)."""
        q_meas = np.asarray(q_meas, dtype=float)
        err = float(np.linalg.norm(goal - tip_meas))
        if self.mode == "model_ik":
            t0 = time.perf_counter()
            cmd = self.solve(q_meas, goal)
            dt = time.perf_counter() - t0
        elif self.fast is not None:
            t0 = time.perf_counter()
            cmd = q_meas + self.fast.delta(q_meas, tip_meas, goal)
            dt = time.perf_counter() - t0
        else:
            self._load(q_meas, tip_meas, goal)
            t0 = time.perf_counter()
            cmd = q_meas + self._delta()
            dt = time.perf_counter() - t0
        cmd = project(self.robot, cmd)
        if not is_feasible(self.robot, cmd):  # projection guarantees this; never send otherwise
            raise RuntimeError(f"projected command {cmd.tolist()} is infeasible")
        return StepResult(cmd, err, dt)

    def solve(self, q_start: np.ndarray, goal: np.ndarray, tip_start: np.ndarray | None = None) -> np.ndarray:
        """Roll the controller out on the internal model from q_start until within tolerance; final q."""
        c = self.core
        q = project(self.robot, np.asarray(q_start, dtype=float))
        tip = c.forward(q[None])[0] if tip_start is None else np.asarray(tip_start, dtype=float)
        for _ in range(self.model_ik_steps):
            if np.linalg.norm(goal - tip) < self.model_ik_tolerance:
                break
            self._load(q, tip, goal)
            q = project(self.robot, q + self._delta())
            tip = c.forward(q[None])[0]
        return q
