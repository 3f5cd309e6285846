"""Common interface of every CTR kinematic model: tip_position, tip_pose, backbone (SI, batched)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.spatial.transform import Rotation

from ctr_description import Robot


class TipPose(NamedTuple):
    """Tip position (..., 3) in metres and orientation (..., 3, 3) in frame ctr_base."""

    position: np.ndarray
    rotation: np.ndarray

    @property
    def quaternion(self) -> np.ndarray:
        """Orientation as (..., 4) unit quaternions in ROS order (x, y, z, w)."""
        return rotation_to_quaternion(self.rotation)


def rotation_to_quaternion(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions (x, y, z, w), w >= 0."""
    R = np.asarray(R, dtype=float)
    q = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()
    q *= np.where(q[:, 3:4] < 0, -1.0, 1.0)
    return q.reshape((*R.shape[:-2], 4))


class KinematicModel:
    """Base class: q of shape (..., 2n) = [beta_1..beta_n, alpha_1..alpha_n] -> tip and backbone."""

    name = "base"

    def __init__(self, robot: Robot):
        self.robot = robot
        self.n_tubes = robot.n_tubes

    def _flat(self, q: np.ndarray) -> tuple[np.ndarray, tuple[int, ...]]:
        q = np.asarray(q, dtype=np.float64)
        if q.ndim == 0 or q.shape[-1] != 2 * self.n_tubes:
            raise ValueError(
                f"q must have shape (..., {2 * self.n_tubes}) for {self.n_tubes} tubes, got {q.shape}"
            )
        return np.ascontiguousarray(q.reshape(-1, q.shape[-1])), q.shape[:-1]

    def tip_pose(self, q: np.ndarray) -> TipPose:
        """Tip position (..., 3) and rotation (..., 3, 3)."""
        raise NotImplementedError

    def tip_position(self, q: np.ndarray) -> np.ndarray:
        """Tip position (..., 3) in metres."""
        return self.tip_pose(q).position

    def backbone(self, q: np.ndarray, n_points: int = 50) -> np.ndarray:
        """(..., n_points, 3) backbone points from the entry port (s = 0) to the tip."""
        raise NotImplementedError
