"""MCAP files (ros2 profile) written so that a killed writer leaves a readable prefix, and read leniently.

Records are encoded and decoded by the `mcap` library (https://mcap.dev): the file is a Header,
uncompressed CRC-checked chunks (schemas and channels inside the chunk of their first messages, as
rosbag2's MCAP storage plugin writes them) each followed by its message indexes, then Data End,
the summary section and the footer.

Every chunk is handed to the operating system as soon as it is closed, and chunks are closed by
size or after `flush_interval` seconds, so a writer killed with SIGKILL loses at most the messages
of the last `flush_interval`. Such a file has no Data End/summary/footer; `scan_file` reads it up to
the first incomplete record (and the complete messages of a chunk cut off mid-write), and
`McapWriter` can rewrite it.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path

from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Message, Schema
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from mcap.writer import MCAP0_MAGIC, CompressionType, Writer

MAGIC = MCAP0_MAGIC
FOOTER_SIZE = 1 + 8 + 20 + len(MAGIC)  # Footer record (opcode, length, body) and the closing magic
LIBRARY = "ctr_teleop.bags"
_MESSAGE_OVERHEAD = 1 + 8 + 22  # opcode, record length, channel id/sequence/log time/publish time

__all__ = ["MAGIC", "Channel", "McapWriter", "Message", "ScanResult", "Schema", "has_footer", "scan_file"]


class McapWriter:
    """Writes one MCAP file (ros2 profile); chunks are closed by size or age and flushed at once."""

    def __init__(self, path: Path | str, chunk_size: int = 256 * 1024, flush_interval: float = 0.2,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.path = Path(path)
        self.flush_interval = float(flush_interval)
        self._clock = clock
        self._f = self.path.open("xb")
        self._w = Writer(self._f, chunk_size=int(chunk_size), compression=CompressionType.NONE)
        self._w.start(profile="ros2", library=LIBRARY)
        self._f.flush()
        self.schemas: dict[str, int] = {}  # schema name -> id
        self.channels: dict[str, int] = {}  # topic -> channel id
        self._sequence: dict[int, int] = {}
        self.message_count = 0
        self.start = 2**64 - 1
        self.end = 0
        self._open_bytes = 0  # message bytes in the chunk being built
        self._opened = 0.0
        self._closed = False

    # --- writing --------------------------------------------------------------------------
    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = self._w.register_schema(name, encoding, data)
        self.schemas[name] = sid
        return sid

    def add_channel(self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str]) -> int:
        cid = self._w.register_channel(topic, message_encoding, schema_id, metadata)
        self.channels[topic] = cid
        self._sequence[cid] = 0
        return cid

    def write(self, channel_id: int, log_time: int, data: bytes, publish_time: int | None = None) -> None:
        """Append one serialized message; the chunk is closed (and flushed) when full or old enough."""
        if not self._open_bytes:
            self._opened = self._clock()
        seq = self._sequence[channel_id]
        self._sequence[channel_id] = seq + 1
        before = self._f.tell()
        self._w.add_message(channel_id, log_time, data, log_time if publish_time is None else publish_time,
                            seq & 0xFFFFFFFF)
        self.message_count += 1
        self.start = min(self.start, log_time)
        self.end = max(self.end, log_time)
        if self._f.tell() != before:  # the library closed the chunk because it was full
            self._f.flush()
            self._open_bytes = 0
        else:
            self._open_bytes += _MESSAGE_OVERHEAD + len(data)
            self.flush_if_due()

    def flush_if_due(self) -> None:
        """Close the open chunk if it is older than `flush_interval` (call this periodically)."""
        if self._open_bytes and self._clock() - self._opened >= self.flush_interval:
            self.flush_chunk()

    def flush_chunk(self) -> None:
        """Write the open chunk and its message indexes, and hand them to the OS."""
        self._w.flush()
        self._open_bytes = 0

    @property
    def size(self) -> int:
        """Bytes written so far, including the open chunk."""
        return self._f.tell() + self._open_bytes

    # --- closing --------------------------------------------------------------------------
    def close(self, metadata: dict[str, dict[str, str]] | None = None) -> None:
        """Write the open chunk, the metadata records, Data End, the summary section and the footer."""
        if self._closed:
            return
        self.flush_chunk()
        for name, values in (metadata or {}).items():
            self._w.add_metadata(name, values)
        self._w.finish()
        self._f.close()
        self._closed = True

    def abandon(self) -> None:
        """Close the file descriptor without a summary (what a crash leaves; for tests)."""
        self._f.close()
        self._closed = True


# --- lenient reading ----------------------------------------------------------------------
@dataclass
class ScanResult:
    """Everything readable in one MCAP file, and whether (and where) it ends early."""

    path: Path
    size: int
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    complete: bool = False
    valid_bytes: int = 0
    problem: str = ""

    @property
    def lost_bytes(self) -> int:
        return self.size - self.valid_bytes

    def add(self, record: object) -> None:
        if isinstance(record, Message):
            self.messages.append(record)
        elif isinstance(record, Channel):
            self.channels[record.id] = record
        elif isinstance(record, Schema):
            self.schemas[record.id] = record


_ERRORS = (McapError, struct.error, UnicodeDecodeError, ValueError)


def _salvage_chunk(data: bytes, res: ScanResult) -> None:
    """Messages of an uncompressed chunk cut off mid-write: every record in it that is complete."""
    try:
        (comp_len,) = struct.unpack_from("<I", data, 9 + 28)
        if comp_len:  # compressed: a cut-off chunk cannot be decompressed
            return
        records = BytesIO(data[9 + 28 + 4 + 8:])
        for rec in StreamReader(records, skip_magic=True, record_size_limit=len(data)).records:
            res.add(rec)
    except _ERRORS:
        pass


def scan_file(path: Path | str) -> ScanResult:
    """Read every complete record of an MCAP file, whether or not its writer closed it."""
    path = Path(path)
    data = path.read_bytes()
    res = ScanResult(path, len(data))
    if data[:len(MAGIC)] != MAGIC:
        res.problem = "not an MCAP file (no MCAP magic at its start)"
        return res
    f = BytesIO(data)
    res.valid_bytes = len(MAGIC)
    try:
        for rec in StreamReader(f, emit_chunks=True, record_size_limit=len(data)).records:
            if isinstance(rec, Chunk):
                try:
                    for r in breakup_chunk(rec, validate_crc=True):
                        res.add(r)
                except CRCValidationError:
                    res.problem = f"chunk at byte {res.valid_bytes} fails its CRC check"
                    return res
                except McapError as exc:
                    res.problem = f"chunk at byte {res.valid_bytes} cannot be read: {exc}"
                    return res
            else:
                res.add(rec)
            res.valid_bytes = f.tell()
            if isinstance(rec, Footer):
                res.complete = True
        res.valid_bytes = f.tell()
    except _ERRORS as exc:
        res.complete = False
        at = res.valid_bytes
        if at >= len(data):
            res.problem = "no Data End/summary/footer (the writer did not close the file)"
        elif data[at] == Opcode.CHUNK:
            _salvage_chunk(data[at:], res)
            res.problem = f"chunk at byte {at} cut off at byte {len(data)}"
        else:
            how = "cut off" if isinstance(exc, (EndOfFile, struct.error)) else f"corrupt ({exc})"
            res.problem = f"record (opcode 0x{data[at]:02x}) at byte {at} {how}"
    return res


def has_footer(path: Path | str) -> bool:
    """True if the file ends with an MCAP footer and magic (a closed file)."""
    path = Path(path)
    if path.stat().st_size < 2 * len(MAGIC) + FOOTER_SIZE:
        return False
    with path.open("rb") as f:
        head = f.read(len(MAGIC))
        f.seek(-FOOTER_SIZE, 2)
        tail = f.read()
    return head == MAGIC and tail[-len(MAGIC):] == MAGIC and tail[0] == Opcode.FOOTER
