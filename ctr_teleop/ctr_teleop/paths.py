"""Scripted target paths: lines, circles and waypoint files, sampled by time at a given speed."""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import yaml

from ctr_description import Robot
from ctr_description.loader import parse_yaml


class PathError(ValueError):
    """A path definition or waypoint file is unusable; the message says what and where."""


@dataclass(frozen=True)
class Path3D:
    """A polyline through `points` (m) traversed at `speed` (m/s), optionally looping."""

    points: np.ndarray  # (k, 3)
    speed: float
    loop: bool = False
    name: str = "path"

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 1:
            raise PathError(f"{self.name}: points must be (k, 3), got shape {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise PathError(f"{self.name}: points contain NaN or inf")
        if not self.speed > 0:
            raise PathError(f"{self.name}: speed must be > 0 m/s, got {self.speed}")
        object.__setattr__(self, "points", pts)
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        cum.setflags(write=False)
        object.__setattr__(self, "_cumulative", cum)  # once: at() runs at 100 Hz in path_node and the demo

    @property
    def cumulative(self) -> np.ndarray:
        """Arc length (k,) from the first point to each point (m)."""
        return self._cumulative

    @property
    def length(self) -> float:
        return float(self.cumulative[-1])

    @property
    def duration(self) -> float:
        return self.length / self.speed

    def at(self, t: np.ndarray | float) -> np.ndarray:
        """Target position(s) at time(s) t >= 0 (holds the end unless looping)."""
        t = np.asarray(t, dtype=float)
        s = t * self.speed
        total = self.length
        if total == 0.0:
            return np.broadcast_to(self.points[0], (*t.shape, 3)).copy()
        s = np.mod(s, total) if self.loop else np.clip(s, 0.0, total)
        cum = self.cumulative
        return np.stack([np.interp(s, cum, self.points[:, k]) for k in range(3)], axis=-1)

    def velocity(self, t: np.ndarray | float, dt: float = 1e-4) -> np.ndarray:
        """Target velocity (finite difference), for feed-forward controllers."""
        t = np.asarray(t, dtype=float)
        return (self.at(t + dt) - self.at(np.maximum(t - dt, 0.0))) / (t + dt - np.maximum(t - dt, 0.0))[..., None]


def line(start, end, speed: float, loop: bool = False, name: str = "line") -> Path3D:
    """Straight line from start to end (back to start too, if looping)."""
    pts = [start, end] + ([start] if loop else [])
    return Path3D(np.array(pts, dtype=float), speed, loop, name)


def circle(center, radius: float, speed: float, normal=(0.0, 0.0, 1.0), n: int = 361, loop: bool = False,
           name: str = "circle") -> Path3D:
    """Circle of `radius` about `center` in the plane with `normal`, starting on its first in-plane axis."""
    if not radius > 0:
        raise PathError(f"{name}: radius must be > 0 m, got {radius}")
    nrm = np.asarray(normal, dtype=float)
    nrm /= np.linalg.norm(nrm)
    a = np.cross(nrm, [0.0, 1.0, 0.0] if abs(nrm[1]) < 0.9 else [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(nrm, a)
    th = np.linspace(0.0, 2 * math.pi, n)
    pts = np.asarray(center, dtype=float) + radius * (np.cos(th)[:, None] * a + np.sin(th)[:, None] * b)
    return Path3D(pts, speed, loop, name)


MAX_WAYPOINT_FILE_BYTES = 50_000_000


def load_waypoints(path: str | Path, speed: float, loop: bool = False, units: str = "m") -> Path3D:
    """Waypoints from CSV (x,y,z per row, optional header) or YAML (list of [x,y,z] or {waypoints: ...})."""
    p = Path(path)
    if not p.is_file():
        raise PathError(f"waypoint file {p}: no such file")
    scale = {"m": 1.0, "mm": 1e-3}.get(units)
    if scale is None:
        raise PathError(f"units must be 'm' or 'mm', got {units!r}")
    rows: list = []
    if p.stat().st_size > MAX_WAYPOINT_FILE_BYTES:
        raise PathError(f"waypoint file {p}: larger than {MAX_WAYPOINT_FILE_BYTES} bytes")
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise PathError(f"waypoint file {p}: cannot be read as text ({type(exc).__name__})") from None
    if p.suffix.lower() in (".yaml", ".yml"):
        try:
            data = parse_yaml(text)
        except yaml.YAMLError as exc:
            raise PathError(f"waypoint file {p}: not valid YAML: {' '.join(str(exc).split())[:200]}") from None
        if isinstance(data, dict):
            data = data.get("waypoints")
        if not isinstance(data, list):
            raise PathError(f"waypoint file {p}: expected a list of [x, y, z] (or a 'waypoints' key)")
        rows = data
    elif p.suffix.lower() == ".csv":
        with io.StringIO(text, newline="") as f:
            for k, r in enumerate(csv.reader(f)):
                if not r or r[0].strip().startswith("#"):
                    continue
                try:
                    rows.append([float(v) for v in r[:3]])
                except ValueError:
                    if k == 0:
                        continue  # header
                    raise PathError(f"waypoint file {p}, line {k + 1}: {repr(r)[:80]} is not three numbers") from None
    else:
        raise PathError(f"waypoint file {p}: unknown format (use .csv, .yaml or .yml)")
    for k, r in enumerate(rows):
        if not (isinstance(r, list | tuple) and len(r) == 3):
            raise PathError(f"waypoint file {p}: waypoint {k} = {repr(r)[:80]} is not [x, y, z]")
    try:
        pts = np.array(rows, dtype=float) * scale
    except (TypeError, ValueError):
        raise PathError(f"waypoint file {p}: waypoints must be numbers") from None
    if len(pts) == 0:
        raise PathError(f"waypoint file {p}: no waypoints")
    if not np.all(np.isfinite(pts)):
        raise PathError(f"waypoint file {p}: waypoints must be finite numbers")
    return Path3D(pts, speed, loop, p.stem)


# The thesis' path-following tasks (§4.1): a line and a circle inside the rig's workspace, 10 starts each.
THESIS_SPEED = 0.005  # m/s


def thesis_presets(robot: Robot | None = None, model: str | None = None) -> dict[str, Path3D]:
    """Line and circle presets inside the rig_3tube constant-curvature workspace (frame ctr_base).

    model 'cosserat': curves of the same sizes (a 58.9 mm line, a 15 mm circle) placed inside the
    rig's Cosserat workspace instead. The thesis' own run at z = 55-70 mm, above the 95th percentile
    of the stable Cosserat tips, and through the top of the workspace near the tubes' axis, which no
    stable equilibrium reaches (bench/cosserat_paths.py measures it; docs/cosserat_paths.png).
    On a robot with an RCM base they are the same curves about the tubes' port at the base's home
    pose, given in frame `rcm` (where such a robot's targets live)."""
    if model == "cosserat":
        presets = {
            "line": line([0.0137, 0.0245, 0.0535], [0.0296, -0.0316, 0.0621], THESIS_SPEED, name="line"),
            "circle": circle([0.0198, -0.0103, 0.0528], 0.015, THESIS_SPEED, name="circle"),
        }
    else:
        presets = {
            "line": line([-0.020, -0.015, 0.055], [0.025, 0.020, 0.070], THESIS_SPEED, name="line"),
            "circle": circle([0.010, 0.005, 0.060], 0.015, THESIS_SPEED, name="circle"),
        }
    if robot is None or not robot.has_base:
        return presets
    from ctr_sim.kinematics.rcm_base import shaft_transform

    rot, origin = shaft_transform(robot.home_configuration[:robot.n_base_joints])
    return {k: replace(p, points=p.points @ rot.T + origin) for k, p in presets.items()}
