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

A real rig's folds are not the nominal model's: with tube parameters 20 % off, a guard on the nominal
model let 26 snaps through in 200 targets. With `ensemble` K > 1 the guard checks every move on K
plants at once, the nominal one and K - 1 with precurvature, curved length and moduli scaled within
±`spread` (seeded, `ctr_sim.plant.perturbed_robot`), each on its own branch, and lets a move through
only where all of them stay off their folds: a robust check over the parameter uncertainty, at K
solves per check (batched).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ctr_description import Robot, constraints
from ctr_sim.kinematics import Cosserat
from ctr_sim.plant import perturbed_robot

# A tip that moves more than this between two measurements (one control step within the thesis
# limits, or one simulator tick) snapped: no smooth constant-curvature step of the rig of at most
# 1 mm and 5° moves its tip more than 10.1 mm (max over 200k random corner steps), while a snap
# releases the stored torsion at once and moves it by centimetres (40-90 mm in the tests' cases).
SNAP_JUMP = 0.012  # m


def ensemble_params(robot: Robot, members: int, spread: float = 0.2, seed: int = 0) -> dict[str, np.ndarray] | None:
    """Tube parameters (Cosserat.solve's keys, each (members, n)) of the nominal robot and members - 1
    plants with precurvature, curved length and moduli scaled within ±spread (seeds seed+1, ...);
    None for one member (the nominal model alone)."""
    if members <= 1:
        return None
    plants = [robot] + [perturbed_robot(robot, seed + k, spread) for k in range(1, members)]
    return {"Lc": np.array([p.curved_lengths for p in plants]), "kappa": np.array([p.precurvatures for p in plants]),
            "kb": np.array([p.bending_stiffnesses for p in plants]),
            "kt": np.array([p.torsional_stiffnesses for p in plants])}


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

    def __init__(self, robot: Robot, margin: float = 0.1, tries: int = 4, enabled: bool = True,
                 ensemble: int = 1, spread: float = 0.2, seed: int = 0):
        if not (np.isfinite(margin) and margin >= 0.0):
            raise ValueError(f"stability margin must be finite and >= 0, got {margin!r}")
        if tries < 0:
            raise ValueError(f"tries must be >= 0, got {tries!r}")
        if ensemble < 1:
            raise ValueError(f"ensemble must be >= 1 (1: the nominal model alone), got {ensemble!r}")
        if not 0.0 <= spread < 1.0:
            raise ValueError(f"spread must be in [0, 1), got {spread!r}")
        # a base (seed 000's RCM) moves the tubes rigidly: only their own joints [beta, alpha] can snap
        self.robot = robot
        self.nb = robot.n_base_joints
        tubes = robot.distal()
        self.model = Cosserat(tubes, warm_start=False) if enabled else None
        self.margin = float(margin)
        self.tries = int(tries)
        self.members = int(ensemble)
        self.spread = float(spread)
        self.seed = int(seed)
        self._params = ensemble_params(tubes, self.members, spread, seed)
        self.reset()
        if self.model is not None:
            # compile the solver's kernels now (numba, tens of seconds on a fresh install), not in the
            # first control tick, where it would stall a node's executor
            home = constraints.project(robot, robot.home_configuration)[None]
            self.fractions(home, home)  # the very path a check takes (its first call compiles more)
            self.reset()

    def reset(self) -> None:
        """Forget the branches (e.g. after the robot was moved by something else): the next check is cold."""
        self.uz0: np.ndarray | None = None  # (N x K, n): each row's and plant's branch at its last accepted command
        self.last_stability = np.full(self.members, np.nan)
        self._known = np.zeros(self.members, dtype=bool)
        self.tip = np.zeros((self.members, 3))

    @property
    def stability(self) -> float:
        """The stability measure at the last accepted (single) command, least over the ensemble; nan before any."""
        if len(self.last_stability) != self.members:
            return float("nan")
        return float(np.min(self.last_stability))

    def adopt(self, q: np.ndarray) -> None:
        """The robot is at q (measured, e.g. after a stop): follow the equilibrium found there from now on."""
        self.reset()
        if self.model is not None:
            q = np.asarray(q, dtype=float)[None]
            self._start(q, 1)
            self._cold(q)

    def rebased(self, robot: Robot, q: np.ndarray) -> StabilityGuard:
        """This guard's settings on other tubes (a recalibrated description), each row at q (N, 2n) on the
        branch nearest the one it is on here (Newton from its twist): a cold start could pick another."""
        new = StabilityGuard(robot, self.margin, self.tries, self.model is not None, self.members, self.spread,
                             self.seed)
        q = np.atleast_2d(np.asarray(q, dtype=float))
        N = len(q)
        if new.model is None or self.uz0 is None or len(self.uz0) != N * self.members:
            return new
        new._start(q, N)
        rows = np.flatnonzero(self._known)
        if rows.size:
            sol = new._solve(q[rows // self.members], rows, self.uz0[rows])
            ok = rows[sol.converged]
            c = sol.converged
            new.uz0[ok], new.tip[ok], new.last_stability[ok] = sol.uz0[c], sol.position[c], sol.stability[c]
            new._known[ok] = True
        return new

    def _solve(self, q: np.ndarray, rows: np.ndarray, guess: np.ndarray | None):
        """Solve the tubes' configurations q (m, 2n + base) for ensemble rows `rows` (m,) (row = N index x K
        + member), from the twists `guess` (None: cold)."""
        params = None
        if self._params is not None:
            member = rows % self.members
            params = {k: v[member] for k, v in self._params.items()}
        return self.model.solve(q[:, self.nb:], initial_guess=guess, n_points=None, params=params)

    def _start(self, q_from: np.ndarray, N: int) -> None:
        """Fresh state for N rows (a new batch size starts them afresh, cold)."""
        rows = N * self.members
        n = self.model.n_tubes
        self.uz0, self.last_stability = np.zeros((rows, n)), np.full(rows, np.nan)
        self._known, self.tip = np.zeros(rows, dtype=bool), np.zeros((rows, 3))

    def _cold(self, q_from: np.ndarray) -> None:
        """Rows seen for the first time: the tubes are at q_from on the equilibrium a cold solve finds
        (continuation from the aligned tubes); Newton from a zero twist at a command could land on another."""
        cold = np.flatnonzero(~self._known)
        if cold.size == 0:
            return
        sol = self._solve(q_from[cold // self.members], cold, None)
        c = sol.converged
        known = cold[c]
        self.uz0[known], self.tip[known], self.last_stability[known] = sol.uz0[c], sol.position[c], sol.stability[c]
        self._known[known] = True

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

    def slide(self, q_from: np.ndarray, q_cmd: np.ndarray, which: np.ndarray | None = None,
              max_translation: float = 1e-3, max_rotation: float = np.radians(5.0)) -> np.ndarray:
        """q_cmd (N, 2n) with the part of each move that lowers the stability measure taken out, and a
        tenth more (away from the fold), no longer than asked (in the units below) and within the joint
        constraints: a move for a row the guard holds at its margin (a controller that asks for the same
        step again would be held for good), to be checked like any other. The measure's gradient is
        taken at q_from on the row's branch (its last accepted command; the ensemble member nearest its
        fold), by forward differences, in units of max_translation / max_rotation. Rows not in `which`
        (N,) bool, or without a branch, are returned as given. Changes no branch."""
        q_from = np.atleast_2d(np.asarray(q_from, dtype=float))
        out = np.atleast_2d(np.asarray(q_cmd, dtype=float)).copy()
        N, K = q_from.shape[0], self.members
        if self.model is None or self.uz0 is None or len(self.uz0) != N * K:
            return out
        want = np.ones(N, dtype=bool) if which is None else np.asarray(which, dtype=bool)
        idx = np.flatnonzero(want & self._known.reshape(N, K).all(axis=1))
        if idx.size == 0:
            return out
        n = self.model.n_tubes
        scale = np.r_[np.full(n, max_translation), np.full(n, max_rotation)]
        h = 2e-3 * scale  # near a fold the branch ends within a tenth of a step: difference well inside it
        m, J = idx.size, 2 * n
        probe = np.repeat(q_from[idx], J, axis=0).reshape(m, J, -1)
        probe[:, np.arange(J), self.nb + np.arange(J)] += h
        rows = (idx[:, None, None] * K + np.arange(K)[None, None]).repeat(J, axis=1)  # (m, J, K)
        sol = self._solve(np.repeat(probe.reshape(m * J, -1), K, axis=0), rows.ravel(), self.uz0[rows.ravel()])
        s0 = self.last_stability.reshape(N, K)[idx]
        k = np.argmin(s0, axis=1)
        s1 = sol.stability.reshape(m, J, K)[np.arange(m), :, k]
        fine = (sol.converged & sol.followed).reshape(m, J, K).all(axis=(1, 2))
        g = (s1 - s0[np.arange(m), k][:, None]) / h * scale  # per unit of scaled move
        d = (out[idx] - q_from[idx])[:, self.nb:] / scale
        dot = np.einsum("ij,ij->i", g, d)
        gg = np.maximum(np.einsum("ij,ij->i", g, g), 1e-300)
        cut = np.where(fine & (dot < 0.0), 1.1 * dot / gg, 0.0)
        asked = np.max(np.abs(d), axis=1)
        d = d - cut[:, None] * g
        d *= np.minimum(1.0, asked / np.maximum(np.max(np.abs(d), axis=1), 1e-300))[:, None]  # no longer than asked
        out[idx, self.nb:] = q_from[idx, self.nb:] + d * scale
        out[idx[~fine]] = q_from[idx[~fine]]
        return constraints.project(self.robot, out)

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
        N, K = q_from.shape[0], self.members
        if self.uz0 is None or len(self.uz0) != N * K:
            self._start(q_from, N)
        self._cold(q_from)
        frac = np.ones(N)
        last_row = self.last_stability.reshape(N, K)
        stab = np.min(last_row, axis=1) if K > 1 else last_row[:, 0].copy()
        reason = [""] * N
        pending = np.ones(N, dtype=bool)
        for _ in range(self.tries + 1):
            idx = np.flatnonzero(pending)
            if idx.size == 0:
                break
            q = q_from[idx] + frac[idx, None] * (q_cmd[idx] - q_from[idx])
            rows = (idx[:, None] * K + np.arange(K)[None]).ravel()  # every member of every pending row
            sol = self._solve(np.repeat(q, K, axis=0), rows, self.uz0[rows])
            # a branch that ends, or a tip that would jump (near a fold the branch is followed but the
            # tip moves by centimetres for a tiny step), is a snap
            jump = np.linalg.norm(sol.position - self.tip[rows], axis=-1) > SNAP_JUMP
            lost = self._known[rows] & (~sol.followed | jump)
            last = self.last_stability[rows]
            # within the margin a move is still allowed if it goes away from the fold
            safe = (sol.stability >= self.margin) | (np.isfinite(last) & (sol.stability > last))
            ok_member = (sol.converged & safe & ~lost).reshape(-1, K)
            ok = ok_member.all(axis=1)  # every plant of the ensemble stays off its folds
            good = idx[ok]
            good_rows = (good[:, None] * K + np.arange(K)[None]).ravel()
            sel = np.repeat(ok, K)
            self.uz0[good_rows], self.last_stability[good_rows] = sol.uz0[sel], sol.stability[sel]
            self.tip[good_rows] = sol.position[sel]
            self._known[good_rows] = True
            stab[good] = np.min(sol.stability[sel].reshape(-1, K), axis=1)
            pending[good] = False
            lost_row = lost.reshape(-1, K).any(axis=1)
            conv_row = sol.converged.reshape(-1, K).all(axis=1)
            least = np.min(sol.stability.reshape(-1, K), axis=1)
            for k in np.flatnonzero(~ok):
                who = "" if K == 1 else f" (on {K - int(ok_member[k].sum())} of {K} plants)"
                reason[idx[k]] = ("the tubes would snap (their equilibrium branch ends)" + who if lost_row[k] else
                                  f"stability {least[k]:.3g} below the margin {self.margin:g}" + who
                                  if conv_row[k] else "no equilibrium found")
            frac[idx[~ok]] *= 0.5
        frac[pending] = 0.0  # no part of the move is safe: hold
        return frac, stab, reason
