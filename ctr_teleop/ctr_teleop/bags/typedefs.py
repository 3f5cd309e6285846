"""Message definitions, type hashes and CDR decoding without rclpy (rosbags' ROS 2 Jazzy typestore).

Types that the typestore lacks are looked up as `.msg` files in the install prefixes
(`AMENT_PREFIX_PATH`, this interpreter's prefix) and registered on first use.
"""

from __future__ import annotations

import os
import sys
from functools import cache
from pathlib import Path
from typing import Any

from .errors import BagError


@cache
def typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _register_from_msg_files(msgtype: str) -> None:
    from rosbags.typesys import get_types_from_msg

    store = typestore()
    pending = [msgtype]
    seen: set[str] = set()
    prefixes = [*os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep), sys.prefix]
    while pending:
        name = pending.pop()
        if name in seen or name in store.fielddefs:
            continue
        seen.add(name)
        pkg, _, typ = name.split("/")
        for prefix in filter(None, prefixes):
            path = Path(prefix) / "share" / pkg / "msg" / f"{typ}.msg"
            if path.is_file():
                types = get_types_from_msg(path.read_text(), name)
                store.register(types)
                break
        else:
            raise BagError(f"message type {name}: no definition found (not a standard type and no .msg file "
                           "in AMENT_PREFIX_PATH)")


def _ensure(msgtype: str) -> None:
    if msgtype.count("/") != 2:
        raise BagError(f"message type {msgtype!r}: expected 'package/msg/Type'")
    if msgtype not in typestore().fielddefs:
        _register_from_msg_files(msgtype)


def message_definition(msgtype: str) -> tuple[str, str]:
    """(concatenated .msg definition with its dependencies, 'ros2msg') as rosbag2 stores schemas."""
    _ensure(msgtype)
    text, _ = typestore().generate_msgdef(msgtype, ros_version=2)
    return text, "ros2msg"


def type_hash(msgtype: str) -> str:
    """RIHS01 type description hash (what rosbag2 Jazzy puts in `type_description_hash`)."""
    _ensure(msgtype)
    return typestore().hash_rihs01(msgtype)


def deserialize(data: bytes, msgtype: str) -> Any:
    """A CDR message as a rosbags dataclass (fields as in the .msg, arrays as numpy)."""
    _ensure(msgtype)
    return typestore().deserialize_cdr(data, msgtype)


def serialize(msg: Any, msgtype: str) -> bytes:
    _ensure(msgtype)
    return bytes(typestore().serialize_cdr(msg, msgtype))
