"""Kinematic models of concentric tube robots, all with one interface (see base.KinematicModel)."""

from __future__ import annotations

from ctr_description import Robot

from .base import KinematicModel, TipPose, rotation_to_quaternion
from .constant_curvature import ConstantCurvature
from .cosserat import Cosserat, CosseratSolution
from .dominant_stiffness import DominantStiffness

MODELS: dict[str, type[KinematicModel]] = {
    "constant_curvature": ConstantCurvature,
    "cosserat": Cosserat,
    "dominant_stiffness": DominantStiffness,
}


def make_model(name: str, robot: Robot) -> KinematicModel:
    """Build a model by name ('constant_curvature', 'dominant_stiffness', ...)."""
    try:
        cls = MODELS[name]
    except KeyError:
        raise ValueError(f"unknown kinematic model {name!r}; choose one of {sorted(MODELS)}") from None
    return cls(robot)


__all__ = [
    "MODELS",
    "ConstantCurvature",
    "Cosserat",
    "CosseratSolution",
    "DominantStiffness",
    "KinematicModel",
    "TipPose",
    "make_model",
    "rotation_to_quaternion",
]
