"""Clutched position mapping from an input device to the robot's Cartesian target (pure Python/numpy).

On engage, remember the device and target positions; while engaged,
target = target_at_engage + scale * A (device - device_at_engage), with A the device -> robot axis
map; on release, hold. The result is rate limited (max target speed) and, if a clamp function is
given, moved onto the reachable workspace.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

Clamp = Callable[[np.ndarray], np.ndarray]


def axis_map(values: list[float] | np.ndarray) -> np.ndarray:
    """A 3x3 device -> robot axis map from 9 row-major numbers; must be orthonormal (rotation or signed permutation)."""
    A = np.asarray(values, dtype=float).reshape(3, 3)
    if not np.allclose(A @ A.T, np.eye(3), atol=1e-6):
        raise ValueError(f"axis map {np.round(A, 4).tolist()} is not orthonormal (rows must be unit and orthogonal)")
    return A


def rate_limit(previous: np.ndarray, desired: np.ndarray, max_speed: float, dt: float) -> np.ndarray:
    """Move from previous toward desired by at most max_speed * dt (straight line)."""
    step = desired - previous
    dist = float(np.linalg.norm(step))
    lim = max_speed * dt
    if dist <= lim or dist == 0.0:
        return desired.copy()
    return previous + step * (lim / dist)


@dataclass
class ClutchMapper:
    """State machine of a clutched teleoperation mapping (all positions in metres)."""

    target: np.ndarray
    scale: float = 0.5
    axes: np.ndarray = field(default_factory=lambda: np.eye(3))
    max_speed: float = 0.02  # m/s of the robot target
    clamp: Clamp | None = None
    engaged: bool = False
    _device0: np.ndarray | None = None
    _target0: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.target = np.asarray(self.target, dtype=float).copy()
        if not np.all(np.isfinite(self.target)):
            raise ValueError("initial target must be finite")
        if not self.scale > 0:
            raise ValueError(f"scale must be > 0, got {self.scale}")

    def engage(self, device: np.ndarray) -> None:
        """Clutch pressed: the current device position now corresponds to the current target."""
        self._device0 = np.asarray(device, dtype=float).copy()
        self._target0 = self.target.copy()
        self.engaged = True

    def release(self) -> None:
        """Clutch released: the target holds where it is."""
        self.engaged = False
        self._device0 = None
        self._target0 = None

    def desired(self, device: np.ndarray) -> np.ndarray:
        """Where the unlimited mapping puts the target for this device position (target if released)."""
        if not self.engaged:
            return self.target.copy()
        return self._target0 + self.scale * (self.axes @ (np.asarray(device, dtype=float) - self._device0))

    def update(self, device: np.ndarray, dt: float) -> np.ndarray:
        """New target after a device sample dt seconds after the previous one."""
        device = np.asarray(device, dtype=float)
        if not np.all(np.isfinite(device)):
            raise ValueError(f"device position {device.tolist()} is not finite")
        if not self.engaged:
            return self.target.copy()
        new = rate_limit(self.target, self.desired(device), self.max_speed, dt)
        if self.clamp is not None:
            new = self.clamp(new)
        self.target = new
        return new.copy()


def deadband(v: np.ndarray, threshold: float) -> np.ndarray:
    """Zero components whose magnitude is below threshold; shift the rest so output is continuous."""
    v = np.asarray(v, dtype=float)
    return np.sign(v) * np.maximum(np.abs(v) - threshold, 0.0)


def integrate_velocity(target: np.ndarray, velocity: np.ndarray, scale: float, max_speed: float, dt: float,
                       clamp: Clamp | None = None, threshold: float = 0.0) -> np.ndarray:
    """Spacemouse-style rate control: target += scale * deadband(velocity), speed capped, clamped."""
    v = scale * deadband(velocity, threshold)
    speed = float(np.linalg.norm(v))
    if speed > max_speed:
        v *= max_speed / speed
    new = np.asarray(target, dtype=float) + v * dt
    return clamp(new) if clamp is not None else new
