"""Named joint values <-> the contract's joint vector q (matched by name, never by position)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .robot import Robot


class JointInputError(ValueError):
    """A set of named joint values cannot be turned into q; the message says exactly why."""


def q_from_named(robot: Robot, names: Sequence[str], positions: Sequence[float]) -> np.ndarray:
    """q in contract order from (names, positions) in any order; raises JointInputError.

    Every joint of the robot must appear exactly once with a finite value; unknown names are errors.
    """
    names = list(names)
    positions = list(positions)
    if len(names) != len(positions):
        raise JointInputError(f"{len(names)} names but {len(positions)} positions")
    expected = robot.joint_names
    unknown = [n for n in names if n not in expected]
    if unknown:
        raise JointInputError(f"unknown joint names {unknown}; expected {expected}")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise JointInputError(f"duplicate joint names {dup}")
    missing = [n for n in expected if n not in names]
    if missing:
        raise JointInputError(f"missing joints {missing}")
    index = {n: i for i, n in enumerate(names)}
    q = np.array([float(positions[index[n]]) for n in expected])
    bad = [expected[i] for i in range(len(q)) if not math.isfinite(q[i])]
    if bad:
        raise JointInputError(f"non-finite values for {bad}")
    return q
