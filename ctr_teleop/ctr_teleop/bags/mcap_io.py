"""MCAP files (ros2 profile) written so that a killed writer leaves a readable prefix, and read leniently.

Layout of a file written here, as rosbag2's MCAP storage plugin and the MCAP specification
(https://mcap.dev/spec) expect:

    magic, Header("ros2"), Schema/Channel records (when a topic is added),
    Chunk (uncompressed, CRC-32), its Message Index records, ... (repeated),
    Data End, summary section (Schemas, Channels, Chunk Indexes, Metadata Index, Statistics,
    Summary Offsets), Footer, magic

Every chunk is handed to the operating system (`flush`) as soon as it is closed, and chunks are
closed by size or after `flush_interval` seconds, so a writer killed with SIGKILL loses at most
the messages of the last `flush_interval`. Such a file has no Data End/summary/footer; `scan_file`
reads it record by record up to the first incomplete record and `McapWriter` can rewrite it.
"""

from __future__ import annotations

import struct
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
OP_CHUNK, OP_MESSAGE_INDEX, OP_CHUNK_INDEX = 0x06, 0x07, 0x08
OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = 0x0B, 0x0C, 0x0D, 0x0E, 0x0F
FOOTER_SIZE = 1 + 8 + 20 + len(MAGIC)
LIBRARY = "ctr_teleop.bags"

_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_MSG_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel id, sequence, log time, publish time


def _str(s: str) -> bytes:
    b = s.encode()
    return _U32.pack(len(b)) + b


def _map(d: dict[str, str]) -> bytes:
    body = b"".join(_str(k) + _str(v) for k, v in d.items())
    return _U32.pack(len(body)) + body


def _record(op: int, body: bytes) -> bytes:
    return bytes([op]) + _U64.pack(len(body)) + body


@dataclass(frozen=True)
class Schema:
    """A message type: `pkg/msg/Type`, encoding `ros2msg`, the concatenated .msg definition."""

    id: int
    name: str
    encoding: str
    data: bytes

    def record(self) -> bytes:
        return _record(OP_SCHEMA, _U16.pack(self.id) + _str(self.name) + _str(self.encoding)
                       + _U32.pack(len(self.data)) + self.data)


@dataclass(frozen=True)
class Channel:
    """A topic: its schema, `cdr` encoding and metadata (`offered_qos_profiles` as a YAML string)."""

    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]

    def record(self) -> bytes:
        return _record(OP_CHANNEL, _U16.pack(self.id) + _U16.pack(self.schema_id) + _str(self.topic)
                       + _str(self.message_encoding) + _map(self.metadata))


@dataclass
class _Chunk:
    buf: bytearray = field(default_factory=bytearray)
    start: int = 2**64 - 1
    end: int = 0
    index: dict[int, list[tuple[int, int]]] = field(default_factory=dict)
    opened: float = 0.0


