"""Recorded calibration sessions: read joints and tracked tips from a rosbag2 bag; write synthetic ones.

`samples_from_bag` is what ``ctr-calibrate`` reads: the JointState and PoseStamped topics of a bag
(through ``ctr_teleop.bags``, no rclpy), the tracked tips paired with still joints
(`calibration.still_samples`). `synthetic_session` / `write_bag` make the same kind of bag without
DDS for benches and tests: a plant (a robot description, usually perturbed) dwells at poses,
joint_states at 100 Hz, the tracked tip at the tracker's 40 Hz with Gaussian noise per axis
quantised to 0.01 mm as the Aurora reports it (the emulator's sensor model), and the plant's true
tip on its own topic.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ctr_description import Robot, constraints
from ctr_description.joints import JointInputError, q_from_named
from ctr_sim.calibration import CalibrationError, Samples, still_samples
from ctr_sim.kinematics import make_model

JS, PS = "sensor_msgs/msg/JointState", "geometry_msgs/msg/PoseStamped"


def _topic(name: str) -> str:
    return "/" + name.lstrip("/")


def samples_from_bag(path: str | Path, robot: Robot, *, joint_topic: str = "joint_states",
                     tip_topic: str = "tip_pose", truth_topic: str | None = None, window: float = 0.15,
                     tol: float = 1e-6) -> Samples:
    """The still samples of a recorded session; CalibrationError (one line) for a bag that has none."""
    from ctr_teleop.bags import BagError, open_bag
    from ctr_teleop.bags.typedefs import deserialize

    try:
        bag = open_bag(path)
        info = bag.info
    except BagError as exc:
        raise CalibrationError(str(exc)) from None
    types = {t.name: t.type for t in info.topics}
    wanted = {_topic(joint_topic): JS, _topic(tip_topic): PS}
    if truth_topic:
        wanted[_topic(truth_topic)] = PS
    for name, msgtype in wanted.items():
        if name not in types:
            raise CalibrationError(f"{path}: no topic {name} in the bag (it has: {', '.join(sorted(types)) or 'none'})")
        if types[name] != msgtype:
            raise CalibrationError(f"{path}: {name} is {types[name]}, expected {msgtype}")
    js_t, js_q, tips, truth = [], [], [], []
    try:
        for m in bag.messages(list(wanted)):
            t = m.log_time * 1e-9
            msg = deserialize(m.data, m.msgtype)
            if m.topic == _topic(joint_topic):
                try:
                    js_q.append(q_from_named(robot, list(msg.name), np.asarray(msg.position, float)))
                except JointInputError:
                    continue  # not this robot's full state (e.g. another robot's joints)
                js_t.append(t)
            else:
                p = msg.pose.position
                (tips if m.topic == _topic(tip_topic) else truth).append((t, p.x, p.y, p.z))
    except BagError as exc:
        raise CalibrationError(str(exc)) from None
    if not js_q:
        raise CalibrationError(f"{path}: no {_topic(joint_topic)} message has {robot.name}'s joints "
                               f"({', '.join(robot.joint_names)})")
    if not tips:
        raise CalibrationError(f"{path}: no messages on {_topic(tip_topic)}")
    tp = np.array(tips, float)
    tr = np.array(truth, float).reshape(-1, 4)
    s = still_samples(np.array(js_t), np.array(js_q), tp[:, 0], tp[:, 1:], window=window, tol=tol,
                      truth_t=tr[:, 0] if truth_topic else None, truth_p=tr[:, 1:] if truth_topic else None)
    if not len(s.tip):
        raise CalibrationError(f"{path}: no tracked tip with the joints still for ±{window:g} s "
                               "(the robot never dwelt at a pose, or the topics do not overlap in time)")
    return s


# --- synthetic sessions --------------------------------------------------------------------------
@dataclass
class Session:
    """A session as recorded: joint_states (t, q), tracked tips (t, xyz), true tips (t, xyz); times in s."""

    js_t: np.ndarray
    js_q: np.ndarray
    tip_t: np.ndarray
    tip_p: np.ndarray
    truth_t: np.ndarray
    truth_p: np.ndarray


def calibration_poses(robot: Robot, n: int, seed: int = 0) -> np.ndarray:
    """`n` feasible configurations drawn uniformly from the joint set (seeded)."""
    return constraints.sample(robot, n, np.random.default_rng(seed))


def synthetic_session(plant: Robot, model: str, poses: np.ndarray, *, dwell: float = 0.5, move: float = 0.3,
                      js_rate: float = 100.0, tip_rate: float = 40.0, noise_mm: float = 0.25,
                      seed: int = 0) -> Session:
    """The plant dwelling `dwell` s at each pose, moving `move` s (linearly) between them.

    joint_states carry the plant's joints (what the bridge or simulator reports); the tracked tip
    is the plant's true tip plus N(0, noise_mm) per axis, rounded to 0.01 mm, at `tip_rate`.
    """
    rng = np.random.default_rng(seed)
    m = make_model(model, plant)
    seg = dwell + move
    total = seg * len(poses)

    def q_at(t: np.ndarray) -> np.ndarray:
        k = np.minimum((t // seg).astype(int), len(poses) - 1)
        f = np.clip((t - k * seg - dwell) / move, 0.0, 1.0)[:, None]
        nxt = poses[np.minimum(k + 1, len(poses) - 1)]
        return poses[k] * (1 - f) + nxt * f

    js_t = np.arange(0.0, total, 1.0 / js_rate)
    tip_t = np.arange(0.5 / tip_rate, total, 1.0 / tip_rate)
    js_q = q_at(js_t)
    true = m.tip_position(q_at(tip_t))
    tracked = np.round((true + rng.normal(0.0, noise_mm * 1e-3, true.shape)) * 1e5) / 1e5
    return Session(js_t, js_q, tip_t, tracked, tip_t.copy(), true)


def write_bag(path: str | Path, robot: Robot, s: Session, *, tip_topic: str = "/tip_pose",
              truth_topic: str = "/true_tip_pose", t0_ns: int = 1_700_000_000_000_000_000) -> Path:
    """Write the session as a rosbag2 (MCAP) bag: /joint_states, `tip_topic`, `truth_topic`."""
    from ctr_teleop.bags import BagWriter
    from ctr_teleop.bags.typedefs import serialize, typestore

    T = typestore().types

    def stamp(t: float):
        ns = t0_ns + round(t * 1e9)
        return T["builtin_interfaces/msg/Time"](ns // 10**9, ns % 10**9)

    def pose(t: float, xyz: np.ndarray) -> bytes:
        header = T["std_msgs/msg/Header"](stamp(t), "ctr_base")
        p = T["geometry_msgs/msg/Pose"](T["geometry_msgs/msg/Point"](*map(float, xyz)),
                                        T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0))
        return serialize(T[PS](header, p), PS)

    names = robot.joint_names
    events: list[tuple[float, str, bytes]] = []
    for t, q in zip(s.js_t, s.js_q, strict=True):
        header = T["std_msgs/msg/Header"](stamp(t), "")
        msg = T[JS](header, names, np.asarray(q, float), np.zeros(0), np.zeros(0))
        events.append((t, "/joint_states", serialize(msg, JS)))
    for t, p in zip(s.tip_t, s.tip_p, strict=True):
        events.append((t + 1e-4, tip_topic, pose(t, p)))
    for t, p in zip(s.truth_t, s.truth_p, strict=True):
        events.append((t, truth_topic, pose(t, p)))
    events.sort(key=lambda e: e[0])
    with BagWriter(path) as w:
        w.add_topic("/joint_states", JS)
        w.add_topic(tip_topic, PS)
        w.add_topic(truth_topic, PS)
        for t, topic, data in events:
            w.write(topic, t0_ns + round(t * 1e9), data)
    return Path(path)


__all__ = ["Session", "calibration_poses", "samples_from_bag", "synthetic_session", "write_bag"]
