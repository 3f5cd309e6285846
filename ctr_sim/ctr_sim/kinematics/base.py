"""Common interface of every CTR kinematic model: tip_position, tip_pose, backbone (SI, batched)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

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
    """(..., 3, 3) rotation matrices -> (..., 4) quaternions (x, y, z, w), w >= 0 (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = m00 + m11 + m22
    cands = np.stack([tr, m00, m11, m22], axis=-1)
    k = np.argmax(cands, axis=-1)
    q = np.empty(R.shape[:-2] + (4,))
    s = np.sqrt(np.maximum(1.0 + 2.0 * np.take_along_axis(cands, k[..., None], -1)[..., 0] - tr, 1e-300)) * 2.0
    w = np.where(k == 0, 0.25 * s, (R[..., 2, 1] - R[..., 1, 2]) / s)
    x = np.where(k == 1, 0.25 * s, np.where(k == 0, (R[..., 2, 1] - R[..., 1, 2]) / s, (R[..., 0, 1] + R[..., 1, 0]) / s))
    y = np.where(k == 2, 0.25 * s, np.where(k == 0, (R[..., 0, 2] - R[..., 2, 0]) / s, np.where(k == 1, (R[..., 0, 1] + R[..., 1, 0]) / s, (R[..., 1, 2] + R[..., 2, 1]) / s)))
    z = np.where(k == 3, 0.25 * s, np.where(k == 0, (R[..., 1, 0] - R[..., 0, 1]) / s, np.where(k == 1, (R[..., 0, 2] + R[..., 2, 0]) / s, (R[..., 1, 2] + R[..., 2, 1]) / s)))
    # for k == 1..3 the w component is the antisymmetric difference
    w = np.where(k == 1, (R[..., 2, 1] - R[..., 1, 2]) / s, w)
    w = np.where(k == 2, (R[..., 0, 2] - R[..., 2, 0]) / s, w)
    w = np.where(k == 3, (R[..., 1, 0] - R[..., 0, 1]) / s, w)
    q[..., 0], q[..., 1], q[..., 2], q[..., 3] = x, y, z, w
    q *= np.where(q[..., 3:4] < 0, -1.0, 1.0)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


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
