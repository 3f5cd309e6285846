"""Stepper-like joint motion: each joint moves toward its command at its own velocity limit."""

from __future__ import annotations

import numpy as np


def step_toward(q: np.ndarray, target: np.ndarray, vmax: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """New q after dt seconds and the velocity used; each joint saturates at vmax, never overshoots."""
    q = np.asarray(q, dtype=float)
    delta = np.asarray(target, dtype=float) - q
    lim = np.asarray(vmax, dtype=float) * dt
    move = np.clip(delta, -lim, lim)
    return q + move, move / dt if dt > 0 else np.zeros_like(q)
