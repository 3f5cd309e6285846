"""Joint-space goals by multi-start inverse kinematics on the model: the way out of a local minimum.

A controller that follows the tip error (a policy, damped least squares) can stall where the error
no longer falls: a bounded joint pressed against its limit (an RCM base's roll at ±π, whose goal
lies the long way round), or a fold of the tip map. `plan_joint_goals` solves the inverse
kinematics on the internal model from several starts at once — the current configuration and
seeded samples of the feasible set, the held joints kept — with constrained damped least squares
(Gauss-Newton, projected onto the joint constraints every iteration), and keeps, per row, the
solution within `tolerance` that the robot reaches in the fewest control steps (its largest joint
move in per-step limits). Moving towards that configuration in joint space (straight, inside the
joint box) avoids the local minimum; the feedback refinement then finishes on the measured tip.
"""

from __future__ import annotations

import numpy as np

from ctr_description.constraints import project, sample


def plan_joint_goals(model, robot, q: np.ndarray, goal: np.ndarray, step: np.ndarray, active: np.ndarray,
                     seeds: int = 32, iterations: int = 60, tolerance: float = 1e-4, damping: float = 1e-4,
                     rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint goals (N, n_joints) for tips `goal` (N, 3) from configurations q (N, n_joints).

    step: per-step limits (n_joints,) that scale the joints alike and count the steps; active: which
    joints may move (n_joints,) bool. Returns (q_goal, model error (N,) m, steps to get there (N,));
    rows with no start within tolerance keep the best solution found (its error says so).
    """
    from .controllers import numerical_jacobian

    q = np.atleast_2d(np.asarray(q, dtype=float))
    goal = np.atleast_2d(np.asarray(goal, dtype=float))
    n, nj = q.shape
    rng = np.random.default_rng(0) if rng is None else rng
    starts = np.repeat(q[:, None, :], seeds, axis=1)  # (N, K, nj): the current q, then samples
    if seeds > 1:
        drawn = sample(robot, n * (seeds - 1), rng).reshape(n, seeds - 1, nj)
        starts[:, 1:, active] = drawn[..., active]
    x = starts.reshape(-1, nj)
    g = np.repeat(goal, seeds, axis=0)
    S = np.asarray(step, dtype=float)
    mask = np.asarray(active, dtype=bool)
    for _ in range(iterations):
        e = g - model.tip_position(x)
        J = numerical_jacobian(model, x) * (S * mask)[None, None, :]
        JJt = J @ J.transpose(0, 2, 1) + damping**2 * np.eye(3)[None]
        a = (J.transpose(0, 2, 1) @ np.linalg.solve(JJt, e[..., None]))[..., 0]
        x = project(robot, x + a * S)
    err = np.linalg.norm(g - model.tip_position(x), axis=1).reshape(n, seeds)
    x = x.reshape(n, seeds, nj)
    steps = np.max(np.abs(x - q[:, None, :]) / S[None, None, :], axis=2)  # control steps to move there
    cost = np.where(err <= tolerance, steps, np.inf)
    best = np.where(np.isfinite(cost).any(axis=1), np.argmin(cost, axis=1), np.argmin(err, axis=1))
    rows = np.arange(n)
    return x[rows, best], err[rows, best], steps[rows, best]


def toward(q: np.ndarray, q_goal: np.ndarray, step: np.ndarray) -> np.ndarray:
    """The increment (N, n_joints) of a straight joint-space move to q_goal in at most one step's limits."""
    d = np.asarray(q_goal, dtype=float) - np.asarray(q, dtype=float)
    k = np.max(np.abs(d) / np.asarray(step, dtype=float)[None], axis=1, keepdims=True)
    return d / np.maximum(k, 1.0)
