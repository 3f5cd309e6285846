"""What a controller acts on and what bounds its commands, apart from any RL environment.

A controller is a function of (ControlState, kinematic model, ControlLimits) -> joint increments
Δq; evaluation fills the state from a simulated plant, the live tracker from measurements.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ctr_description import Robot


@dataclass(frozen=True)
class ControlState:
    """Batched over N: measured joints q (N, n_joints), tip (N, 3), goal (N, 3), its velocity, steps on it.

    n_joints is 2n, or 4 + 2n on an RCM base (its joints first, [DDPG-IK] eq. 4)."""

    q: np.ndarray
    tip: np.ndarray
    goal: np.ndarray
    goal_velocity: np.ndarray | None = None  # (N, 3) m/s; None: the goal stands still
    steps: np.ndarray | None = None  # (N,) control steps taken towards this goal; None: none yet

    @classmethod
    def single(cls, q: np.ndarray, tip: np.ndarray, goal: np.ndarray,
               goal_velocity: np.ndarray | None = None) -> ControlState:
        """A batch of one from one measured state."""
        f = lambda a: np.asarray(a, dtype=float)[None]  # noqa: E731
        return cls(f(q), f(tip), f(goal), None if goal_velocity is None else f(goal_velocity))

    def rows(self, which: np.ndarray) -> ControlState:
        """The state of some rows (a boolean mask or indices) only."""
        pick = lambda a: None if a is None else a[which]  # noqa: E731
        return ControlState(self.q[which], self.tip[which], self.goal[which], pick(self.goal_velocity),
                            pick(self.steps))

    @property
    def error(self) -> np.ndarray:
        """Goal minus measured tip (N, 3), metres."""
        return self.goal - self.tip

    def velocity(self) -> np.ndarray:
        """Goal velocity (N, 3), zeros when none was given."""
        return np.zeros_like(self.goal) if self.goal_velocity is None else self.goal_velocity

    def step_counts(self) -> np.ndarray:
        """Steps taken towards the goal (N,), zeros when none were given."""
        return np.zeros(len(self.q), dtype=np.int64) if self.steps is None else self.steps


@dataclass(frozen=True)
class ControlLimits:
    """What bounds a command: the robot's joint constraints and the per-step limits |Δq| (n_joints,)."""

    robot: Robot
    step: np.ndarray
