"""Shared shell of the arc-chaining models (constant curvature, dominant stiffness)."""

from __future__ import annotations

import numba as nb
import numpy as np

from ctr_description import Robot

from . import arc_chain
from .base import KinematicModel, TipPose

_PARALLEL_FROM = 512  # batch size from which the threaded kernel pays for its start-up


class ArcChainModel(KinematicModel):
    """Segments between transition points, each a circular arc; subclasses pick the curvature rule."""

    rule = arc_chain.RULE_STIFFNESS_WEIGHTED

    def __init__(self, robot: Robot):
        super().__init__(robot)
        self._L = robot.lengths.astype(np.float64)
        self._Lc = robot.curved_lengths.astype(np.float64)
        self._kappa = robot.precurvatures.astype(np.float64)
        self._EI = robot.bending_stiffnesses.astype(np.float64)

    def tip_pose(self, q: np.ndarray) -> TipPose:
        qf, lead = self._flat(q)
        m = qf.shape[0]
        pos = np.empty((m, 3))
        rot = np.empty((m, 3, 3))
        args = (qf, self._L, self._Lc, self._kappa, self._EI, self.rule, pos, rot)
        if m >= _PARALLEL_FROM:
            arc_chain.tip_frames_parallel(*args, 4 * nb.get_num_threads())
        else:
            arc_chain.tip_frames_serial(*args)
        return TipPose(pos.reshape((*lead, 3)), rot.reshape((*lead, 3, 3)))

    def tip_position(self, q: np.ndarray) -> np.ndarray:
        return self.tip_pose(q).position

    def backbone(self, q: np.ndarray, n_points: int = 50) -> np.ndarray:
        if n_points < 2:
            raise ValueError(f"n_points must be >= 2, got {n_points}")
        qf, lead = self._flat(q)
        out = np.empty((qf.shape[0], n_points, 3))
        arc_chain.backbone_points(qf, self._L, self._Lc, self._kappa, self._EI, self.rule, n_points, out)
        return out.reshape((*lead, n_points, 3))
