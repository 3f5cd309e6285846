"""Goal-tolerance curricula δ(t) of [Thesis] eq. 3.6-3.7 / [Curriculum], driven by total training steps."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

KINDS = ("constant", "linear", "exponential")


def constant(t: np.ndarray | float, initial: float) -> np.ndarray:
    """δ(t) = δ(0): no curriculum."""
    return np.full(np.shape(t), float(initial))


def linear(t: np.ndarray | float, initial: float, final: float, n_steps: int) -> np.ndarray:
    """Eq. 3.6: δ(t) = a t + b, a = (δ(N)-δ(0))/N, b = δ(0); held at δ(N) for t > N ([Curriculum])."""
    t = np.minimum(np.asarray(t, dtype=float), n_steps)
    a = (final - initial) / max(n_steps, 1)
    return a * t + initial


def exponential(t: np.ndarray | float, initial: float, final: float, n_steps: int) -> np.ndarray:
    """Eq. 3.7: δ(t) = a (1-r)^t, a = δ(0), r = 1 - (δ(N)/δ(0))^(1/N); held at δ(N) for t > N."""
    t = np.minimum(np.asarray(t, dtype=float), n_steps)
    r = 1.0 - (final / initial) ** (1.0 / max(n_steps, 1))
    return initial * (1.0 - r) ** t


@dataclass(frozen=True)
class ToleranceSchedule:
    """A named δ(t) in metres; [Thesis]/[Curriculum] defaults: linear 20 mm -> 1 mm over 150k steps."""

    kind: str = "linear"
    initial: float = 0.020
    final: float = 0.001
    n_steps: int = 150_000

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"tolerance kind must be one of {KINDS}, got {self.kind!r}")
        if not (self.initial > 0 and self.final > 0 and self.n_steps >= 0):
            raise ValueError("tolerance initial/final must be > 0 and n_steps >= 0")

    def __call__(self, t: np.ndarray | float) -> np.ndarray:
        """δ at total training step(s) t (metres)."""
        if self.kind == "constant":
            return constant(t, self.initial)
        if self.kind == "linear":
            return linear(t, self.initial, self.final, self.n_steps)
        return exponential(t, self.initial, self.final, self.n_steps)

    @property
    def end(self) -> float:
        """δ once the schedule is over: the tolerance a trained policy last observed (constant: δ(0))."""
        return self.initial if self.kind == "constant" else self.final

    @classmethod
    def from_any(cls, spec: ToleranceSchedule | dict | float | None) -> ToleranceSchedule:
        """Build from a schedule, a dict of fields, a float (constant δ) or None ([Thesis] default)."""
        if spec is None:
            return cls()
        if isinstance(spec, ToleranceSchedule):
            return spec
        if isinstance(spec, (int, float)):
            return cls("constant", float(spec), float(spec), 0)
        return cls(**dict(spec))
