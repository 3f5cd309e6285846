"""When the policy node commands: a new target at once, a standing one on the timer, never faster than the rate.

A target stream as fast as the rate (a path, a haptic device at 100 Hz) is answered target by target,
so the target-to-command latency is the controller's time, not the phase between the stream and the
node's timer; a target that stands still (reaching it, holding it) is refined on the timer. Two
commanding ticks never start less than `min_spacing` periods apart, however fast targets arrive.
Times are seconds of one monotonic clock; plain Python, so the rules are tested without rclpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass
class CommandPacing:
    """Decides, for each new target and each timer tick, whether the node ticks now."""

    period: float  # 1 / rate (s)
    min_spacing: float = 0.9  # least time between the starts of two commanding ticks, in periods
    # a target stands still once no new one came for this many periods: a stream at the rate, taken a
    # little late by a busy executor, is not mistaken for a standing target (whose timer tick would then
    # make the next target wait out the spacing)
    standing_after: float = 1.5
    _last_tick: float = field(default=-math.inf, repr=False)
    _last_target: float = field(default=-math.inf, repr=False)
    _pending: bool = field(default=False, repr=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.period) and self.period > 0.0):
            raise ValueError(f"period must be a finite number > 0, got {self.period}")
        if not 0.0 < self.min_spacing <= 1.0:
            raise ValueError(f"min_spacing must be in (0, 1], got {self.min_spacing}")
        if not self.standing_after >= 1.0:
            raise ValueError(f"standing_after must be >= 1 period, got {self.standing_after}")

    def new_target(self, now: float) -> float:
        """A new target arrived: how long to wait before answering it (0: now). The node answers a
        deferred target when that wait is over (a one-shot timer), not at its next periodic tick: a
        target stream at the rate that met the periodic timer's phase would otherwise wait a period
        for every target."""
        self._last_target = now
        self._pending = True
        return self.wait(now)

    def timer(self, now: float) -> bool:
        """The periodic timer fired: True if it is to tick, for a target not answered yet, or for one that
        stands still (no new target for `standing_after` periods: the stream stopped, or is slower than the
        rate). While targets stream at the rate each is answered as it comes, and the timer keeps out of
        the way."""
        standing = now - self._last_target >= self.standing_after * self.period
        return (self._pending or standing) and self.wait(now) == 0.0

    def due(self, now: float) -> bool:
        """The one-shot timer of a deferred target fired: True if the target is still to be answered now."""
        return self._pending and self.wait(now) == 0.0

    def wait(self, now: float) -> float:
        """Seconds until a tick keeps the least spacing from the last commanding one (0: it may start now)."""
        return max(0.0, self._last_tick + self.min_spacing * self.period - now)

    def commanded(self, tick_start: float) -> None:
        """A command went out from the tick that started at tick_start."""
        self._last_tick = tick_start
        self._pending = False
