"""rosbag2 `metadata.yaml`, version 9 (ROS 2 Jazzy), and the QoS profiles it records.

The layout follows rosbag2_storage's YAML encoding for version 9: `offered_qos_profiles` is a
sequence of mappings whose policies are strings (`keep_last`, `reliable`, `volatile`,
`automatic`, ...) and whose durations are `{sec, nsec}`; `custom_data` is always a mapping (an
empty one rather than null, which rosbag2's decoder would not accept) and `ros_distro` is set.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .errors import BagError

VERSION = 9
STORAGE = "mcap"
ROS_DISTRO = "jazzy"
INFINITE_NS = 2**63 - 1
HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown", 4: "best_available"}
DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown", 4: "best_available"}
LIVELINESS = {0: "system_default", 1: "automatic", 3: "manual_by_topic", 4: "unknown", 5: "best_available"}


def duration_node(ns: int) -> dict[str, int]:
    """rmw_time_t as rosbag2 writes it; infinite (2^63-1 ns) is {sec: 9223372036, nsec: 854775807}."""
    ns = int(ns)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_node(history: int, depth: int, reliability: int, durability: int, deadline_ns: int, lifespan_ns: int,
             liveliness: int, lease_ns: int, avoid_ros_namespace_conventions: bool = False) -> dict[str, Any]:
    """One offered QoS profile (rmw enum values in, version-9 strings out)."""
    return {
        "history": HISTORY.get(int(history), "unknown"),
        "depth": int(depth),
        "reliability": RELIABILITY.get(int(reliability), "unknown"),
        "durability": DURABILITY.get(int(durability), "unknown"),
        "deadline": duration_node(deadline_ns),
        "lifespan": duration_node(lifespan_ns),
        "liveliness": LIVELINESS.get(int(liveliness), "unknown"),
        "liveliness_lease_duration": duration_node(lease_ns),
        "avoid_ros_namespace_conventions": bool(avoid_ros_namespace_conventions),
    }


def qos_yaml(profiles: list[dict[str, Any]]) -> str:
    """The MCAP channel's `offered_qos_profiles` string (YAML of the same sequence)."""
    return yaml.safe_dump(profiles, default_flow_style=False, sort_keys=False).strip() if profiles else ""


@dataclass
class TopicRecord:
    """One recorded topic: rosbag2 `topic_metadata` plus its message count."""

    name: str
    type: str
    offered_qos_profiles: list[dict[str, Any]] = field(default_factory=list)
    type_description_hash: str = ""
    serialization_format: str = "cdr"
    message_count: int = 0


@dataclass
class FileRecord:
    """One storage file of the bag (a split)."""

    path: str
    starting_time: int
    duration: int
    message_count: int


def build(topics: list[TopicRecord], files: list[FileRecord], custom_data: dict[str, str] | None = None) -> dict:
    """The whole `metadata.yaml` document."""
    with_msgs = [f for f in files if f.message_count]
    start = min((f.starting_time for f in with_msgs), default=0)
    end = max((f.starting_time + f.duration for f in with_msgs), default=0)
    return {"rosbag2_bagfile_information": {
        "version": VERSION,
        "storage_identifier": STORAGE,
        "duration": {"nanoseconds": max(0, end - start)},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(t.message_count for t in topics),
        "topics_with_message_count": [
            {"topic_metadata": {"name": t.name, "type": t.type, "serialization_format": t.serialization_format,
                                "offered_qos_profiles": t.offered_qos_profiles,
                                "type_description_hash": t.type_description_hash},
             "message_count": t.message_count} for t in topics],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f.path for f in files],
        "files": [{"path": f.path, "starting_time": {"nanoseconds_since_epoch": f.starting_time},
                   "duration": {"nanoseconds": f.duration}, "message_count": f.message_count} for f in files],
        "custom_data": {str(k): str(v) for k, v in (custom_data or {}).items()},
        "ros_distro": ROS_DISTRO,
    }}


def dump(doc: dict) -> str:
    return yaml.safe_dump(doc, default_flow_style=False, sort_keys=False)


def write(bag_dir: Path, doc: dict) -> None:
    """Write metadata.yaml atomically (a kill never leaves half a file)."""
    tmp = bag_dir / "metadata.yaml.tmp"
    tmp.write_text(dump(doc))
    tmp.replace(bag_dir / "metadata.yaml")


def load(bag_dir: Path) -> dict:
    """The `rosbag2_bagfile_information` mapping, checked for what the reader needs."""
    path = bag_dir / "metadata.yaml"
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise BagError(f"{path}: not valid YAML ({exc})") from None
    except UnicodeDecodeError:
        raise BagError(f"{path}: not a text file") from None
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        raise BagError(f"{path}: no 'rosbag2_bagfile_information' mapping; not a rosbag2 metadata file")
    for key in ("version", "storage_identifier", "relative_file_paths", "topics_with_message_count"):
        if key not in info:
            raise BagError(f"{path}: missing field '{key}'")
    if info["storage_identifier"] != STORAGE:
        raise BagError(f"{path}: storage '{info['storage_identifier']}' is not supported here (only mcap)")
    if info.get("compression_mode"):
        raise BagError(f"{path}: compressed bags ({info['compression_mode']}) are not supported here")
    return info
