"""The bridge's decision logic, without ROS or serial: validate joint commands, plan board moves.

`BridgeCore` holds the interlock state (homed, armed, healthy) and the last target sent. Its
`command` turns one joint command (names + positions, SI) into at most one absolute move per
board, or a `CommandRejected` with the reason. Nothing infeasible is ever planned: every target
passes ``ctr_description.constraints.is_feasible``; since the feasible set of the translations
is a convex polytope (linear inequalities) and the rotations are independent, every point of the
straight-line move between two feasible targets is feasible too, whatever the two boards' timing.

Feeds: each board moves all its axes on one straight line (GRBL's G1). The board whose move takes
longer at its full path speed (GRBL's per-axis limits $110-$112 along the line) sets the duration
T = length / speed, and the other board's feed is lowered to its length / T, so both boards cruise
for the same time and finish together (to within their acceleration ramps). Speeds proportional to
the distances are also what keeps the two boards in step when a 50 Hz stream of small moves blends
in GRBL's planner; a rest-to-rest timing would starve the faster board.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ctr_description.constraints import is_feasible

from .grbl_protocol import (
    ProtocolError,
    RigMapping,
    format_move,
    path_limits,
    trapezoid_time,
)

MIN_FEED = 1.0  # units/min: GRBL's minimum feed rate


class CommandRejected(ValueError):
    """A joint command was refused; the message says why (it is logged and sent to diagnostics)."""


@dataclass(frozen=True)
class PlannedMove:
    """The lines one command produces (board -> G-code) and the move duration (s)."""

    q: np.ndarray
    lines: dict[str, str]
    duration: float


class BridgeCore:
    """Validation, interlocks and move planning for a calibrated robot (see module docstring)."""

    def __init__(self, robot) -> None:
        self.robot = robot
        self.mapping = RigMapping(robot)
        self.joint_names = list(robot.joint_names)
        self._index = {n: i for i, n in enumerate(self.joint_names)}
        self.homed = False
        self.armed = False
        self.healthy = True
        self.busy: str | None = None  # a stop/homing sequence in progress
        self.last_target: np.ndarray | None = None  # where the boards will end up (SI)
        self.rejected = 0
        self.last_rejection: str | None = None

    # ----------------------------------------------------------------- validation
    def validate(self, names: Sequence[str], positions: Sequence[float]) -> np.ndarray:
        """q in contract order from a JointState's names/positions (matched by name)."""
        names = list(names)
        positions = list(positions)
        if len(names) != len(positions):
            raise CommandRejected(f"{len(names)} joint names but {len(positions)} positions")
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise CommandRejected(f"duplicate joint names {dup}")
        unknown = [n for n in names if n not in self._index]
        if unknown:
            raise CommandRejected(f"unknown joint names {unknown} (expected {self.joint_names})")
        missing = [n for n in self.joint_names if n not in names]
        if missing:
            raise CommandRejected(f"missing joints {missing}: commands must give all {len(self.joint_names)}")
        q = np.empty(len(self.joint_names))
        for n, v in zip(names, positions, strict=True):
            try:
                q[self._index[n]] = float(v)
            except (TypeError, ValueError):
                raise CommandRejected(f"{n}: position {v!r} is not a number") from None
        if not np.all(np.isfinite(q)):
            bad = [self.joint_names[i] for i in np.flatnonzero(~np.isfinite(q))]
            raise CommandRejected(f"non-finite positions for {bad}")
        if not is_feasible(self.robot, q):
            shown = ", ".join(f"{v:.6g}" for v in q)
            raise CommandRejected(f"infeasible configuration q=[{shown}] (violates the joint constraints: "
                                  "ordering, exposed-length travel or rotation limits)")
        return q

    # ----------------------------------------------------------------- planning
    def plan(self, q: np.ndarray, q_from: np.ndarray) -> PlannedMove:
        """One absolute G1 per board whose axes change (all its axes), feeds synchronised."""
        per_board = {}
        for board in self.mapping.boards:
            joints = self.mapping.board_joints(board)
            target = self.mapping.to_machine(q, board)
            start = self.mapping.to_machine(q_from, board)
            delta = {a: target[a] - start[a] for a in target}
            if all(abs(delta[j.axis]) * j.steps_per_unit < 0.5 for j in joints):
                continue  # less than half a step on every axis: nothing to do
            length = math.sqrt(sum(v * v for v in delta.values()))
            vmax, amax = path_limits(delta, joints)
            per_board[board] = (target, length, vmax, amax)
        cruise = max((length / vmax for _, length, vmax, _ in per_board.values()), default=0.0)
        duration = max((trapezoid_time(length, length / cruise, amax) for _, length, _, amax in per_board.values()),
                       default=0.0)
        lines = {}
        for board, (target, length, vmax, _) in per_board.items():
            feed = max(MIN_FEED, min(vmax, length / cruise) * 60.0)
            # decimals keep the rounding below is_feasible's tolerance (1e-9 m / rad)
            decimals = 6 if all(j.index < self.robot.n_tubes for j in self.mapping.board_joints(board)) else 7
            try:
                lines[board] = format_move(target, feed, decimals)
            except ProtocolError as exc:
                raise CommandRejected(f"{board} board: {exc}") from None
            self._check_line(board, lines[board], q)
        return PlannedMove(q, lines, duration)

    def _check_line(self, board: str, line: str, q: np.ndarray) -> None:
        """Defence in depth: the line as GRBL will read it must decode to a feasible configuration."""
        axes = dict(re.findall(r"([XYZ])(-?[0-9.]+)", line))
        qd = np.array(q, dtype=float)
        for j in self.mapping.board_joints(board):
            qd[j.index] = j.to_joint(float(axes[j.axis]))
        if not is_feasible(self.robot, qd):
            raise CommandRejected(f"{board} board: '{line}' would decode outside the constraints")

    def interlock(self) -> str | None:
        """Why motion is not allowed now (None if it is)."""
        if self.busy:
            return f"busy: {self.busy}"
        if not self.healthy:
            return "unhealthy (alarm or lost connection): call 'home' to recover"
        if not self.homed:
            return "not homed: call 'home' first"
        if not self.armed:
            return "not armed: call 'arm' (SetBool true) first"
        return None

    def command(self, names: Sequence[str], positions: Sequence[float],
                measured: np.ndarray | None = None) -> PlannedMove:
        """Validate and plan a joint command; raises CommandRejected (counted) if refused."""
        try:
            why = self.interlock()
            if why:
                raise CommandRejected(why)
            q = self.validate(names, positions)
            start = self.last_target if self.last_target is not None else measured
            if start is None:
                raise CommandRejected("no measured position yet")
            move = self.plan(q, start)
        except CommandRejected as exc:
            self.rejected += 1
            self.last_rejection = str(exc)
            raise
        self.last_target = q
        return move

    def forget_target(self) -> None:
        """After a hold/flush the boards stop where they are: plan the next move from the measurement."""
        self.last_target = None
