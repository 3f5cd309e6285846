"""Offline analysis of a recorded session: tracking error, joint trajectories, message rates.

Pure numpy on decoded messages. Times are receive times in seconds since the bag's start.
Topic names are matched by their last component, so a namespaced robot (`/robot1/tip_pose`)
is analysed like the default one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .reader import Bag
from .typedefs import deserialize

TARGET, TIP, STATES, COMMANDS, DIAGNOSTICS = "target", "tip_pose", "joint_states", "joint_commands", "diagnostics"
LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}


@dataclass
class Series:
    """Samples `values[i]` at times `t[i]` (s)."""

    t: np.ndarray
    values: np.ndarray

    def __len__(self) -> int:
        return len(self.t)


@dataclass
class JointSeries:
    """JointState samples matched by name; NaN where a message lacked a joint."""

    names: list[str]
    t: np.ndarray
    position: np.ndarray


@dataclass
class RateStats:
    count: int
    mean_hz: float
    median_hz: float
    max_gap_s: float


@dataclass
class Session:
    t0: int
    duration: float
    targets: Series
    tips: Series
    states: JointSeries
    commands: JointSeries
    topic_times: dict[str, np.ndarray] = field(default_factory=dict)
    diagnostics: list[tuple[float, int, str, str]] = field(default_factory=list)


def _role(topic: str) -> str:
    return topic.rstrip("/").rsplit("/", 1)[-1]


def _joints(samples: list[tuple[float, list[str], np.ndarray]]) -> JointSeries:
    names: list[str] = []
    for _, ns, _ in samples:
        names += [n for n in ns if n not in names]
    pos = np.full((len(samples), len(names)), np.nan)
    for i, (_, ns, p) in enumerate(samples):
        for n, v in zip(ns, p, strict=False):
            pos[i, names.index(n)] = v
    return JointSeries(names, np.array([s[0] for s in samples], dtype=float), pos)


def load_session(bag: Bag) -> Session:
    """Decode the session topics of a bag (other topics only count towards the rates)."""
    t0 = bag.info.start
    times: dict[str, list[float]] = {}
    targets, tips, states, commands, diags = [], [], [], [], []
    for m in bag.messages():
        t = (m.log_time - t0) * 1e-9
        times.setdefault(m.topic, []).append(t)
        role = _role(m.topic)
        if role == TARGET and m.msgtype == "geometry_msgs/msg/PointStamped":
            p = deserialize(m.data, m.msgtype).point
            targets.append((t, p.x, p.y, p.z))
        elif role == TIP and m.msgtype == "geometry_msgs/msg/PoseStamped":
            p = deserialize(m.data, m.msgtype).pose.position
            tips.append((t, p.x, p.y, p.z))
        elif role in (STATES, COMMANDS) and m.msgtype == "sensor_msgs/msg/JointState":
            js = deserialize(m.data, m.msgtype)
            (states if role == STATES else commands).append((t, list(js.name), np.asarray(js.position, float)))
        elif role == DIAGNOSTICS and m.msgtype == "diagnostic_msgs/msg/DiagnosticArray":
            for st in deserialize(m.data, m.msgtype).status:
                diags.append((t, int(st.level), st.name, st.message))

    def series(rows: list[tuple]) -> Series:
        a = np.array(rows, dtype=float).reshape(-1, 4)
        return Series(a[:, 0], a[:, 1:])

    return Session(t0, bag.info.duration * 1e-9, series(targets), series(tips), _joints(states), _joints(commands),
                   {k: np.array(v) for k, v in times.items()}, diags)


def tracking_error(targets: Series, tips: Series) -> Series:
    """|tip - target| (m) at every tip sample after the first target, the target held between samples."""
    if not len(targets) or not len(tips):
        return Series(np.zeros(0), np.zeros(0))
    idx = np.searchsorted(targets.t, tips.t, side="right") - 1
    ok = idx >= 0
    err = np.linalg.norm(tips.values[ok] - targets.values[idx[ok]], axis=1)
    return Series(tips.t[ok], err)


def rate_stats(times: np.ndarray) -> RateStats:
    """Count, mean rate over the span, median instantaneous rate, largest gap."""
    n = len(times)
    if n < 2:
        return RateStats(n, 0.0, 0.0, 0.0)
    dt = np.diff(np.sort(times))
    span = float(times.max() - times.min())
    med = float(np.median(dt))
    return RateStats(n, (n - 1) / span if span > 0 else 0.0, 1.0 / med if med > 0 else float("inf"),
                     float(dt.max()))


def windowed_rate(times: np.ndarray, window: float = 0.5) -> Series:
    """Messages per second in consecutive windows (for plotting the command rate over time)."""
    if not len(times):
        return Series(np.zeros(0), np.zeros(0))
    edges = np.arange(times.min(), times.max() + window, window)
    if len(edges) < 2:
        edges = np.array([times.min(), times.min() + window])
    counts, _ = np.histogram(times, edges)
    return Series(0.5 * (edges[1:] + edges[:-1]), counts / window)


def error_stats(err: Series, tolerance: float = 1e-3) -> dict[str, float]:
    """Mean, RMS, median, 95th percentile, max, final (m) and the fraction within `tolerance`."""
    if not len(err):
        return {}
    e = err.values
    return {"mean": float(e.mean()), "rms": float(np.sqrt(np.mean(e**2))), "median": float(np.median(e)),
            "p95": float(np.percentile(e, 95)), "max": float(e.max()), "final": float(e[-1]),
            "within_tolerance": float(np.mean(e <= tolerance))}
