"""The quickest move to a goal under per-step joint limits: the bound of the targeting protocol.

With |Δq_j| <= limit_j per step, the fewest steps from q0 to a configuration q are
ceil(max_j |q_j - q0_j| / limit_j) (every joint at full speed; joint-space constraints of a CTR
are convex, so the straight line between two feasible configurations stays feasible). A goal
*position* has a 3-D family of configurations; the quickest is the one nearest to q0 in this
scaled Chebyshev distance among those whose tip lies within the tolerance. `GoalConfigurations`
finds it from a dense sample of the feasible set (a k-d tree on the sampled tips), then polishes
the best candidates with a constrained local optimisation (SLSQP: min t subject to
|q_j - q0_j| <= t limit_j, |tip(q) - goal| <= tolerance, q feasible). Rotations are unbounded on
the rig, so their differences are taken modulo 2π.

`TimeToGo` turns the same table into a potential for reward shaping: the steps still to go from
each environment's configuration to its goal's sampled configurations.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize
from scipy.spatial import cKDTree

from ctr_description import Robot, constraints


def chebyshev_steps(q0: np.ndarray, q: np.ndarray, step_limits: np.ndarray,
                    n_tubes: int) -> tuple[np.ndarray, np.ndarray]:
    """(Δ, t): the shortest joint move from q0 to q (rotations modulo 2π, (..., 2n)) and its
    length in full-speed steps, max_j |Δ_j| / limit_j (..., ) (not rounded up)."""
    d = np.asarray(q, dtype=float) - q0
    d[..., n_tubes:] = (d[..., n_tubes:] + np.pi) % (2 * np.pi) - np.pi
    return d, np.max(np.abs(d) / step_limits, axis=-1)


class GoalConfigurations:
    """Feasible configurations of a robot indexed by their tip positions, to find the quickest one to a goal."""

    def __init__(self, robot: Robot, model, step_limits: np.ndarray, samples: int = 3_000_000,
                 seed: int = 0) -> None:
        if robot.n_joints != 2 * robot.n_tubes:
            raise ValueError(f"{robot.name}: the time-optimal bound covers tube joints only (no RCM base)")
        self.robot, self.model = robot, model
        self.step_limits = np.asarray(step_limits, dtype=float)
        self.q = constraints.sample(robot, samples, np.random.default_rng(seed))
        self.tree = cKDTree(model.tip_position(self.q))
        lo, hi, dmin, dmax = constraints.translation_bounds(robot)
        self._bounds = (robot.lengths, lo, hi, dmin, dmax)

    def quickest(self, q0: np.ndarray, goal: np.ndarray, tolerance: float = 1e-3, also: np.ndarray | None = None,
                 polish: int = 5, polish_above: float = 0.0) -> tuple[np.ndarray, float]:
        """(q*, t): the configuration with tip within `tolerance` of goal reached from q0 in the
        fewest full-speed steps t (not rounded), unwrapped so that q* - q0 is the move itself.

        also: extra candidate configurations (k, 2n) (the one a goal was drawn from); polish: how
        many of the best sampled candidates the local optimisation starts from, when t > polish_above.
        Returns (None, inf) when no candidate lies within the tolerance.
        """
        n = self.robot.n_tubes
        cand = self.q[self.tree.query_ball_point(goal, tolerance)]
        if also is not None:
            also = np.atleast_2d(also)
            near = np.linalg.norm(self.model.tip_position(also) - goal, axis=1) <= tolerance
            cand = np.vstack([cand, also[near]])
        if not len(cand):
            return None, np.inf
        d, t = chebyshev_steps(q0, cand, self.step_limits, n)
        order = np.argsort(t)
        best, bt = q0 + d[order[0]], float(t[order[0]])
        if bt > polish_above:
            for k in order[:polish]:
                q, tk = self._polish(q0, goal, q0 + d[k], tolerance)
                if tk < bt:
                    best, bt = q, tk
        return best, bt

    def _polish(self, q0: np.ndarray, goal: np.ndarray, start: np.ndarray,
                tolerance: float) -> tuple[np.ndarray, float]:
        """SLSQP from one candidate: min t s.t. |q - q0| <= t limits, |tip - goal| <= tolerance, q feasible."""
        n, lim, model = self.robot.n_tubes, self.step_limits, self.model
        lengths, lo, hi, dmin, dmax = self._bounds
        tol = 0.999 * tolerance

        def tip_gap(x):
            return (tol ** 2 - np.sum((model.tip_position(x[None, :2 * n])[0] - goal) ** 2)) * 1e6

        def speed(x):
            s = (x[:2 * n] - q0) / lim
            return np.r_[x[2 * n] - s, x[2 * n] + s]

        def chain(x):
            ell = lengths + x[:n]
            return np.r_[ell - lo, hi - ell, -np.diff(ell) - dmin, dmax + np.diff(ell)]

        x0 = np.r_[start, np.max(np.abs(start - q0) / lim)]
        res = minimize(lambda x: x[2 * n], x0, method="SLSQP", options={"maxiter": 200, "ftol": 1e-9},
                       constraints=[{"type": "ineq", "fun": f} for f in (tip_gap, speed, chain)])
        q = res.x[:2 * n]
        if (np.linalg.norm(model.tip_position(q[None])[0] - goal) <= tolerance
                and constraints.is_feasible(self.robot, q[None])[0]):
            return q, float(np.max(np.abs(q - q0) / lim))
        return start, np.inf


class TimeToGo:
    """Steps to go at full speed from each of N environments' joints to its goal: the fewest over the
    goal's sampled configurations (up to `max_candidates` nearest the goal within `radius`).

    A potential for shaping the sparse reward (Ng, Harada & Russell, "Policy invariance under reward
    transformations: theory and application to reward shaping", ICML 1999): the shaped reward
    r + γΦ(s') - Φ(s) with Φ = -w·steps has the same optimal policies, and pays on every step for the
    progress a step makes towards the quickest goal configuration, not only on arrival.
    """

    def __init__(self, configs: GoalConfigurations, n_envs: int, radius: float = 1e-3, max_candidates: int = 256):
        self.configs, self.radius, self.k = configs, float(radius), int(max_candidates)
        nj = configs.robot.n_joints
        self.candidates = np.zeros((n_envs, self.k, nj))
        self.count = np.zeros(n_envs, dtype=np.int64)

    def set_goals(self, idx: np.ndarray, goals: np.ndarray, also: np.ndarray | None = None) -> None:
        """New goals (k, 3) for environments idx; also: one known configuration per goal (k, n_joints)
        (the one it was drawn from, NaN where none), kept whatever its distance in the table."""
        cfg = self.configs
        _, nearest = cfg.tree.query(goals, k=self.k, distance_upper_bound=self.radius)
        for row, (i, near) in enumerate(zip(idx, np.atleast_2d(nearest), strict=True)):
            c = cfg.q[near[near < len(cfg.q)]]
            if also is not None and np.isfinite(also[row]).all():
                c = np.vstack([also[row][None], c])[: self.k]
            self.count[i] = len(c)
            if len(c):
                self.candidates[i, : len(c)] = c
                self.candidates[i, len(c):] = c[0]

    def __call__(self, q: np.ndarray) -> np.ndarray:
        """Steps to go (N,) from joints q (N, n_joints): 0 for an environment without candidates."""
        _, t = chebyshev_steps(q[:, None, :], self.candidates, self.configs.step_limits, self.configs.robot.n_tubes)
        return np.where(self.count > 0, t.min(axis=1), 0.0)
