"""Reachable-workspace model of a robot: "is this point reachable" and "nearest reachable point".

Built once from the robot description by forward kinematics of uniformly sampled feasible
configurations, stored as a k-d tree of tip positions, and cached on disk keyed by the
description's content digest, the model and the sample count. The sampled tips are far from
uniform in space, so each carries its own radius (1.5 x the distance to its 8th nearest sampled neighbour):
a point is reachable when it lies within the radius of its nearest sampled tip.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ctr_description import Robot, constraints

from .kinematics import make_model

DEFAULT_SAMPLES = 200_000
CACHE_VERSION = 3
NEIGHBOURS = 8  # local sample spacing: distance to the k-th nearest sampled tip ...
RADIUS_FACTOR = 1.5  # ... times this is each sample's radius (1.0 leaves ~0.1 % holes in the interior)
FAR = 1e3  # m; query points farther than this from the workspace centre are pulled in radially to it


def cache_dir() -> Path:
    """Where workspace files live: $CTR_CACHE_DIR, else $XDG_CACHE_HOME/ctr_stack, else ~/.cache/ctr_stack."""
    if os.environ.get("CTR_CACHE_DIR"):
        return Path(os.environ["CTR_CACHE_DIR"]) / "workspace"
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return base / "ctr_stack" / "workspace"


class Workspace:
    """Sampled reachable set of tip positions (metres, frame ctr_base) with fast queries."""

    def __init__(self, points: np.ndarray, configurations: np.ndarray, radius: np.ndarray | None = None):
        self.points = np.ascontiguousarray(points, dtype=float)
        self.configurations = np.ascontiguousarray(configurations, dtype=float)
        self.tree = cKDTree(self.points)
        if radius is None:
            d, _ = self.tree.query(self.points, k=NEIGHBOURS + 1)
            radius = RADIUS_FACTOR * d[:, -1]
        self.radius = np.asarray(radius, dtype=float)
        self.lower = self.points.min(axis=0)
        self.upper = self.points.max(axis=0)
        self.centre = 0.5 * (self.lower + self.upper)

    @classmethod
    def build(cls, robot: Robot, model: str = "constant_curvature", samples: int = DEFAULT_SAMPLES,
              seed: int = 0) -> Workspace:
        """Sample `samples` feasible configurations and keep their tip positions."""
        q = constraints.sample(robot, samples, np.random.default_rng(seed))
        return cls(make_model(model, robot).tip_position(q), q)

    @classmethod
    def for_robot(cls, robot: Robot, model: str = "constant_curvature", samples: int = DEFAULT_SAMPLES,
                  cache: bool = True) -> Workspace:
        """The robot's workspace from the disk cache, building and saving it on a miss."""
        path = cache_dir() / f"{robot.digest[:20]}_{model}_{samples}_v{CACHE_VERSION}.npz"
        if cache and path.is_file():
            try:
                with np.load(path) as f:
                    return cls(f["points"], f["configurations"], f["radius"])
            except (OSError, KeyError, ValueError):
                path.unlink(missing_ok=True)  # corrupt cache: rebuild below
        ws = cls.build(robot, model, samples)
        if cache:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")  # processes building at once never share it
            np.savez(tmp, points=ws.points, configurations=ws.configurations, radius=ws.radius)
            os.replace(tmp, path)
        return ws

    def _bounded(self, flat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(points pulled in to at most FAR from the centre along their direction, their true distance from it).

        k-d tree queries square coordinates, so beyond ~1e154 m they overflow and find no neighbour;
        far away the nearest sample depends only on the direction, which the pull-in keeps.
        """
        rel = flat - self.centre
        scale = np.max(np.abs(rel), axis=-1)
        unit = rel / np.where(scale > 0, scale, 1.0)[:, None]  # components in [-1, 1]: no overflow below
        n = np.linalg.norm(unit, axis=-1)
        with np.errstate(over="ignore"):
            r = scale * n
        far = r > FAR
        if np.any(far):
            flat = flat.copy()
            flat[far] = self.centre + unit[far] * (FAR / n[far])[:, None]
        return flat, r

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance (m) from each point (..., 3) to the nearest sampled reachable tip (approximate beyond FAR)."""
        p = np.asarray(points, dtype=float)
        flat, r = self._bounded(p.reshape(-1, 3))
        d, _ = self.tree.query(flat)
        far = r > FAR
        d = np.where(far, d + (r - FAR), d)
        return d.reshape(p.shape[:-1])

    def _query(self, flat: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        bounded, r = self._bounded(flat)
        d, i = self.tree.query(bounded)
        return d, i, (d <= self.radius[i]) & (r <= FAR)

    def contains(self, points: np.ndarray) -> np.ndarray | bool:
        """True where a point lies within the local radius of its nearest sampled tip; NaN/inf is False."""
        p = np.asarray(points, dtype=float)
        finite = np.all(np.isfinite(p), axis=-1)
        safe = np.where(finite[..., None], p, 0.0)
        out = finite & self._query(safe.reshape(-1, 3))[2].reshape(p.shape[:-1])
        return bool(out) if np.ndim(out) == 0 else out

    def nearest(self, points: np.ndarray) -> np.ndarray:
        """Each point itself if reachable, else the nearest sampled reachable tip position."""
        p = np.asarray(points, dtype=float)
        if not np.all(np.isfinite(p)):
            raise ValueError("nearest: points contain NaN or inf")
        flat = p.reshape(-1, 3)
        _, i, inside = self._query(flat)
        out = np.where(inside[:, None], flat, self.points[i])
        return out.reshape(p.shape)

    def nearest_configuration(self, points: np.ndarray) -> np.ndarray:
        """A sampled configuration whose tip is nearest each point (a warm start for IK)."""
        p = np.asarray(points, dtype=float)
        if not np.all(np.isfinite(p)):
            raise ValueError("nearest_configuration: points contain NaN or inf")
        _, i = self.tree.query(self._bounded(p.reshape(-1, 3))[0])
        return self.configurations[i].reshape((*p.shape[:-1], self.configurations.shape[1]))
