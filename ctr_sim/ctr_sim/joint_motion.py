"""Coordinated joint motion, as the rig's GRBL board moves: a straight joint-space line to the command.

GRBL executes every G1 move as one linear interpolation of all axes, the feed scaled so that no
axis exceeds its maximum rate (`$110`–`$112`): the joints arrive together. The simulator moves the
same way, so the path a command takes is the straight line from where the robot is, the line the
stability guard checks (ctr_sim.stability_guard). Joints that each saturated at their own limit
would trace an L-shaped path (rotations, ten times faster on the rig, first), through
configurations nothing had checked.
"""

from __future__ import annotations

import numpy as np


def step_toward(q: np.ndarray, target: np.ndarray, vmax: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """New q after dt seconds on the straight line to target and the velocity used: the line is
    slowed as a whole until no joint exceeds its vmax; it never overshoots."""
    q = np.asarray(q, dtype=float)
    delta = np.asarray(target, dtype=float) - q
    lim = np.asarray(vmax, dtype=float) * dt
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(delta != 0.0, lim / np.abs(delta), np.inf)
    move = delta * min(1.0, float(np.min(ratio))) if delta.size else delta
    return q + move, move / dt if dt > 0 else np.zeros_like(q)
