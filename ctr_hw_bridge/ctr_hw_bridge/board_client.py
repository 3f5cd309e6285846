"""One GRBL board as seen by the bridge: a worker thread that streams, polls and parses.

`BoardClient` owns a `SerialTransport`. Its thread (re)connects, sends ``?`` at the poll rate,
streams motion lines with character counting (never more than 127 unanswered bytes), sends
commands (``$H``, ``$X``, ``$$``, ``$n=``) one at a time, and turns every received line into state
(`status`, `alarm`, `last_error`) and events for the owner (`on_event(board, kind, payload)`).

Motion lines go through a one-slot mailbox: a new target replaces one not yet sent, so a fast
command stream never queues up stale targets (the latest absolute target always gets sent).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from .grbl_protocol import (
    FEED_HOLD,
    SOFT_RESET,
    STATUS_QUERY,
    Alarm,
    Banner,
    CharacterCountingStreamer,
    Error,
    Ok,
    Setting,
    StatusReport,
    Unknown,
    encode_line,
    parse_line,
)
from .serial_transport import SerialTransport, TransportError

EventCallback = Callable[[str, str, object], None]


@dataclass
class CommandResult:
    """Outcome of a command line: the final ok/error and the lines it produced ($$ settings...)."""

    line: str
    reply: Ok | Error | None = None
    output: list = field(default_factory=list)
    failure: str | None = None  # transport lost, reset, timeout

    @property
    def ok(self) -> bool:
        return isinstance(self.reply, Ok)

    def describe(self) -> str:
        if self.failure:
            return f"{self.line}: {self.failure}"
        if isinstance(self.reply, Error):
            return f"{self.line}: error:{self.reply.code} ({self.reply.meaning})"
        return f"{self.line}: ok"


class _Pending:
    def __init__(self, line: str) -> None:
        self.result = CommandResult(line)
        self.done = threading.Event()
        self.sent = False


class BoardClient:
    """Connection, streaming and state of one GRBL board (see module docstring)."""

    def __init__(self, name: str, port: str, baudrate: int = 115200, poll_rate: float = 10.0,
                 banner_timeout: float = 2.5, reconnect_period: float = 1.0,
                 on_event: EventCallback | None = None, transport: SerialTransport | None = None) -> None:
        self.name = name
        self.port = port
        self.transport = transport or SerialTransport(port, baudrate, banner_timeout=banner_timeout)
        self.poll_period = 1.0 / poll_rate if poll_rate > 0 else 0.0
        self.reconnect_period = reconnect_period
        self.on_event = on_event or (lambda *_: None)
        self.streamer = CharacterCountingStreamer()
        self._lock = threading.RLock()
        self._mailbox: str | None = None
        self._commands: list[_Pending] = []
        self._current: _Pending | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.connected = False
        self.connect_error: str | None = None
        self.status: StatusReport | None = None
        self.status_time = 0.0
        self.status_event = threading.Condition(self._lock)
        self.banner_time = 0.0
        self.banners = 0
        self.alarm: Alarm | None = None
        self.alarm_time = 0.0
        self.last_error: tuple[int, str, str] | None = None  # (code, meaning, line)
        self.lines_sent = 0
        self.bytes_sent = 0
        self.max_bytes_in_flight = 0
        self.motion_sent_log: list[tuple[float, str]] = []
        self._next_poll = 0.0

    # ----------------------------------------------------------------- lifecycle
    def start(self) -> BoardClient:
        self._thread = threading.Thread(target=self._run, name=f"grbl {self.name}", daemon=True)
        self._thread.start()
        return self

    def shutdown(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
        self.transport.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            if not self.connected:
                self._connect()
                if not self.connected:
                    self._stop.wait(self.reconnect_period)
                continue
            try:
                now = time.monotonic()
                if self.poll_period and now >= self._next_poll:
                    self.transport.write(STATUS_QUERY)
                    self._next_poll = now + self.poll_period
                self.pump()
                line = self.transport.readline()
                if line is not None:
                    self._handle(line)
            except TransportError as exc:
                self._lost(str(exc))

    def _connect(self) -> None:
        try:
            self.transport.open()
        except TransportError as exc:
            if self.connect_error != str(exc):
                self.connect_error = str(exc)
                self.on_event(self.name, "connect_failed", str(exc))
            return
        with self._lock:
            self.streamer.reset()
            self._mailbox = None
            self.connected = True
            self.connect_error = None
            self.alarm = None
            self.status = None
            self.banner_time = time.monotonic()
            self.banners += 1
        self.on_event(self.name, "connected", self.transport.banner)
        for line in self.transport.early_lines:
            self._handle(line)

    def _lost(self, reason: str) -> None:
        with self._lock:
            self.connected = False
            self.status = None
            self.streamer.reset()
            self._mailbox = None
            self._fail_commands(f"connection lost ({reason})")
        self.transport.close()
        self.on_event(self.name, "disconnected", reason)

    def _fail_commands(self, why: str) -> None:
        for p in ([self._current] if self._current else []) + self._commands:
            p.result.failure = why
            p.done.set()
        self._current = None
        self._commands = []

    # ----------------------------------------------------------------- sending
    def submit_motion(self, line: str) -> None:
        """Queue an absolute motion line, replacing any not yet sent; sent as buffer room allows."""
        with self._lock:
            self._mailbox = line
        self.pump()

    def clear_motion(self) -> None:
        with self._lock:
            self._mailbox = None

    @property
    def motion_pending(self) -> bool:
        with self._lock:
            return self._mailbox is not None

    def command(self, line: str, timeout: float = 5.0) -> CommandResult:
        """Send a non-motion line once nothing else is in flight, and wait for its ok/error."""
        p = _Pending(line)
        with self._lock:
            if not self.connected:
                p.result.failure = "not connected"
                return p.result
            self._commands.append(p)
        self.pump()
        if not p.done.wait(timeout):
            p.result.failure = f"no reply within {timeout:.1f} s"
            with self._lock:
                if p in self._commands:
                    self._commands.remove(p)
        return p.result

    def realtime(self, byte: bytes) -> bool:
        """Send a real-time byte at once (False if not connected)."""
        if not self.connected:
            return False
        try:
            self.transport.write(byte)
        except TransportError as exc:
            self._lost(str(exc))
            return False
        if byte == SOFT_RESET:
            with self._lock:
                self._mailbox = None
        return True

    def feed_hold(self) -> bool:
        with self._lock:
            self._mailbox = None
        return self.realtime(FEED_HOLD)

    def pump(self) -> None:
        """Send what may be sent now: a queued command (alone), else the motion mailbox line."""
        with self._lock:
            if not self.connected:
                return
            try:
                if self._current is None and self._commands:
                    if self.streamer.lines_in_flight == 0:
                        p = self._commands.pop(0)
                        self._write_line(p.result.line)
                        p.sent = True
                        self._current = p
                    return  # commands go alone: motion waits behind them
                if self._current is not None:
                    return
                line = self._mailbox
                if line is not None and self.streamer.can_send(line):
                    self._mailbox = None
                    self._write_line(line)
                    self.motion_sent_log.append((time.monotonic(), line))
                    if len(self.motion_sent_log) > 5000:
                        del self.motion_sent_log[:1000]
            except TransportError as exc:
                self._lost(str(exc))

    def _write_line(self, line: str) -> None:
        data = encode_line(line)
        self.streamer.sent(line)
        self.transport.write(data)
        self.lines_sent += 1
        self.bytes_sent += len(data)
        self.max_bytes_in_flight = max(self.max_bytes_in_flight, self.streamer.bytes_in_flight)

    # ----------------------------------------------------------------- receiving
    def _handle(self, line: str) -> None:
        if not line.strip():
            return
        reply = parse_line(line)
        with self._lock:
            if isinstance(reply, (Ok, Error)):
                sent = self.streamer.acknowledge()
                cur = self._current
                if cur is not None and sent == cur.result.line:
                    cur.result.reply = reply
                    self._current = None
                    cur.done.set()
                if isinstance(reply, Error):
                    self.last_error = (reply.code, reply.meaning, sent or "")
            elif isinstance(reply, StatusReport):
                self.status = reply
                self.status_time = time.monotonic()
                self.status_event.notify_all()
            elif isinstance(reply, Banner):
                self.streamer.reset()
                self._mailbox = None
                self.banner_time = time.monotonic()
                self.banners += 1
                self._fail_commands("board reset")
                self.status_event.notify_all()
            elif isinstance(reply, Alarm):
                self.alarm = reply
                self.alarm_time = time.monotonic()
            elif self._current is not None and not isinstance(reply, Unknown):
                self._current.result.output.append(reply)
        if isinstance(reply, Error):
            self.on_event(self.name, "error", self.last_error)
        elif isinstance(reply, Alarm):
            self.on_event(self.name, "alarm", reply)
        elif isinstance(reply, Banner):
            self.on_event(self.name, "banner", reply)
        elif isinstance(reply, Unknown):
            self.on_event(self.name, "unknown", reply.text)
        elif isinstance(reply, StatusReport):
            self.on_event(self.name, "status", reply)
        self.pump()

    # ----------------------------------------------------------------- waiting helpers
    def wait_status(self, pred: Callable[[StatusReport], bool], timeout: float, poll: float = 0.02) -> bool:
        """Poll ``?`` quickly until a fresh status report satisfies ``pred``."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            t0 = time.monotonic()
            if not self.realtime(STATUS_QUERY):
                return False
            with self._lock:
                self.status_event.wait_for(lambda t0=t0: self.status_time > t0, timeout=poll * 5)
                st = self.status if self.status_time > t0 else None
            if st is not None and pred(st):
                return True
            time.sleep(poll)
        return False

    def wait_banner(self, after: float, timeout: float) -> bool:
        with self._lock:
            return self.status_event.wait_for(lambda: self.banner_time > after, timeout=timeout)

    def read_settings(self, timeout: float = 5.0) -> dict[int, float]:
        """``$$`` as ``{n: value}``; raises RuntimeError if the board did not answer ok."""
        res = self.command("$$", timeout)
        if not res.ok:
            raise RuntimeError(f"{self.name} board: {res.describe()}")
        return {s.number: s.value for s in res.output if isinstance(s, Setting)}
