"""Per-row stall counting: calls since a row's measured error last improved on its goal.

The refinement (`FeedbackDLSController`) and the hybrid (`HybridController`) both decide from it when a
row has stopped making progress: the first then solves fresh Jacobians (Newton, not the chord), the
second hands the row to the refinement or plans it. A goal that moves by more than `goal_jump` counts
as a new goal, and its count starts afresh.
"""

from __future__ import annotations

import numpy as np


class StallCounter:
    """Best measured error per row and calls since it improved, reset per row on a new goal."""

    def __init__(self, goal_jump: float = 0.0, tolerance: float = 1e-6):
        if goal_jump < 0.0 or tolerance < 0.0:
            raise ValueError(f"goal_jump and tolerance must be >= 0, got {goal_jump} and {tolerance}")
        self.goal_jump = goal_jump  # a goal moved by more than this (m) is a new goal
        self.tolerance = tolerance  # an error smaller than the best by more than this (m) is progress
        self.goal: np.ndarray | None = None
        self.best = np.zeros(0)
        self.since = np.zeros(0, dtype=np.int64)

    def tracks(self, goal: np.ndarray) -> bool:
        """Whether the counter holds rows of this batch (else the next `update` starts it afresh)."""
        return self.goal is not None and self.goal.shape == goal.shape

    def update(self, goal: np.ndarray, err: np.ndarray) -> np.ndarray:
        """Count one call with goals (N, 3) and measured errors (N,); returns the rows with a new goal."""
        if not self.tracks(goal):
            self.goal, self.best = goal.copy(), err.copy()
            self.since = np.zeros(len(err), dtype=np.int64)
        new = np.linalg.norm(goal - self.goal, axis=1) > self.goal_jump
        self.goal[new] = goal[new]
        better = new | (err < self.best - self.tolerance)
        self.best = np.where(better, err, self.best)
        self.since = np.where(better, 0, self.since + 1)
        return new

    def restart(self, rows: np.ndarray, err: np.ndarray) -> None:
        """Count the given rows afresh from their errors (N,) now, as if on a new goal."""
        self.since[rows], self.best[rows] = 0, err[rows]

    def reset(self) -> None:
        self.goal = None
        self.best = np.zeros(0)
        self.since = np.zeros(0, dtype=np.int64)