class McapWriter:
    """Writes one MCAP file (ros2 profile); chunks are closed by size or age and flushed at once."""

    def __init__(self, path: Path | str, chunk_size: int = 256 * 1024, flush_interval: float = 0.2,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.path = Path(path)
        self.chunk_size = int(chunk_size)
        self.flush_interval = float(flush_interval)
        self._clock = clock
        self._f: BinaryIO = self.path.open("xb")
        self._f.write(MAGIC + _record(OP_HEADER, _str("ros2") + _str(LIBRARY)))
        self._f.flush()
        self.schemas: list[Schema] = []
        self.channels: list[Channel] = []
        self.chunk_indexes: list[bytes] = []
        self.counts: dict[int, int] = {}
        self.message_count = 0
        self.start = 2**64 - 1
        self.end = 0
        self._chunk = _Chunk()
        self._closed = False

    # --- writing --------------------------------------------------------------------------
    def add_schema(self, schema: Schema) -> None:
        self.schemas.append(schema)
        self._f.write(schema.record())

    def add_channel(self, channel: Channel) -> None:
        self.channels.append(channel)
        self.counts.setdefault(channel.id, 0)
        self._f.write(channel.record())
        self._f.flush()

    def write(self, channel_id: int, log_time: int, data: bytes, publish_time: int | None = None) -> None:
        """Append one serialized message; closes the chunk when it is full or old enough."""
        c = self._chunk
        if not c.buf:
            c.opened = self._clock()
        seq = self.counts[channel_id]
        c.index.setdefault(channel_id, []).append((log_time, len(c.buf)))
        c.buf += _MSG_HEAD.pack(OP_MESSAGE, 22 + len(data), channel_id, seq & 0xFFFFFFFF, log_time,
                                log_time if publish_time is None else publish_time)
        c.buf += data
        c.start = min(c.start, log_time)
        c.end = max(c.end, log_time)
        self.counts[channel_id] = seq + 1
        self.message_count += 1
        self.start = min(self.start, log_time)
        self.end = max(self.end, log_time)
        if len(c.buf) >= self.chunk_size or self._clock() - c.opened >= self.flush_interval:
            self.flush_chunk()

    def flush_if_due(self) -> None:
        """Close the open chunk if it is older than `flush_interval` (call this periodically)."""
        if self._chunk.buf and self._clock() - self._chunk.opened >= self.flush_interval:
            self.flush_chunk()

    def flush_chunk(self) -> None:
        """Write the open chunk and its message indexes, and hand them to the OS."""
        c = self._chunk
        if not c.buf:
            return
        data = bytes(c.buf)
        body = (_U64.pack(c.start) + _U64.pack(c.end) + _U64.pack(len(data)) + _U32.pack(zlib.crc32(data))
                + _str("") + _U64.pack(len(data)) + data)
        chunk_start = self._f.tell()
        out = bytearray(_record(OP_CHUNK, body))
        chunk_length = len(out)
        offsets: list[tuple[int, int]] = []
        for cid, entries in c.index.items():
            offsets.append((cid, chunk_start + len(out)))
            pairs = b"".join(_U64.pack(t) + _U64.pack(o) for t, o in entries)
            out += _record(OP_MESSAGE_INDEX, _U16.pack(cid) + _U32.pack(len(pairs)) + pairs)
        self._f.write(out)
        self._f.flush()
        index_map = b"".join(_U16.pack(cid) + _U64.pack(off) for cid, off in offsets)
        self.chunk_indexes.append(
            _U64.pack(c.start) + _U64.pack(c.end) + _U64.pack(chunk_start) + _U64.pack(chunk_length)
            + _U32.pack(len(index_map)) + index_map + _U64.pack(len(out) - chunk_length) + _str("")
            + _U64.pack(len(data)) + _U64.pack(len(data)))
        self._chunk = _Chunk()

    @property
    def size(self) -> int:
        """Bytes written so far, including the open chunk."""
        return self._f.tell() + len(self._chunk.buf)

    # --- closing --------------------------------------------------------------------------
    def close(self, metadata: dict[str, dict[str, str]] | None = None) -> None:
        """Write the open chunk, Data End, the summary section and the footer."""
        if self._closed:
            return
        self.flush_chunk()
        f = self._f
        meta_index = bytearray()
        for name, values in (metadata or {}).items():
            off = f.tell()
            rec = _record(OP_METADATA, _str(name) + _map(values))
            f.write(rec)
            meta_index += _record(OP_METADATA_INDEX, _U64.pack(off) + _U64.pack(len(rec)) + _str(name))
        f.write(_record(OP_DATA_END, _U32.pack(0)))
        summary_start = f.tell()
        groups: list[tuple[int, bytes]] = [
            (OP_SCHEMA, b"".join(s.record() for s in self.schemas)),
            (OP_CHANNEL, b"".join(c.record() for c in self.channels)),
            (OP_CHUNK_INDEX, b"".join(_record(OP_CHUNK_INDEX, ci) for ci in self.chunk_indexes)),
            (OP_METADATA_INDEX, bytes(meta_index)),
        ]
        counts = b"".join(_U16.pack(cid) + _U64.pack(n) for cid, n in sorted(self.counts.items()))
        start = self.start if self.message_count else 0
        stats = (_U64.pack(self.message_count) + _U16.pack(len(self.schemas)) + _U32.pack(len(self.channels))
                 + _U32.pack(0) + _U32.pack(len(metadata or {})) + _U32.pack(len(self.chunk_indexes))
                 + _U64.pack(start) + _U64.pack(self.end) + _U32.pack(len(counts)) + counts)
        groups.append((OP_STATISTICS, _record(OP_STATISTICS, stats)))
        offsets = bytearray()
        for op, blob in groups:
            if blob:
                offsets += _record(OP_SUMMARY_OFFSET, bytes([op]) + _U64.pack(f.tell()) + _U64.pack(len(blob)))
                f.write(blob)
        summary_offset_start = f.tell()
        f.write(offsets)
        f.write(_record(OP_FOOTER, _U64.pack(summary_start) + _U64.pack(summary_offset_start) + _U32.pack(0)))
        f.write(MAGIC)
        f.close()
        self._closed = True

    def abandon(self) -> None:
        """Close the file descriptor without a summary (what a crash leaves; for tests)."""
        self._f.close()
        self._closed = True


# --- lenient reading ----------------------------------------------------------------------
@dataclass
class ScannedMessage:
    channel_id: int
    log_time: int
    publish_time: int
    data: bytes


@dataclass
class ScanResult:
    """Everything readable in one MCAP file, and whether (and where) it ends early."""

    path: Path
    size: int
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[ScannedMessage] = field(default_factory=list)
    complete: bool = False
    valid_bytes: int = 0
    problem: str = ""

    @property
    def lost_bytes(self) -> int:
        return self.size - self.valid_bytes


class _Truncated(Exception):
    pass


def _take(buf: memoryview, pos: int, n: int) -> tuple[memoryview, int]:
    if pos + n > len(buf):
        raise _Truncated
    return buf[pos:pos + n], pos + n


def _read_str(buf: memoryview, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    raw, pos = _take(buf, pos + 4, n)
    return bytes(raw).decode(), pos


def _read_map(buf: memoryview, pos: int) -> tuple[dict[str, str], int]:
    (n,) = _U32.unpack_from(buf, pos)
    end = pos + 4 + n
    pos += 4
    out: dict[str, str] = {}
    while pos < end:
        k, pos = _read_str(buf, pos)
        v, pos = _read_str(buf, pos)
        out[k] = v
    return out, end


def _parse_records(buf: memoryview, res: ScanResult, base: int, top: bool) -> int:
    """Parse records from buf; return the offset after the last complete record."""
    pos = 0
    while pos < len(buf):
        if pos + 9 > len(buf):
            res.problem = f"incomplete record header at byte {base + pos}"
            return pos
        op = buf[pos]
        (length,) = _U64.unpack_from(buf, pos + 1)
        if pos + 9 + length > len(buf):
            if top and op == OP_CHUNK:
                _salvage_chunk(buf[pos + 9:], res)
            res.problem = f"record (opcode 0x{op:02x}) cut off at byte {base + len(buf)} of {base + pos + 9 + length}"
            return pos
        body = buf[pos + 9:pos + 9 + length]
        if op == OP_SCHEMA:
            (sid,) = _U16.unpack_from(body, 0)
            name, p = _read_str(body, 2)
            enc, p = _read_str(body, p)
            (n,) = _U32.unpack_from(body, p)
            res.schemas[sid] = Schema(sid, name, enc, bytes(body[p + 4:p + 4 + n]))
        elif op == OP_CHANNEL:
            cid, sid = struct.unpack_from("<HH", body, 0)
            topic, p = _read_str(body, 4)
            enc, p = _read_str(body, p)
            meta, p = _read_map(body, p)
            res.channels[cid] = Channel(cid, sid, topic, enc, meta)
        elif op == OP_MESSAGE:
            cid, _seq, log_time, pub_time = struct.unpack_from("<HIQQ", body, 0)
            res.messages.append(ScannedMessage(cid, log_time, pub_time, bytes(body[22:])))
        elif op == OP_CHUNK and top:
            (crc,) = _U32.unpack_from(body, 24)
            comp, p = _read_str(body, 28)
            (csize,) = _U64.unpack_from(body, p)
            records = body[p + 8:p + 8 + csize]
            if comp:
                res.problem = f"chunk at byte {base + pos} uses compression {comp!r}, which is not supported"
                return pos
            if crc and zlib.crc32(records) != crc:
                res.problem = f"chunk at byte {base + pos} fails its CRC check"
                return pos
            _parse_records(records, res, 0, top=False)
        elif op == OP_DATA_END and top:
            return pos + 9 + length
        pos += 9 + length
    return pos


def _salvage_chunk(body: memoryview, res: ScanResult) -> None:
    """Messages of a chunk cut off mid-write (uncompressed): every record that is complete."""
    before = res.problem
    try:
        comp, p = _read_str(body, 28)
        if not comp:
            _parse_records(body[p + 8:], res, 0, top=False)
    except (_Truncated, struct.error):
        pass
    res.problem = before


def scan_file(path: Path | str) -> ScanResult:
    """Read every complete record of an MCAP file, whether or not its writer closed it."""
    path = Path(path)
    data = path.read_bytes()
    res = ScanResult(path, len(data))
    if len(data) < len(MAGIC) or data[:len(MAGIC)] != MAGIC:
        res.problem = "not an MCAP file (no MCAP magic at its start)"
        return res
    buf = memoryview(data)[len(MAGIC):]
    try:
        end = _parse_records(buf, res, len(MAGIC), top=True)
    except (_Truncated, struct.error, UnicodeDecodeError) as exc:
        res.problem = f"corrupt record ({type(exc).__name__})"
        end = 0
    res.valid_bytes = len(MAGIC) + end
    has_footer = (len(data) >= len(MAGIC) + FOOTER_SIZE and data[-len(MAGIC):] == MAGIC
                  and data[-FOOTER_SIZE] == OP_FOOTER)
    if has_footer and not res.problem:
        res.complete = True
        res.valid_bytes = len(data)
    elif not res.problem:
        res.problem = "no Data End/summary/footer (the writer did not close the file)"
    return res


def has_footer(path: Path | str) -> bool:
    """True if the file ends with an MCAP footer and magic (a closed file)."""
    path = Path(path)
    size = path.stat().st_size
    if size < 2 * len(MAGIC) + FOOTER_SIZE:
        return False
    with path.open("rb") as f:
        head = f.read(len(MAGIC))
        f.seek(-FOOTER_SIZE, 2)
        tail = f.read()
    return head == MAGIC and tail[-len(MAGIC):] == MAGIC and tail[0] == OP_FOOTER
