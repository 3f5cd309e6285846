"""Commands only to stable equilibria: the snapping guard of every command source (issue 12, item 3).

Concentric tubes can snap: past a fold of their equilibrium branch the torsion releases and the tip
jumps (Gilbert, Hendrick and Webster, "Elastic stability of concentric tube robots: a stability
measure and design test", IEEE T-RO 32(1), 2016, doi:10.1109/TRO.2015.2500422). The Cosserat model
measures it (`kinematics.cosserat`: det > 0 stable, 0 at the fold). Before a command goes out, the
guard solves the commanded configuration on the branch the tubes are on (Newton from the last
accepted twist): if it would lose that branch or come within `margin` of the fold, the step is
shortened (halved, up to `tries` times) and, if no part of it is safe, the robot holds. Inside the
margin (e.g. where the robot started) a step is allowed if it raises the stability measure. Models
without elastic instability (constant curvature, dominant stiffness) pass every command.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ctr_description import Robot, constraints
from ctr_sim.kinematics import Cosserat

# A tip that moves more than this between two measurements (one control step within the thesis
# limits, or one simulator tick) snapped: no smooth constant-curvature step of the rig of at most
# 1 mm and 5° moves its tip more than 10.1 mm (max over 200k random corner steps), while a snap
# releases the stored torsion at once and moves it by centimetres (40-90 mm in the tests' cases).
SNAP_JUMP = 0.012  # m


@dataclass(frozen=True)
class GuardResult:
    """What the guard let through: command (2n,), the fraction of the requested step kept (1: all,
    0: held), the stability measure there (nan without a check), and why a step was cut ('' if not)."""

    command: np.ndarray
    fraction: float
    stability: float
    reason: str = ""

    @property
    def limited(self) -> bool:
        return self.fraction < 1.0


class StabilityGuard:
    """Keeps commands on stable equilibria with a margin (see the module docstring).

    robot: the description commands are checked on; margin: least stability measure a commanded
    configuration may have (>= 0; the measure is 1 for straight tubes); tries: halvings of a step.
    enabled=False passes everything (e.g. for a robot with torsionally rigid tubes).
    """

    def __init__(self, robot: Robot, margin: float = 0.1, tries: int = 4, enabled: bool = True):
        if not (np.isfinite(margin) and margin >= 0.0):
            raise ValueError(f"stability margin must be finite and >= 0, got {margin!r}")
        if tries < 0:
            raise ValueError(f"tries must be >= 0, got {tries!r}")
        # a base (seed 000's RCM) moves the tubes rigidly: only their own joints [beta, alpha] can snap
        self.nb = robot.n_base_joints
        self.model = Cosserat(robot.distal(), warm_start=False) if enabled else None
        self.margin = float(margin)
        self.tries = int(tries)
        self.reset()
        if self.model is not None:
            # compile the solver's kernels now (numba, tens of seconds on a fresh install), not in the
            # first control tick, where it would stall a node's executor
            home = constraints.project(robot, robot.home_configuration)[None]
            self.fractions(home, home)  # the very path a check takes (its first call compiles more)
            self.reset()

    def reset(self) -> None:
        """Forget the branches (e.g. after the robot was moved by something else): the next check is cold."""
        self.uz0: np.ndarray | None = None  # (N, n): the branch of each row's last accepted command
        self.last_stability = np.full(1, np.nan)
        self._known = np.zeros(1, dtype=bool)
        self.tip = np.zeros((1, 3))

    @property
    def stability(self) -> float:
        """The stability measure at the last accepted (single) command; nan before any."""
        return float(self.last_stability[0]) if len(self.last_stability) == 1 else float("nan")

    def adopt(self, q: np.ndarray) -> None:
        """The robot is at q (measured, e.g. after a stop): follow the equilibrium found there from now on."""
        self.reset()
        if self.model is not None:
            sol = self.model.solve(np.asarray(q, dtype=float)[None, self.nb:], n_points=None)
            if sol.converged[0]:
                self.uz0, self.last_stability, self._known = sol.uz0.copy(), sol.stability.copy(), np.ones(1, bool)
                self.tip = sol.position.copy()

    def check_path(self, q_from: np.ndarray, q_to: np.ndarray, max_translation: float = 1e-3,
                   max_rotation: float = np.radians(5.0)) -> GuardResult:
        """check() along the straight joint-space path of a set point the robot will move to (GUI sliders):
        in sub-steps of at most max_translation / max_rotation; stops at the last safe one."""
        q_from = np.asarray(q_from, dtype=float)
        q_to = np.asarray(q_to, dtype=float)
        n = (q_from.shape[-1] - self.nb) // 2
        limits = np.r_[np.full(self.nb, np.inf), np.full(n, max_translation), np.full(n, max_rotation)]
        span = np.abs(q_to - q_from) / limits
        k = max(int(np.ceil(span.max())), 1)
        q = q_from
        for i in range(1, k + 1):
            step = q_from + (i / k) * (q_to - q_from)
            res = self.check(q, step)
            if res.limited:
                total = float(np.max(np.abs(res.command - q_from)) / max(np.max(np.abs(q_to - q_from)), 1e-300))
                return GuardResult(res.command, min(total, 1.0), res.stability, res.reason)
            q = res.command
        return GuardResult(q_to.copy(), 1.0, self.stability)

    def check(self, q_from: np.ndarray, q_cmd: np.ndarray) -> GuardResult:
        """The command to send instead of q_cmd when moving from q_from (both feasible, (2n,))."""
        q_from = np.asarray(q_from, dtype=float)
        q_cmd = np.asarray(q_cmd, dtype=float)
        if self.model is None:
            return GuardResult(q_cmd, 1.0, float("nan"))
        fraction, stability, reason = self.fractions(q_from[None], q_cmd[None])
        return GuardResult(q_from + fraction[0] * (q_cmd - q_from), float(fraction[0]), float(stability[0]), reason[0])

    def fractions(self, q_from: np.ndarray, q_cmd: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """Batched check of N moves q_from -> q_cmd (N, 2n) with one branch per row: the fraction of each
        move that is safe (1, 1/2, ... or 0: hold), the stability measure there, and why a move was cut.

        The rows keep their branches between calls (a new N starts them afresh, cold)."""
        N = q_from.shape[0]
        n = self.model.n_tubes
        if self.uz0 is None or np.shape(self.uz0) != (N, n):
            self.uz0, self.last_stability = np.zeros((N, n)), np.full(N, np.nan)
            self._known, self.tip = np.zeros(N, dtype=bool), np.zeros((N, 3))
        cold = np.flatnonzero(~self._known)
        if cold.size:
            # a row seen for the first time: the tubes are at q_from on the equilibrium a cold solve finds
            # (continuation from the aligned tubes); Newton from a zero twist at q_cmd could land on another
            sol = self.model.solve(q_from[cold, self.nb:], n_points=None)
            known = cold[sol.converged]
            self.uz0[known], self.tip[known] = sol.uz0[sol.converged], sol.position[sol.converged]
            self.last_stability[known] = sol.stability[sol.converged]
            self._known[known] = True
        frac = np.ones(N)
        stab = np.array(self.last_stability, dtype=float, copy=True)
        reason = [""] * N
        pending = np.ones(N, dtype=bool)
        for _ in range(self.tries + 1):
            idx = np.flatnonzero(pending)
            if idx.size == 0:
                break
            q = q_from[idx] + frac[idx, None] * (q_cmd[idx] - q_from[idx])
            sol = self.model.solve(q[:, self.nb:], initial_guess=self.uz0[idx], n_points=None)
            # a branch that ends, or a tip that would jump (near a fold the branch is followed but the
            # tip moves by centimetres for a tiny step), is a snap
            jump = np.linalg.norm(sol.position - self.tip[idx], axis=-1) > SNAP_JUMP
            lost = self._known[idx] & (~sol.followed | jump)
            last = self.last_stability[idx]
            # within the margin a move is still allowed if it goes away from the fold
            safe = (sol.stability >= self.margin) | (np.isfinite(last) & (sol.stability > last))
            ok = sol.converged & safe & ~lost
            good = idx[ok]
            self.uz0[good], self.last_stability[good], stab[good] = sol.uz0[ok], sol.stability[ok], sol.stability[ok]
            self.tip[good] = sol.position[ok]
            self._known[good] = True
            pending[good] = False
            for k in np.flatnonzero(~ok):
                reason[idx[k]] = ("the tubes would snap (their equilibrium branch ends)" if lost[k] else
                                  f"stability {sol.stability[k]:.3g} below the margin {self.margin:g}"
                                  if sol.converged[k] else "no equilibrium found")
            frac[idx[~ok]] *= 0.5
        frac[pending] = 0.0  # no part of the move is safe: hold
        return frac, stab, reason
