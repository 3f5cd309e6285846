"""ROS message helpers shared by every node of the stack (imported only by node shells)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState

from .robot import Robot

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE


def joint_state(robot: Robot, stamp, q: np.ndarray, velocity: np.ndarray | None = None) -> JointState:
    """A JointState in contract order and names (SI)."""
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = robot.joint_names
    msg.position = [float(v) for v in q]
    if velocity is not None:
        msg.velocity = [float(v) for v in velocity]
    return msg


def diagnostic_array(stamp, statuses: Sequence[DiagnosticStatus]) -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    msg.status = list(statuses)
    return msg


def status(name: str, level: int, message: str, hardware_id: str = "", **values) -> DiagnosticStatus:
    """One DiagnosticStatus; keyword values become KeyValue pairs (stringified)."""
    st = DiagnosticStatus()
    st.level = bytes([level]) if isinstance(level, int) else level
    st.name = name
    st.message = message
    st.hardware_id = hardware_id
    st.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
    return st
