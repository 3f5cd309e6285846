"""Keyboard nudging of a Cartesian target: which key moves which axis, and the selectable step."""

from __future__ import annotations

import numpy as np

STEPS = {"1": 0.0001, "2": 0.0005, "3": 0.001, "4": 0.005}  # m
MOVES = {"d": (0, +1), "a": (0, -1), "w": (1, +1), "s": (1, -1), "r": (2, +1), "f": (2, -1)}
HELP = ("keys: a/d -x/+x, s/w -y/+y, f/r -z/+z (insertion), 1-4 step 0.1/0.5/1/5 mm, "
        "space re-send, h help, q quit")


def apply_key(target: np.ndarray, step: float, key: str) -> tuple[np.ndarray, float, str]:
    """(new target, new step, what happened) after one key press; unknown keys change nothing."""
    t = np.asarray(target, dtype=float).copy()
    if key in STEPS:
        return t, STEPS[key], f"step {STEPS[key] * 1e3:g} mm"
    if key in MOVES:
        axis, sign = MOVES[key]
        t[axis] += sign * step
        return t, step, f"{'xyz'[axis]} {'+' if sign > 0 else '-'}{step * 1e3:g} mm"
    if key == " ":
        return t, step, "re-send"
    if key == "h":
        return t, step, HELP
    return t, step, f"unknown key {key!r} ({HELP})"
