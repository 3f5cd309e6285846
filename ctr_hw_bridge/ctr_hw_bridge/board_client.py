"""One GRBL board as seen by the bridge: a worker thread that streams, polls and parses.

`BoardClient` owns a `SerialTransport`. Its thread (re)connects, sends ``?`` at the poll rate
(faster while motion is queued), streams motion with character counting (never more than 127
unanswered bytes), sends commands (``$H``, ``$$``, ``$n=``) one at a time, and turns every received
line into state (`status`, `alarm`, `last_error`) and events for the owner
(`on_event(board, kind, payload)`).

Bounded look-ahead. GRBL answers ``ok`` when a line is *planned*, not when it is executed, and
its planner holds 15 blocks: streaming whole moves would queue seconds of motion the bridge can
no longer change (or stop, if it dies). So the client keeps one *target* (a new one replaces
it) and streams it as straight segments of at most ``horizon / 2`` seconds each, sending the
next only while the motion queued on the board is shorter than ``horizon``. The queue is
estimated conservatively from the planner fill in the status report (``Bf:``, which needs
``$10`` bit 1; the client sets ``$10=3`` on connect and says so) plus the lines sent since that
report. The rig therefore heads for the newest target within ``horizon`` seconds, and motion
that outlives a dead bridge lasts at most ``horizon`` plus a deceleration.

Block shaping. Targets pass through a `block_shaping.BlockShaper` first: a stream of targets
whose blocks would turn sharply (a controller's steps under tracker noise) is merged into means
over at most its ``window``, so that GRBL's planner is not held to junction speed at every block.

Resets. A banner or ``[MSG:'$H'|'$X' to unlock]`` that the client did not cause by a soft
reset of its own means the board has reset by itself (brown-out, reset button): its origin is
lost. It is reported as the event ``reset`` and the owner must require homing.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace

from .block_shaping import BlockShaper
from .grbl_protocol import (
    FEED_HOLD,
    PLANNER_BLOCKS,
    SOFT_RESET,
    STATUS_QUERY,
    Alarm,
    Banner,
    CharacterCountingStreamer,
    Error,
    Message,
    Ok,
    Setting,
    StatusReport,
    Unknown,
    encode_line,
    parse_line,
)
from .serial_transport import SerialTransport, TransportError

EventCallback = Callable[[str, str, object], None]
LineCheck = Callable[[str, object], None]  # (line, target): raises to refuse a motion line
STATUS_MASK = 3  # $10: MPos (bit 0) and planner/receive-buffer state Bf: (bit 1)
SOLICITED_WINDOW = 3.0  # s after our own soft reset in which a banner is expected
UNLOCK_MESSAGE = "'$H'|'$X' to unlock"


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
                 on_event: EventCallback | None = None, transport: SerialTransport | None = None,
                 horizon: float = 0.25, status_mask: int | None = STATUS_MASK,
                 line_check: LineCheck | None = None, shaper: BlockShaper | None = None) -> None:
        self.name = name
        self.port = port
        self.transport = transport or SerialTransport(port, baudrate, banner_timeout=banner_timeout)
        self.poll_period = 1.0 / poll_rate if poll_rate > 0 else 0.0
        self.reconnect_period = reconnect_period
        self.on_event = on_event or (lambda *_: None)
        self.streamer = CharacterCountingStreamer()
        self._lock = threading.RLock()
        self.horizon = float(horizon)
        self.status_mask = status_mask
        self.line_check = line_check
        self._target = None  # a bridge.BoardTarget: where this board must go
        self.shaper = shaper if shaper is not None else BlockShaper()
        self._queued_end: dict[str, float] | None = None  # where the motion sent so far ends
        self._segments: deque[float] = deque(maxlen=2 * PLANNER_BLOCKS)  # durations of lines sent
        self._planner_used: int | None = None  # blocks in the planner at the last report (Bf)
        self._inflight_at_report = 0
        self._sent_since_report = 0
        self._busy_until = 0.0  # time model of the queue when no Bf is reported
        self._position_epoch = 0.0  # reports older than this predate a hold/reset
        self._solicited_until = 0.0
        self.unsolicited_resets = 0
        self.wco: tuple[float, ...] | None = None
        self.config_note: str | None = None
        self._config_event: tuple[str, str] | None = None  # reported once the board is connected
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
                period = self.poll_interval
                if period and now >= self._next_poll:
                    self.transport.write(STATUS_QUERY)
                    self._next_poll = now + period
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
            self._drop_motion()
            self.connect_error = None
            self.alarm = None
            self.status = None
            self.wco = None
            self.banner_time = time.monotonic()
            self.banners += 1
            self._solicited_until = time.monotonic() + 0.5
        for line in self.transport.early_lines:
            self._handle(line)
        if self.status_mask is not None:  # before anyone else may send: the board is ours alone
            try:
                self._configure_status_mask()
            except TransportError as exc:
                self.transport.close()
                self.connect_error = f"configuring $10: {exc}"
                self.on_event(self.name, "connect_failed", self.connect_error)
                return
        with self._lock:
            self.connected = True
        self.on_event(self.name, "connected", self.transport.banner)
        if self.config_note and self._config_event:
            self.on_event(self.name, *self._config_event)

    def _configure_status_mask(self) -> None:
        """Read ``$10`` and set it to `status_mask` if it differs (before anything else is sent)."""
        replies = self._exchange("$$")
        current = next((int(r.value) for r in replies if isinstance(r, Setting) and r.number == 10), None)
        self._config_event = None
        if current == self.status_mask:
            self.config_note = f"status mask $10={current} as required"
            return
        answer = self._exchange(f"$10={self.status_mask}")
        if answer and isinstance(answer[-1], Ok):
            self.config_note = (f"status mask $10 was {current}; set to {self.status_mask} "
                                "(MPos and planner state in every report)")
            self._config_event = ("configured", self.config_note)
        else:
            self.config_note = (f"status mask $10={current} and the board refused $10={self.status_mask}: "
                                "positions from WPos+WCO, queue estimated from time")
            self._config_event = ("config_failed", self.config_note)

    def _exchange(self, line: str, timeout: float = 2.0) -> list:
        """Send one line directly and collect the replies up to its ok/error (connect time only)."""
        self.transport.write(encode_line(line))
        out: list = []
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            raw = self.transport.readline()
            if raw is None or not raw.strip():
                continue
            reply = parse_line(raw)
            if isinstance(reply, (Setting, Ok, Error)):
                out.append(reply)
                if not isinstance(reply, Setting):
                    break
            else:
                self._handle(raw)
        return out

    def _lost(self, reason: str) -> None:
        with self._lock:
            self.connected = False
            self.status = None
            self.streamer.reset()
            self._drop_motion()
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
    def submit_target(self, target) -> None:
        """Head for ``target`` (a `bridge.BoardTarget`), replacing the previous one; streamed by `pump`."""
        with self._lock:
            self.shaper.submit(target, time.monotonic())
        self.pump()

    def clear_motion(self) -> None:
        """Forget the target (what is already on the board still runs: use `halt` to stop)."""
        with self._lock:
            self._target = None
            self.shaper.clear()

    @property
    def motion_pending(self) -> bool:
        """A target is not yet fully sent (or is held back by the shaper)."""
        with self._lock:
            return self._target is not None or self.shaper.pending

    def _drop_motion(self) -> None:
        self._target = None
        self.shaper.clear()
        self._queued_end = None
        self._segments.clear()
        self._planner_used = None
        self._sent_since_report = 0
        self._busy_until = 0.0
        self._position_epoch = time.monotonic()

    def forget_position(self) -> None:
        """After homing (or anything that moved the origin): plan from the next fresh report."""
        with self._lock:
            self._drop_motion()

    def planned_position(self) -> tuple[float, float, float] | None:
        """Machine position (X, Y, Z) where the motion sent so far ends, else the latest fresh report."""
        with self._lock:
            end = self._queued_end or self._machine_now()
            st = self.status
            if end is None or st is None or st.mpos is None:
                return None
            full = dict(zip("XYZ", st.mpos, strict=False))
            full.update(end)
            return tuple(full[a] for a in "XYZ")

    def queued_time(self) -> float:
        """Conservative estimate (s) of the motion planned on the board and not yet executed."""
        with self._lock:
            n = len(self._segments)
            if self._planner_used is not None:
                n = min(n, self._planner_used + self._inflight_at_report + self._sent_since_report)
                return sum(list(self._segments)[len(self._segments) - n:])
            return max(0.0, self._busy_until - time.monotonic())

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
        """Send a real-time byte at once (False if not connected); a soft reset forgets all motion."""
        with self._lock:
            if not self.connected:
                return False
            if byte == SOFT_RESET:
                self._drop_motion()
                self._solicited_until = time.monotonic() + SOLICITED_WINDOW
            elif byte == FEED_HOLD:
                self._drop_motion()
            try:
                self.transport.write(byte)
            except TransportError as exc:
                self._lost(str(exc))
                return False
        return True

    def halt(self) -> bool:
        """Drop the target and feed-hold ('!') in one step, so no further line can follow."""
        return self.realtime(FEED_HOLD)

    def soft_reset(self) -> bool:
        """0x18: flushes GRBL's planner (at rest the position is kept); its banner is expected."""
        return self.realtime(SOFT_RESET)

    def reset_and_wait(self, timeout: float = 3.0, tries: int = 3) -> bool:
        """Soft reset until the banner comes back (GRBL drops a reset sent while it reports an alarm)."""
        for _ in range(tries):
            t0 = time.monotonic()
            if not self.soft_reset():
                return False
            if self.wait_banner(t0, timeout / tries):
                return True
        return False

    def _machine_now(self) -> dict[str, float] | None:
        st = self.status
        if st is None or st.mpos is None or self.status_time <= self._position_epoch:
            return None
        return {a: float(v) for a, v in zip("XYZ", st.mpos, strict=False)}

    def _next_segment(self) -> bool:
        """Send the next segment of the target if the queue is short enough; True if one went out."""
        from .bridge import segment_line  # bridge imports nothing of this module at import time

        start = self._queued_end or self._machine_now()
        queued = self.queued_time()
        goal = self.shaper.goal(start, queued, time.monotonic())
        if goal is not None:
            self._target = goal
        target = self._target
        if target is None or queued >= self.horizon:
            return False
        if start is None:
            return False  # wait for a fresh report of where the board is
        start = {a: start[a] for a in target.axes}
        try:
            seg = segment_line(start, target, target.feed / 60.0 * self.horizon / 2.0)
            if seg is None:
                self._target = None
                return False
            line, end, duration = seg
            if not self.streamer.can_send(line):
                return False
            if self.line_check is not None:
                self.line_check(line, target)
        except Exception as exc:  # refused by the check: never send it, say why
            self._target = None
            self.on_event(self.name, "refused", f"motion line refused: {exc}")
            return False
        self._write_line(line)
        self._queued_end = end
        self._segments.append(duration)
        self._sent_since_report += 1
        now = time.monotonic()
        self._busy_until = max(now, self._busy_until) + duration
        self.motion_sent_log.append((now, line))
        if len(self.motion_sent_log) > 5000:
            del self.motion_sent_log[:1000]
        return True

    def pump(self) -> None:
        """Send what may be sent now: a queued command (alone), else segments of the target."""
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
                while self._next_segment():
                    pass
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
        unsolicited = False
        with self._lock:
            if isinstance(reply, Message) and UNLOCK_MESSAGE in reply.text:
                unsolicited = time.monotonic() > self._solicited_until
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
                reply = self._with_machine_position(reply)
                self.status = reply
                self.status_time = time.monotonic()
                if reply.planner_free is not None:
                    self._planner_used = max(0, PLANNER_BLOCKS - reply.planner_free)
                    self._inflight_at_report = self.streamer.lines_in_flight
                    self._sent_since_report = 0
                if reply.state == "Idle" and self.streamer.lines_in_flight == 0 and self._target is None \
                        and not self.shaper.pending:
                    self._segments.clear()
                self.status_event.notify_all()
            elif isinstance(reply, Banner):
                self.streamer.reset()
                self._drop_motion()
                now = time.monotonic()
                unsolicited = now > self._solicited_until
                self._solicited_until = now + 0.5  # the unlock message that follows is part of it
                self.banner_time = now
                self.banners += 1
                self._fail_commands("board reset")
                self.status_event.notify_all()
            elif isinstance(reply, Alarm):
                self.alarm = reply
                self.alarm_time = time.monotonic()
            elif self._current is not None and not isinstance(reply, Unknown):
                self._current.result.output.append(reply)
        if unsolicited:
            self.unsolicited_resets += 1
            self._solicited_until = time.monotonic() + 0.5
            self.on_event(self.name, "reset", f"the board reset by itself ({line.strip()[:60]}): its origin is lost")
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

    def _with_machine_position(self, st: StatusReport) -> StatusReport:
        """Fill MPos from WPos + the latest WCO (GRBL sends WCO only every 10-30 reports)."""
        if st.wco is not None:
            self.wco = st.wco
        if st.mpos is None and st.wpos is not None and self.wco is not None:
            return replace(st, mpos=tuple(w + o for w, o in zip(st.wpos, self.wco, strict=False)))
        return st

    @property
    def poll_interval(self) -> float:
        """Status poll period: fast while motion is queued, so the look-ahead refills in time."""
        st = self.status
        if self._target is not None or self.shaper.pending or (st is not None and st.state in ("Run", "Jog", "Hold")):
            return min(self.poll_period or math.inf, self.horizon / 6.0)
        return self.poll_period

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
