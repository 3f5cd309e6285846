"""What the controller acts on when the tip is measured slower, later and noisier than the joints (no ROS).

A tracked tip (an NDI Aurora: 40 Hz, σ ≈ 0.25 mm, each frame up to a frame period old when it is
read) paired with the newest 100 Hz joint reading gives a stale error against fresh joints: a
controller that commands q_now + J⁺(target - tip_old) every tick moves again for an error that
the robot is already removing, and overshoots (a limit cycle of a few millimetres). `TipInput`
gives the controller a consistent (q, tip) pair each tick, by one of:

- ``latest``: the newest joints and the newest tip, every tick (the exact-tip behaviour; right
  only when the tip is as fresh as the joints, e.g. a simulator's tip or fk_node's);
- ``measured``: each tip sample once, paired with the joints at the sample's time
  (`JointHistory`), and no command in between;
- ``model_offset``: the model's tip at the newest joints plus a low-pass-filtered offset
  (measured - model at the sample's joints, `OffsetFilter`): fresh at the joint rate, and the
  tracker's noise is averaged over `time_constant` instead of chased.
"""

from __future__ import annotations

import bisect
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ctr_sim.kinematics.cosserat import Cosserat

TIP_INPUTS = ("latest", "measured", "model_offset")


class JointHistory:
    """Recent joint readings by time stamp: the joints at the moment a tip sample was taken."""

    def __init__(self, horizon: float = 1.0):
        if not horizon > 0:
            raise ValueError(f"horizon must be > 0, got {horizon!r}")
        self.horizon = float(horizon)
        self._t: list[float] = []
        self._q: list[np.ndarray] = []

    def add(self, t: float, q: np.ndarray) -> None:
        """Record the joints read at time t (s); readings older than `horizon` before the newest are dropped."""
        i = bisect.bisect_right(self._t, t)
        self._t.insert(i, float(t))
        self._q.insert(i, np.array(q, dtype=float))
        cut = bisect.bisect_left(self._t, self._t[-1] - self.horizon)
        if cut:
            del self._t[:cut], self._q[:cut]

    def at(self, t: float) -> np.ndarray | None:
        """The joints at time t, linearly interpolated between readings (the oldest/newest outside); None if empty."""
        if not self._t:
            return None
        i = bisect.bisect_right(self._t, t)
        if i == 0:
            return self._q[0].copy()
        if i == len(self._t):
            return self._q[-1].copy()
        t0, t1 = self._t[i - 1], self._t[i]
        w = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
        return (1.0 - w) * self._q[i - 1] + w * self._q[i]

    def clear(self) -> None:
        """Forget every reading."""
        self._t.clear()
        self._q.clear()

    def __len__(self) -> int:
        return len(self._t)


class OffsetFilter:
    """First-order low-pass of the offset measured - predicted tip, per sample: o += a (r - o), a = 1 - exp(-dt/tau).

    The first sample (and one whose residual is more than `reset_distance` from the filtered offset:
    a snap, a re-registration) sets the offset at once. Residuals (3,) or a batch (N, 3), one offset
    per row (ctr-eval's batched plants; a row that jumps is reset alone).
    """

    def __init__(self, time_constant: float, reset_distance: float = 0.01):
        if not (np.isfinite(time_constant) and time_constant >= 0):
            raise ValueError(f"time_constant must be finite and >= 0, got {time_constant!r}")
        if not reset_distance > 0:
            raise ValueError(f"reset_distance must be > 0, got {reset_distance!r}")
        self.time_constant = float(time_constant)
        self.reset_distance = float(reset_distance)
        self.offset: np.ndarray | None = None
        self._t = 0.0

    def update(self, t: float, residual: np.ndarray) -> np.ndarray:
        """Fold in the residual (3,) or (N, 3) of a sample taken at time t (s); the new offset."""
        residual = np.asarray(residual, dtype=float)
        if self.offset is None or self.offset.shape != residual.shape or self.time_constant == 0:
            self.offset = residual.copy()
        else:
            a = 1.0 - np.exp(-max(t - self._t, 0.0) / self.time_constant)
            jump = np.linalg.norm(residual - self.offset, axis=-1, keepdims=True) > self.reset_distance
            self.offset = np.where(jump, residual, self.offset + a * (residual - self.offset))
        self._t = float(t)
        return self.offset.copy()

    def reset(self) -> None:
        """Forget the offset: the next sample sets it."""
        self.offset = None


