"""Typed, immutable robot description: tubes, joint limits, hardware calibration (all SI)."""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Tube:
    """One pre-curved tube; its curved section is the distal `curved_length` of `length`."""

    name: str
    length: float  # m
    curved_length: float  # m
    inner_diameter: float  # m
    outer_diameter: float  # m
    youngs_modulus: float  # Pa
    shear_modulus: float  # Pa
    precurvature: float  # 1/m

    @property
    def straight_length(self) -> float:
        return self.length - self.curved_length

    @property
    def second_moment(self) -> float:
        """Area moment of inertia I of the annulus (m^4)."""
        return math.pi / 64.0 * (self.outer_diameter**4 - self.inner_diameter**4)

    @property
    def polar_moment(self) -> float:
        """Polar moment J = 2I of the annulus (m^4)."""
        return 2.0 * self.second_moment

    @property
    def bending_stiffness(self) -> float:
        """k_b = E I (N m^2)."""
        return self.youngs_modulus * self.second_moment

    @property
    def torsional_stiffness(self) -> float:
        """k_t = G J (N m^2)."""
        return self.shear_modulus * self.polar_moment


@dataclass(frozen=True)
class JointLimits:
    """Joint-space limits beyond the contract's ordering constraints (thesis eq. 3.1)."""

    exposed_length: tuple[tuple[float, float], ...]  # per tube [min, max] of L_i + beta_i (m)
    rotation: tuple[tuple[float, float] | None, ...]  # per tube [min, max] (rad) or None (unbounded)
    min_tip_gap: float = 1e-4  # (L_i+beta_i) - (L_{i+1}+beta_{i+1}) >= min_tip_gap (m)
    min_carriage_gap: float = 0.0  # beta_{i+1} - beta_i >= min_carriage_gap (m)


@dataclass(frozen=True)
class AxisMap:
    """Which GRBL board/axis drives a joint, with its direction."""

    joint: str
    board: str
    axis: str
    sign: int = 1


@dataclass(frozen=True)
class Calibration:
    """Hardware calibration of a rig (used by the simulator's speed limits and the GRBL bridge)."""

    home_offset: tuple[float, ...]  # base plane to limit switch, per tube (m)
    max_retraction: tuple[float, ...]  # from home, per tube (m)
    steps_per_metre: tuple[float, ...]
    steps_per_radian: tuple[float, ...]
    max_translation_speed: tuple[float, ...]  # m/s
    max_rotation_speed: tuple[float, ...]  # rad/s
    translation_acceleration: tuple[float, ...]  # m/s^2
    rotation_acceleration: tuple[float, ...]  # rad/s^2
    axes: tuple[AxisMap, ...] = field(default_factory=tuple)


# Used where a description has no calibration section (pure simulation robots).
DEFAULT_TRANSLATION_SPEED = 0.010  # m/s
DEFAULT_ROTATION_SPEED = math.pi  # rad/s


@dataclass(frozen=True, eq=False)
class Robot:
    """A validated concentric tube robot; build it with `ctr_description.load_robot`."""

    name: str
    tubes: tuple[Tube, ...]
    limits: JointLimits
    calibration: Calibration | None = None
    rcm: dict[str, Any] | None = None
    description: str = ""
    source: str = ""  # file it was loaded from (not part of the content digest)

    @property
    def n_tubes(self) -> int:
        return len(self.tubes)

    @property
    def n_joints(self) -> int:
        return 2 * len(self.tubes)

    @property
    def joint_names(self) -> list[str]:
        """Contract order: all translations, then all rotations."""
        n = self.n_tubes
        return [f"tube{i + 1}_translation" for i in range(n)] + [
            f"tube{i + 1}_rotation" for i in range(n)
        ]

    @property
    def lengths(self) -> np.ndarray:
        return np.array([t.length for t in self.tubes])

    @property
    def curved_lengths(self) -> np.ndarray:
        return np.array([t.curved_length for t in self.tubes])

    @property
    def precurvatures(self) -> np.ndarray:
        return np.array([t.precurvature for t in self.tubes])

    @property
    def bending_stiffnesses(self) -> np.ndarray:
        return np.array([t.bending_stiffness for t in self.tubes])

    @property
    def torsional_stiffnesses(self) -> np.ndarray:
        return np.array([t.torsional_stiffness for t in self.tubes])

    @property
    def velocity_limits(self) -> np.ndarray:
        """Per-joint speed limits in joint order (m/s, rad/s): calibration, else defaults."""
        n = self.n_tubes
        if self.calibration is None:
            return np.array([DEFAULT_TRANSLATION_SPEED] * n + [DEFAULT_ROTATION_SPEED] * n)
        c = self.calibration
        return np.array(list(c.max_translation_speed) + list(c.max_rotation_speed))

    @property
    def home_configuration(self) -> np.ndarray:
        """q at the homed position (limit switches), zero rotation; fully extended limits if no calibration."""
        n = self.n_tubes
        if self.calibration is None:
            beta = np.array([hi for _, hi in self.limits.exposed_length]) - self.lengths
        else:
            beta = -np.array(self.calibration.home_offset)
        return np.concatenate([beta, np.zeros(n)])

    def to_dict(self) -> dict[str, Any]:
        """Plain-YAML form (the loader's input format), e.g. to save next to a trained policy."""
        d: dict[str, Any] = {
            "name": self.name,
            "description": self.description,
            "tubes": [asdict(t) for t in self.tubes],
            "joint_limits": {
                "exposed_length": [list(r) for r in self.limits.exposed_length],
                "rotation": [None if r is None else list(r) for r in self.limits.rotation],
                "min_tip_gap": self.limits.min_tip_gap,
                "min_carriage_gap": self.limits.min_carriage_gap,
            },
            "calibration": None,
            "rcm": self.rcm,
        }
        if self.calibration is not None:
            c = asdict(self.calibration)
            c = {k: (list(v) if isinstance(v, tuple) else v) for k, v in c.items()}
            c["axes"] = [asdict(a) for a in self.calibration.axes]
            d["calibration"] = c
        return d

    @property
    def digest(self) -> str:
        """SHA-256 of the physical content (not name or source): a cache key for derived data."""
        d = self.to_dict()
        d.pop("name")
        d.pop("description")
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()
