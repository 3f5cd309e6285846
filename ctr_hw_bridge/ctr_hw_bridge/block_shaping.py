"""How a 100 Hz stream of board targets becomes G1 blocks that GRBL's planner keeps at speed.

A controller that commands the measured joints plus its step every 10 ms hands a board a target
that moves a tenth of a millimetre per command and jitters across its path (the steps follow a
noisy tracker). Sent as one G1 block each, those targets make blocks a few hundredths of a
millimetre long whose directions turn by tens of degrees, and GRBL slows to its junction speed
at every corner: with junction deviation ``$11`` = 0.01 mm and ``$120`` = 50 mm/s², a 30° turn
allows 3.8 mm/s of the board's 10 and a 60° turn 1.8 mm/s (S. K. Jeon et al., Grbl 1.1h,
``grbl/planner.c``, ``plan_buffer_line``: junction deviation; https://github.com/gnea/grbl).
`bench/grbl_stream_speed.py` measures the crawl: 1.03 mm/s at σ 0.05 mm jitter, 0.63 at 0.2.

`BlockShaper` is the rule the board client applies before streaming. A target goes out at once
when nothing is queued (the planner starts from rest, so no junction is at stake), when it
turns the queued path by less than ``max_turn``, or when it jumped farther than the board moves
in one ``window`` (a new goal, not jitter). Otherwise targets gather for at most ``window``
seconds and their mean goes out. A mean of targets is a convex combination of validated
configurations, so it is feasible too (the rig's translations form a convex polytope, the
rotations a box); it is checked again as every line is. When the stream stops, the last target
itself goes out after one window, so the board always ends exactly where it was last told.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np


@dataclass
class ShaperStats:
    """Counts of what the shaper did with the targets it was given."""

    submitted: int = 0
    sent_straight: int = 0  # went out at once: rest, a small turn or a jump
    merged: int = 0  # gathered into a mean


class BlockShaper:
    """Coalesce board targets (`bridge.BoardTarget`) whose blocks would turn sharply (module doc).

    ``window`` (s): longest a target waits in a mean; 0 sends every target as it comes (GRBL sees
    the raw stream). ``max_turn`` (rad): largest turn of the queued path sent without waiting.
    ``jump``: a target farther than this (board units, Euclidean over the board's axes) from the
    previous one goes out at once; None means the board's travel in one window at its feed.
    """

    def __init__(self, window: float = 0.1, max_turn: float = 0.1, jump: float | None = None) -> None:
        if not (math.isfinite(window) and window >= 0.0):
            raise ValueError(f"window must be a finite number of seconds >= 0, got {window!r}")
        if not (math.isfinite(max_turn) and 0.0 <= max_turn <= math.pi):
            raise ValueError(f"max_turn must be in [0, pi] rad, got {max_turn!r}")
        if jump is not None and not (math.isfinite(jump) and jump > 0.0):
            raise ValueError(f"jump must be a positive distance or None, got {jump!r}")
        self.window = float(window)
        self.cos_turn = math.cos(max_turn)
        self.jump = jump
        self.stats = ShaperStats()
        self.clear()

    def clear(self) -> None:
        """Forget every target and the queued direction (a hold, a reset, homing)."""
        self._pending: list = []
        self._latest = None
        self._goal_is_latest = True
        self._since = 0.0  # when the oldest pending target came, or the last block went out
        self._jump_pending = False
        self._direction: np.ndarray | None = None  # unit direction of the last block sent

    @property
    def pending(self) -> bool:
        """A target is held back, or the last one has not gone out yet."""
        return bool(self._pending) or not self._goal_is_latest

    def submit(self, target, now: float) -> None:
        """A new target from the bridge (it replaces the goal once it or a mean with it goes out)."""
        self.stats.submitted += 1
        if self._latest is not None and self._jumped(self._latest, target):
            self._pending = []  # a new goal: what gathered before it no longer matters
            self._jump_pending = True
        if not self._pending:
            self._since = now
        self._pending.append(target)
        self._latest = target
        self._goal_is_latest = False

    def _jumped(self, a, b) -> bool:
        limit = self.jump if self.jump is not None else b.feed / 60.0 * self.window
        d = math.sqrt(sum((b.axes[k] - a.axes[k]) ** 2 for k in b.axes))
        return d > limit

    def goal(self, start: dict[str, float] | None, queued: float, now: float):
        """The target to stream towards now, or None to keep the current one.

        ``start``: where the motion sent so far ends (board axes), ``queued``: seconds of motion
        still on the board.
        """
        if not self.pending:
            return None
        if not self._pending:  # nothing new since the last mean: finish on the last target
            if now - self._since >= self.window:
                return self._emit(self._latest, start, now, merged=False)
            return None
        latest = self._pending[-1]
        if self.window == 0.0 or start is None or queued <= 0.0 or self._jump_pending:
            return self._emit(latest, start, now, merged=False)
        mean = self._mean(self._pending)
        if self._turn_ok(start, mean) or now - self._since >= self.window:
            return self._emit(mean, start, now, merged=len(self._pending) > 1)
        return None

    def _turn_ok(self, start: dict[str, float], target) -> bool:
        d = np.array([target.axes[k] - start[k] for k in target.axes])
        n = float(np.linalg.norm(d))
        if self._direction is None or n == 0.0 or len(d) != len(self._direction):
            return True
        return float(d @ self._direction) / n >= self.cos_turn

    def _mean(self, targets: list):
        last = targets[-1]
        if len(targets) == 1:
            return last
        axes = {k: float(np.mean([t.axes[k] for t in targets])) for k in last.axes}
        q = np.mean([t.q for t in targets], axis=0)
        return replace(last, axes=axes, q=q)

    def _emit(self, target, start: dict[str, float] | None, now: float, merged: bool):
        if merged:
            self.stats.merged += len(self._pending)
        else:
            self.stats.sent_straight += max(1, len(self._pending))
        self._goal_is_latest = target is self._latest
        self._pending = []
        self._jump_pending = False
        self._since = now
        if start is not None:
            d = np.array([target.axes[k] - start[k] for k in target.axes])
            n = float(np.linalg.norm(d))
            if n > 0.0:
                self._direction = d / n
        return target