class BranchTip:
    """The model's tip at joints q (N, 2n), following each row's equilibrium branch from call to call.

    On the Cosserat model a batch is solved cold row by row, and after a wound move a cold solve can
    land on another equilibrium than the tubes are on: the offset to the measured tip would then jump
    by centimetres. This keeps each row's twist u_z(0) and starts Newton there, as the tubes move (and
    as the model's own single-configuration warm start does in policy_node). A row is solved cold on
    the first call, after reset(), when the batch size changes, or when it moved more than `radius`
    (max-norm, metres and radians) since the last call. Models without equilibria: their tip_position.
    """

    def __init__(self, radius: float = 0.2):
        if not radius > 0:
            raise ValueError(f"radius must be > 0, got {radius!r}")
        self.radius = float(radius)
        self.reset()

    def __call__(self, model, q: np.ndarray) -> np.ndarray:
        """Tips (N, 3) of q (N, 2n) on `model`, each on the branch its row followed."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        if not isinstance(model, Cosserat) or q.shape[1] != 2 * model.n_tubes:
            self._uz0 = self._stability = None
            return model.tip_position(q)  # no equilibria to choose between (or a base the model composes)
        near = np.zeros(len(q), dtype=bool)
        if self._q is not None and self._model is model and self._q.shape == q.shape:
            near = np.max(np.abs(q - self._q), axis=1) <= self.radius
        tip, uz0, stab = np.empty((len(q), 3)), np.empty((len(q), model.n_tubes)), np.empty(len(q))
        for rows, guess in ((near, self._uz0), (~near, None)):
            if rows.any():
                sol = model.solve(q[rows], initial_guess=None if guess is None else guess[rows], n_points=None)
                tip[rows], uz0[rows], stab[rows] = sol.position, sol.uz0, sol.stability
        self._q, self._uz0, self._stability, self._model = q.copy(), uz0, stab, model
        return tip

    @property
    def twists(self) -> np.ndarray | None:
        """Each row's twist u_z(0) at the last call (N, n): where Newton starts on its branch; None before
        a call, after reset(), or on a model without equilibria."""
        return self._uz0

    @property
    def stability(self) -> np.ndarray | None:
        """Each row's stability measure at the last call (N,), None where twists is None."""
        return self._stability

    def reset(self) -> None:
        """Forget the branches: the next call solves cold."""
        self._q: np.ndarray | None = None
        self._uz0: np.ndarray | None = None
        self._stability: np.ndarray | None = None
        self._model = None


@dataclass(frozen=True)
class ControlInput:
    """One tick's input to the controller: joints q, the tip belonging to them, and whether it is new data."""

    q: np.ndarray
    tip: np.ndarray
    fresh: bool  # False: nothing new since the last tick (`measured` sends no command then)


class TipInput:
    """Joint and tip samples in, one consistent (q, tip) per control tick out (see the module docstring).

    predict(q) -> tip (3,): the controller's model (used by ``model_offset``); time_constant: the offset's
    low-pass (s); tip_delay: how much older a tip sample is than its stamp (s; the tracker's own latency).
    """

    def __init__(self, mode: str, predict: Callable[[np.ndarray], np.ndarray], time_constant: float = 0.2,
                 tip_delay: float = 0.0, horizon: float = 1.0):
        if mode not in TIP_INPUTS:
            raise ValueError(f"mode must be one of {TIP_INPUTS}, got {mode!r}")
        if not (np.isfinite(tip_delay) and tip_delay >= 0):
            raise ValueError(f"tip_delay must be finite and >= 0, got {tip_delay!r}")
        self.mode = mode
        self.predict = predict
        self.tip_delay = float(tip_delay)
        self.history = JointHistory(horizon)
        self.offset = OffsetFilter(time_constant)
        self.q: np.ndarray | None = None
        self.tip: np.ndarray | None = None  # the newest measured tip
        self.q_at_tip: np.ndarray | None = None  # the joints when it was taken
        self._new_tip = False
        self._tip_t = 0.0

    def joints(self, t: float, q: np.ndarray) -> None:
        """A joint reading stamped t (s)."""
        self.q = np.array(q, dtype=float)
        self.history.add(t, self.q)

    def measure(self, t: float, tip: np.ndarray) -> None:
        """A tip sample stamped t (s), paired with the joints at t - tip_delay."""
        self.tip = np.array(tip, dtype=float)
        self._tip_t = float(t)
        q = self.history.at(t - self.tip_delay)
        self.q_at_tip = self.q if q is None else q
        if self.mode == "model_offset" and self.q_at_tip is not None:
            self.offset.update(t, self.tip - self.predict(self.q_at_tip))
        self._new_tip = True

    def ready(self) -> bool:
        """Whether there is something to act on: a joint reading and a tip sample (paired with joints)."""
        paired = self.mode == "latest" or self.q_at_tip is not None
        return self.q is not None and self.tip is not None and paired

    def control_input(self) -> ControlInput | None:
        """This tick's (q, tip), None before ready()."""
        if not self.ready():
            return None
        new, self._new_tip = self._new_tip, False
        if self.mode == "latest":
            return ControlInput(self.q.copy(), self.tip.copy(), True)
        if self.mode == "measured":
            return ControlInput(self.q_at_tip.copy(), self.tip.copy(), new)
        if self.offset.offset is None:  # model_offset after a reset(): the newest sample sets it
            self.offset.update(self._tip_t, self.tip - self.predict(self.q_at_tip))
        return ControlInput(self.q.copy(), self.predict(self.q) + self.offset.offset, True)

    def diagnostics(self) -> dict[str, float]:
        """The filtered offset's size, model_offset only (mm): how far the model is from the measured tip."""
        if self.mode != "model_offset" or self.offset.offset is None:
            return {}
        return {"tip_offset_mm": round(float(np.linalg.norm(self.offset.offset)) * 1e3, 4)}

    def reset(self) -> None:
        """Forget the offset (e.g. after a snap or a re-registration); the readings stay."""
        self.offset.reset()
