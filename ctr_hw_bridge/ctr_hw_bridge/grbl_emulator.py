"""A GRBL 1.1 emulator: the firmware's serial protocol and motion, on a pseudo-terminal.

`GrblEmulator` is the firmware model (no I/O): feed it received bytes with `receive`, advance it
with `update`, and take what it transmits from `take_output`. `PtyEmulator` runs one on a
pseudo-terminal in a background thread, optionally symlinked to a fixed path; `main` is the
``grbl_emulator`` executable.

What is modelled (GRBL 1.1h on an Arduino Uno):

* the banner ``Grbl 1.1h ['$' for help]`` at power-up and after every 0x18 soft reset, with
  ``[MSG:'$H'|'$X' to unlock]`` when homing is enabled (power-up) or an alarm is pending;
* a 128-byte receive ring (127 usable) that silently DROPS bytes when it is full, as the real
  UART ISR does; each drop is counted in `overruns` (a correct streamer never causes one);
* one ``ok`` or ``error:N`` per line, ``\\r`` and ``\\n`` both end a line, 79-character lines,
  spaces and comments ignored, G0/G1/G4/G17/G21/G53/G54/G90/G91/G94, F, N, M2/M30;
* a 15-block planner: when it is full the line being executed waits (its ``ok`` is withheld) and
  further bytes pile up in the receive buffer;
* real-time bytes ``?`` (status), ``!`` (feed hold: decelerate to Hold:0; in Idle enter Hold:0),
  ``~`` (resume), 0x18 (soft reset: ALARM:3 if it interrupts motion), 0x85 (jog cancel);
* ``$$``, ``$n=value`` (with GRBL's validation), ``$H`` homing with simulated limit switches,
  ``$X``, ``$G``, ``$I``, ``$#``, ``$J=`` jogging, ``$`` help;
* soft limits (``$20``) raising ALARM:2 and hard limits (``$21``) raising ALARM:1, both then
  waiting for a reset (``[MSG:Reset to continue]``);
* motion along each block at the feed rate, limited per axis by ``$110-$112`` and accelerated by
  ``$120-$122``, with GRBL-style junction speeds (``$11``), reported in steps (``$100-$102``).

Machine coordinates follow GRBL's default homing direction (towards +): the switch is at
machine 0 after homing, the carriage pulls off to ``-$27``, and travel is ``[-$13x, 0]``.
Before homing the position is counted from power-up (MPos 0 wherever the carriage stood).
"""

from __future__ import annotations

import argparse
import errno
import math
import os
import select
import signal
import sys
import threading
import time
import tty
from collections import deque
from dataclasses import dataclass

from .grbl_protocol import ALARM_MEANINGS, BANNER_VERSION, PLANNER_BLOCKS, RX_BUFFER_SIZE

AXES = "XYZ"

DEFAULT_SETTINGS: dict[int, float] = {
    0: 10, 1: 25, 2: 0, 3: 0, 4: 0, 5: 0, 6: 0, 10: 1, 11: 0.010, 12: 0.002, 13: 0,
    20: 0, 21: 0, 22: 0, 23: 0, 24: 25.0, 25: 500.0, 26: 250, 27: 1.0, 30: 1000, 31: 0, 32: 0,
    100: 250.0, 101: 250.0, 102: 250.0, 110: 500.0, 111: 500.0, 112: 500.0,
    120: 10.0, 121: 10.0, 122: 10.0, 130: 200.0, 131: 200.0, 132: 200.0,
}
_INT_SETTINGS = frozenset({0, 1, 2, 3, 4, 5, 6, 10, 13, 20, 21, 22, 23, 26, 30, 31, 32})
_BOOL_SETTINGS = frozenset({4, 5, 6, 13, 20, 21, 22, 32})

HELP = "[HLP:$$ $# $G $I $N $x=val $Nx=line $J=line $SLP $C $X $H ~ ! ? ctrl-x]"


@dataclass
class _Block:
    target: list[float]  # machine position (mm), step-quantised
    unit: list[float]  # direction from the previous block's end
    length: float  # mm
    vmax: float  # mm/s along the path (feed limited by each axis' max rate)
    accel: float  # mm/s^2 along the path
    jog: bool = False


class GrblEmulator:
    """Model of one GRBL 1.1 board (3 axes), driven by `receive` / `update`; output via `take_output`.

    Parameters
    ----------
    settings: overrides of GRBL's defaults (``{100: 800.0, ...}``).
    time_scale: simulated seconds per wall-clock second (motion and homing run this much faster).
    switch_distance: per axis, how far (mm) the carriage stands below its limit switch at power-up.
    switches: per axis, whether its limit switch works (a missing one makes ``$H`` fail: ALARM:9).
    clock: wall-clock source (seconds).
    """

    def __init__(self, settings: dict[int, float] | None = None, time_scale: float = 1.0,
                 switch_distance: tuple[float, float, float] = (5.0, 5.0, 5.0),
                 switches: tuple[bool, bool, bool] = (True, True, True), clock=time.monotonic) -> None:
        self.settings = dict(DEFAULT_SETTINGS)
        self.settings.update(settings or {})
        self.time_scale = float(time_scale)
        self.switches = tuple(switches)
        self.clock = clock
        self.lock = threading.RLock()
        self._out = bytearray()
        self.overruns = 0  # received bytes lost because the receive buffer was full
        self.lines_received: list[str] = []  # every complete line the parser saw (for tests)
        self.motion_log: deque[tuple[float, list[float]]] = deque(maxlen=10000)  # (wall time, target)
        self.max_rx_used = 0
        self.realtime_log: list[tuple[float, int, str]] = []  # (wall time, byte, state before it)
        self.resets = 0
        # Physical carriage position relative to the switch (mm, switch at 0): survives resets.
        self._phys_offset = [-float(d) for d in switch_distance]
        self._forced_pins: set[str] = set()
        self._last = self.clock()
        self._power_up()

    # ----------------------------------------------------------------- state and reset
    def _power_up(self) -> None:
        self.pos = [0.0, 0.0, 0.0]  # machine position (mm)
        self.homed = False
        self.state = "Alarm" if self.settings[22] else "Idle"
        self._reset_runtime()
        self._banner()

    def _reset_runtime(self) -> None:
        self.rx: deque[int] = deque()
        self._line = bytearray()
        self._line_overflow = False
        self._pending_line: str | None = None
        self.planner: deque[_Block] = deque()
        self.speed = 0.0
        self.hold = False  # feed hold active
        self.critical = False  # hard/soft limit alarm: waiting for a reset
        self.absolute = True
        self.motion_mode = 0
        self._cancel_jog = False
        self.feed: float | None = None
        self._homing: dict | None = None
        self._dwell_until = 0.0
        self._reports = 0

    def _banner(self) -> None:
        self._emit("")
        self._emit(f"Grbl {BANNER_VERSION} ['$' for help]")
        if self.state == "Alarm":
            self._emit("[MSG:'$H'|'$X' to unlock]")

    def _emit(self, line: str) -> None:
        self._out += line.encode("ascii") + b"\r\n"

    def take_output(self) -> bytes:
        """Bytes the board has transmitted since the last call."""
        with self.lock:
            out = bytes(self._out)
            self._out.clear()
            return out

    @property
    def moving(self) -> bool:
        return self.speed > 0.0 or (bool(self.planner) and not self.hold) or self._homing is not None

    def _soft_reset(self) -> None:
        self.resets += 1
        in_motion = self._homing is not None or (self.speed > 0.0) or (
            bool(self.planner) and not self.hold and self.state in ("Run", "Jog"))
        prior = self.state
        if self._homing is not None:
            self._emit("ALARM:6")
            prior = "Alarm"
            self.homed = False
        elif in_motion:
            self._emit("ALARM:3")
            prior = "Alarm"
            self.homed = False
        elif self.critical:
            prior = "Alarm"
        self._reset_runtime()
        self.state = "Alarm" if prior in ("Alarm", "Sleep") else "Idle"
        self._banner()

    def _raise_alarm(self, code: int) -> None:
        """Critical alarm (hard/soft limit, homing failure): kill motion, wait for a reset."""
        self._emit(f"ALARM:{code}")
        if code in (1, 2):
            self._emit("[MSG:Reset to continue]")
        self.planner.clear()
        self.speed = 0.0
        self._homing = None
        self._pending_line = None
        self.rx.clear()
        self.state = "Alarm"
        self.critical = code in (1, 2)
        if code != 2:
            self.homed = False

    # ----------------------------------------------------------------- test hooks
    def press_limit_switch(self, axis: str, pressed: bool = True) -> None:
        """Simulate a limit switch closing (e.g. a carriage hitting it): ALARM:1 when $21=1."""
        with self.lock:
            if pressed:
                self._forced_pins.add(axis)
                if self.settings[21] and self.state != "Alarm":
                    self._raise_alarm(1)
            else:
                self._forced_pins.discard(axis)

    # ----------------------------------------------------------------- serial input
    def receive(self, data: bytes) -> None:
        """Bytes arriving on the UART: real-time bytes act at once; the rest fill the 128-byte ring."""
        with self.lock:
            self._advance()
            for b in data:
                if b in (0x21, 0x7E, 0x18, 0x85):
                    self.realtime_log.append((self.clock(), b, self.state))
                if b == 0x3F:
                    self._status_report()
                elif b == 0x21:
                    self._feed_hold()
                elif b == 0x7E:
                    self._cycle_start()
                elif b == 0x18:
                    self._soft_reset()
                elif b == 0x85:
                    self._jog_cancel()
                elif b >= 0x80:
                    pass  # overrides and other extended real-time commands: ignored
                elif len(self.rx) >= RX_BUFFER_SIZE - 1:
                    self.overruns += 1
                else:
                    self.rx.append(b)
                    self.max_rx_used = max(self.max_rx_used, len(self.rx))
                    self._process()  # the main loop keeps up with the UART unless it is blocked

    def update(self) -> None:
        """Advance motion to the current time and execute buffered lines as the planner frees."""
        with self.lock:
            self._advance()
            self._process()

    def _process(self) -> None:
        while True:
            if self.critical or self._homing is not None:
                return  # waiting for a reset / inside the (blocking) homing cycle
            if self._pending_line is not None:
                if not self._execute(self._pending_line):
                    return
                self._pending_line = None
                continue
            if not self.rx:
                return
            c = self.rx.popleft()
            if c in (0x0A, 0x0D):
                raw = self._line.decode("ascii", "replace")
                overflow = self._line_overflow
                self._line.clear()
                self._line_overflow = False
                self.lines_received.append(raw)
                if overflow:
                    self._emit("error:11")
                    continue
                if not self._execute(raw):
                    self._pending_line = raw
                    return
            elif c > 0x20:
                if len(self._line) >= 79:
                    self._line_overflow = True
                else:
                    self._line.append(c)

    # ----------------------------------------------------------------- real-time commands
    def _feed_hold(self) -> None:
        if self.state == "Run":
            self.hold = True
            self.state = "Hold"
        elif self.state == "Idle":
            self.hold = True
            self.state = "Hold"
        elif self.state == "Jog":
            self._jog_cancel()

    def _cycle_start(self) -> None:
        if self.state == "Hold" and self.speed == 0.0:
            self.hold = False
            self.state = "Run" if self.planner else "Idle"

    def _jog_cancel(self) -> None:
        if self.state == "Jog":
            # decelerate then drop the jog blocks
            self.hold = True
            self._cancel_jog = True

    def _status_report(self) -> None:
        st = self.state
        if st == "Hold":
            st = "Hold:0" if self.speed == 0.0 else "Hold:1"
        steps = [self.settings[100 + k] for k in range(3)]
        mpos = [round(p * s) / s for p, s in zip(self.pos, steps, strict=True)]
        parts = [st, "MPos:" + ",".join(f"{v:.3f}" for v in mpos)]
        if int(self.settings[10]) & 2:
            parts.append(f"Bf:{PLANNER_BLOCKS - len(self.planner)},{RX_BUFFER_SIZE - len(self.rx)}")
        parts.append(f"FS:{round(self.speed * 60.0)},0")
        pins = "".join(a for k, a in enumerate(AXES) if self._switch_pressed(k))
        if pins:
            parts.append("Pn:" + pins)
        if self._reports % 10 == 0:
            parts.append("WCO:0.000,0.000,0.000")
        elif self._reports % 10 == 5:
            parts.append("Ov:100,100,100")
        self._reports += 1
        self._emit("<" + "|".join(parts) + ">")

    def _switch_pressed(self, k: int) -> bool:
        if AXES[k] in self._forced_pins:
            return True
        half_step = 0.5 / self.settings[100 + k]
        return self.switches[k] and self.pos[k] + self._phys_offset[k] > half_step

    # ----------------------------------------------------------------- line execution
    def _execute(self, line: str) -> bool:
        """Execute one line; False if it must wait for a planner block (nothing emitted then)."""
        text = _strip_comments(line).upper()
        if not text:
            self._emit("ok")
            return True
        if text.startswith("$"):
            return self._system(text)
        if self.state == "Alarm" or self.state == "Jog":
            self._emit("error:9")
            return True
        return self._gcode(text, jog=False)

    def _idle_or_alarm(self) -> bool:
        return self.state in ("Idle", "Alarm")

    def _system(self, text: str) -> bool:
        if text == "$":
            self._emit(HELP)
        elif text == "$$":
            if not self._idle_or_alarm():
                self._emit("error:8")
                return True
            for n in sorted(self.settings):
                v = self.settings[n]
                self._emit(f"${n}={int(v)}" if n in _INT_SETTINGS else f"${n}={v:.3f}")
        elif text == "$G":
            mode = "G1" if self.motion_mode == 1 else "G0"
            dist = "G90" if self.absolute else "G91"
            feed = self.feed or 0.0
            self._emit(f"[GC:{mode} G54 G17 G21 {dist} G94 M5 M9 T0 F{feed:g} S0]")
        elif text == "$I":
            self._emit(f"[VER:{BANNER_VERSION}.20190830:]")
            self._emit(f"[OPT:V,{PLANNER_BLOCKS},{RX_BUFFER_SIZE}]")
        elif text == "$#":
            for c in ("G54", "G55", "G56", "G57", "G58", "G59", "G28", "G30", "G92"):
                self._emit(f"[{c}:0.000,0.000,0.000]")
            self._emit("[TLO:0.000]")
            self._emit("[PRB:0.000,0.000,0.000:0]")
        elif text == "$N":
            self._emit("$N0=")
            self._emit("$N1=")
        elif text == "$X":
            if self.state == "Alarm":
                self.state = "Idle"
                self._emit("[MSG:Caution: Unlocked]")
            elif not self._idle_or_alarm():
                self._emit("error:8")
                return True
        elif text == "$H":
            if not self.settings[22]:
                self._emit("error:5")
                return True
            if not self._idle_or_alarm():
                self._emit("error:8")
                return True
            self._start_homing()
            return True  # 'ok' when the cycle completes
        elif text.startswith("$J="):
            if self.state not in ("Idle", "Jog"):
                self._emit("error:8" if self.state != "Alarm" else "error:9")
                return True
            return self._gcode(text[3:], jog=True)
        elif "=" in text and text[1:].split("=", 1)[0].isdigit():
            return self._set(text)
        else:
            self._emit("error:3")
            return True
        self._emit("ok")
        return True

    def _set(self, text: str) -> bool:
        key, _, value = text[1:].partition("=")
        n = int(key)
        if not self._idle_or_alarm():
            self._emit("error:8")
            return True
        try:
            v = float(value)
        except ValueError:
            self._emit("error:2")
            return True
        if n not in self.settings:
            self._emit("error:3")
            return True
        if v < 0:
            self._emit("error:4")
            return True
        if n == 0 and v < 3:
            self._emit("error:6")
            return True
        if n in _INT_SETTINGS:
            v = float(int(v))
        if n in _BOOL_SETTINGS:
            v = 1.0 if v else 0.0
        if n == 20 and v and not self.settings[22]:
            self._emit("error:10")
            return True
        if n in (100, 101, 102) and v <= 0:
            self._emit("error:4")
            return True
        self.settings[n] = v
        if n == 22 and not v:
            self.settings[20] = 0.0  # GRBL drops soft limits with homing
        self._emit("ok")
        return True

    def _gcode(self, text: str, jog: bool) -> bool:
        words, err = _parse_words(text)
        if err:
            self._emit(f"error:{err}")
            return True
        gs = [v for k, v in words if k == "G"]
        ms = [v for k, v in words if k == "M"]
        vals = {k: v for k, v in words if k not in "GM"}
        absolute = self.absolute
        motion = None
        machine = False
        dwell = False
        for g in gs:
            if g != int(g) and g not in (53.0,):
                self._emit("error:20")
                return True
            g = int(g)
            if g in (0, 1):
                if motion is not None:
                    self._emit("error:21")
                    return True
                motion = g
            elif g == 90:
                absolute = True
            elif g == 91:
                absolute = False
            elif g == 53:
                machine = True
            elif g == 4:
                dwell = True
            elif g in (17, 21, 54, 94):
                pass
            else:
                self._emit("error:20")
                return True
        for m in ms:
            if m not in (2.0, 30.0):
                self._emit("error:20")
                return True
        unknown = set(vals) - set("XYZFNP")
        if unknown:
            self._emit("error:20")
            return True
        if jog and (motion is not None or dwell or ms or "F" not in vals):
            self._emit("error:16")
            return True
        if dwell and "P" not in vals:
            self._emit("error:28")
            return True
        if "P" in vals and not dwell:
            self._emit("error:36")
            return True
        feed = self.feed
        if "F" in vals:
            if vals["F"] <= 0:
                self._emit("error:4" if vals["F"] < 0 else "error:22")
                return True
            feed = vals["F"]
        has_axes = any(a in vals for a in AXES)
        mode = 1 if jog else (motion if motion is not None else self.motion_mode)
        if has_axes and mode == 1 and feed is None:
            self._emit("error:22")
            return True
        if machine and not has_axes:
            self._emit("error:26")
            return True
        # Planner room for a motion (the line's ok waits until a block is free).
        if has_axes and len(self.planner) >= PLANNER_BLOCKS:
            return False
        if dwell and (self.planner or self.speed > 0):
            return False  # G4 waits for the planner to empty
        if jog:
            pass
        else:
            self.absolute = absolute
            if motion is not None:
                self.motion_mode = motion
            if "F" in vals:
                self.feed = feed
        if dwell:
            self._dwell_until = self.clock() + vals["P"] / self.time_scale
        if has_axes:
            start = list(self.planner[-1].target) if self.planner else list(self.pos)
            target = []
            for k, a in enumerate(AXES):
                if a in vals:
                    v = vals[a] if (absolute or machine) else start[k] + vals[a]
                else:
                    v = start[k]
                s = self.settings[100 + k]
                target.append(round(v * s) / s)
            if self._outside_travel(target):
                if jog:
                    self._emit("error:15")
                    return True
                self._raise_alarm(2)
                return True
            rate = feed if mode == 1 else max(self.settings[110 + k] for k in range(3))
            self._plan(start, target, rate / 60.0, jog)
            if jog:
                self.state = "Jog"
        self._emit("ok")
        return True

    def _outside_travel(self, target: list[float]) -> bool:
        if not (self.settings[20] and self.homed):
            return False
        for k in range(3):
            travel = self.settings[130 + k]
            if target[k] > 0.0 or target[k] < -travel:
                return True
        return False

    def _plan(self, start: list[float], target: list[float], feed: float, jog: bool) -> None:
        d = [t - s for t, s in zip(target, start, strict=True)]
        length = math.sqrt(sum(x * x for x in d))
        if length < 1e-9:
            return  # zero-length blocks are not planned
        unit = [x / length for x in d]
        vmax = feed
        accel = math.inf
        for k in range(3):
            u = abs(unit[k])
            if u > 1e-12:
                vmax = min(vmax, self.settings[110 + k] / 60.0 / u)
                accel = min(accel, self.settings[120 + k] / u)
        self.planner.append(_Block(target, unit, length, vmax, accel, jog))
        self.motion_log.append((self.clock(), list(target)))
        if self.state == "Idle":
            self.state = "Jog" if jog else "Run"

    # ----------------------------------------------------------------- homing
    def _start_homing(self) -> None:
        seek = self.settings[25] / 60.0
        locate = self.settings[24] / 60.0
        pulloff = self.settings[27]
        # search distance: 1.5 * max travel (GRBL); a missing switch is never found
        dists = []
        for k in range(3):
            phys = self.pos[k] + self._phys_offset[k]
            search = 1.5 * self.settings[130 + k]
            if not self.switches[k] or -phys > search:
                dists.append(None)
            else:
                dists.append(max(0.0, -phys))
        known = [x for x in dists if x is not None]
        seek_dist = max(known) if known else 0.0
        if any(x is None for x in dists):
            seek_dist = max(1.5 * self.settings[130 + k] for k in range(3))
        duration = seek_dist / seek + 2.0 * pulloff / locate + pulloff / seek
        self.state = "Home"
        self._homing = {"t0": self.clock(), "duration": duration, "start": list(self.pos), "dists": dists,
                        "fail": any(x is None for x in dists)}

    def _advance_homing(self, now: float) -> None:
        h = self._homing
        frac = min(1.0, (now - h["t0"]) * self.time_scale / h["duration"])
        for k in range(3):
            d = h["dists"][k]
            if d is not None:
                self.pos[k] = h["start"][k] + frac * d
        if frac < 1.0:
            return
        self._homing = None
        if h["fail"]:
            self._raise_alarm(9)
            return
        pulloff = self.settings[27]
        for k in range(3):
            # the switch becomes machine 0, the carriage rests at -pull-off
            self.pos[k] = -pulloff
            self._phys_offset[k] = 0.0
        self.homed = True
        self.state = "Idle"
        self._emit("ok")

    # ----------------------------------------------------------------- motion
    def _advance(self) -> None:
        now = self.clock()
        dt = (now - self._last) * self.time_scale
        self._last = now
        if self._homing is not None:
            self._advance_homing(now)
            return
        if self.critical or self.state == "Alarm":
            return
        steps = 0
        while dt > 1e-12 and steps < 100000:
            steps += 1
            h = min(dt, 0.002)
            dt -= h - self._step(h)
            if self.state == "Alarm":
                return
        if not self.planner and self.speed == 0.0:
            if self.state in ("Run", "Jog"):
                self.state = "Idle"

    def _junction_speed(self, a: _Block, b: _Block) -> float:
        c = sum(x * y for x, y in zip(a.unit, b.unit, strict=True))
        if c >= 0.999999:
            return min(a.vmax, b.vmax)
        if c <= -0.999999:
            return 0.0
        # GRBL: theta is the angle between the reversed previous direction and the next one
        sin_half = math.sqrt(max(0.0, 0.5 * (1.0 + c)))
        acc = min(a.accel, b.accel)
        v = math.sqrt(acc * self.settings[11] * sin_half / (1.0 - sin_half))
        return min(v, a.vmax, b.vmax)

    def _step(self, dt: float) -> float:
        """Advance up to dt seconds; returns time left over (when a block ends early)."""
        if not self.planner:
            self.speed = 0.0
            if self.hold and self.state == "Hold":
                pass
            return 0.0
        blk = self.planner[0]
        rem = math.sqrt(sum((t - p) ** 2 for t, p in zip(blk.target, self.pos, strict=True)))
        if self.hold:
            self.speed = max(0.0, self.speed - blk.accel * dt)
            if self.speed == 0.0:
                if self._cancel_jog:
                    self._cancel_jog = False
                    self.hold = False
                    self.planner.clear()
                    self.state = "Idle"
                    for k in range(3):
                        s = self.settings[100 + k]
                        self.pos[k] = round(self.pos[k] * s) / s
                return 0.0
            v_new = self.speed
        else:
            # exit speed of this block: backward pass over the queue
            v_exit = 0.0
            blocks = list(self.planner)
            for i in range(len(blocks) - 1, 0, -1):
                entry = min(self._junction_speed(blocks[i - 1], blocks[i]),
                            math.sqrt(v_exit * v_exit + 2.0 * blocks[i].accel * blocks[i].length))
                v_exit = entry
            v_allowed = min(blk.vmax, math.sqrt(v_exit * v_exit + 2.0 * blk.accel * rem))
            v_new = min(self.speed + blk.accel * dt, v_allowed)
            if v_new < self.speed:
                v_new = max(v_allowed, self.speed - blk.accel * dt)
        ds = 0.5 * (self.speed + v_new) * dt
        if ds >= rem - 1e-9 or rem < 1e-9:
            used = min(dt, dt * rem / ds) if ds > 0 else dt
            self.pos = list(blk.target)
            self.planner.popleft()
            self.speed = v_new if self.planner else 0.0
            if not self.planner and not self.hold:
                self.state = "Idle"
            self._check_hard_limits()
            return dt - used
        for k in range(3):
            self.pos[k] += blk.unit[k] * ds
        self.speed = v_new
        self._check_hard_limits()
        return 0.0

    def _check_hard_limits(self) -> None:
        if not self.settings[21]:
            return
        for k in range(3):
            if self._switch_pressed(k):
                self._raise_alarm(1)
                return


def _strip_comments(line: str) -> str:
    out = []
    depth = 0
    for c in line:
        if c == ";":
            break
        if c == "(":
            depth += 1
        elif c == ")":
            depth = max(0, depth - 1)
        elif depth == 0 and c > " ":
            out.append(c)
    return "".join(out)


def _parse_words(text: str) -> tuple[list[tuple[str, float]], int]:
    """G-code words of a line; (words, 0) or ([], error code)."""
    words: list[tuple[str, float]] = []
    seen: set[str] = set()
    i = 0
    while i < len(text):
        letter = text[i]
        if not letter.isalpha():
            return [], 1
        j = i + 1
        while j < len(text) and (text[j].isdigit() or text[j] in ".-+"):
            j += 1
        num = text[i + 1:j]
        try:
            value = float(num)
        except ValueError:
            return [], 2
        if letter not in "GM":
            if letter in seen:
                return [], 25
            seen.add(letter)
        words.append((letter, value))
        i = j
    return words, 0


def settings_for_board(robot, board: str) -> dict[int, float]:
    """Emulator settings as the rig's board would be configured (what the description implies)."""
    from .grbl_protocol import RigMapping

    return RigMapping(robot).expected_settings(board)


class PtyEmulator:
    """A `GrblEmulator` served on a pseudo-terminal by a background thread.

    `path` is the slave device to open with pyserial (the symlink `link` when given). `close`
    stops the thread, closes the terminal and removes the link: to the client it looks like a
    USB cable pulled out.
    """

    def __init__(self, emulator: GrblEmulator, link: str | None = None) -> None:
        self.emulator = emulator
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self.master, False)
        self.device = os.ttyname(self._slave)
        self.link = link
        if link:
            try:
                os.unlink(link)
            except FileNotFoundError:
                pass
            os.symlink(self.device, link)
        self.path = link or self.device
        self._pending = bytearray()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"grbl-emulator {self.path}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        em = self.emulator
        while not self._stop.is_set():
            timeout = 0.002 if em.moving else 0.02
            try:
                r, _, _ = select.select([self.master], [], [], timeout)
            except (OSError, ValueError):
                return
            if r:
                try:
                    data = os.read(self.master, 4096)
                except BlockingIOError:
                    data = b""
                except OSError as exc:
                    if exc.errno == errno.EIO:
                        time.sleep(0.01)
                        continue
                    return
                if data:
                    em.receive(data)
            em.update()
            self._pending += em.take_output()
            if self._pending:
                try:
                    n = os.write(self.master, bytes(self._pending))
                    del self._pending[:n]
                except BlockingIOError:
                    pass
                except OSError:
                    return
                if len(self._pending) > 65536:  # nobody reading: a UART just drops it
                    self._pending.clear()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        for fd in (self.master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
        if self.link:
            try:
                if os.path.islink(self.link) and os.readlink(self.link) == self.device:
                    os.unlink(self.link)
            except OSError:
                pass

    def __enter__(self) -> PtyEmulator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def main(argv: list[str] | None = None) -> int:
    """``grbl_emulator``: serve an emulated GRBL 1.1 board on a pseudo-terminal until interrupted."""
    p = argparse.ArgumentParser(prog="grbl_emulator", description=__doc__.split("\n\n")[0])
    p.add_argument("--link", help="symlink the pseudo-terminal to this path (e.g. /tmp/grbl_translation)")
    p.add_argument("--robot", default=None, help="configure $$ as this robot's board (name or YAML path)")
    p.add_argument("--board", choices=("translation", "rotation"), default="translation")
    p.add_argument("--time-scale", type=float, default=1.0, help="simulated seconds per second")
    p.add_argument("--switch-distance", type=float, default=5.0, help="mm below the limit switches at power-up")
    p.add_argument("--set", action="append", default=[], metavar="N=V", help="extra setting, e.g. --set 10=3")
    args = p.parse_args(argv)
    settings: dict[int, float] = {}
    if args.robot:
        from ctr_description.loader import load_robot

        settings.update(settings_for_board(load_robot(args.robot), args.board))
    for s in args.set:
        n, _, v = s.partition("=")
        settings[int(n.lstrip("$"))] = float(v)
    em = GrblEmulator(settings, time_scale=args.time_scale, switch_distance=(args.switch_distance,) * 3)
    pty = PtyEmulator(em, link=args.link)
    print(pty.path, flush=True)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    signal.signal(signal.SIGINT, lambda *_: done.set())
    try:
        while not done.wait(0.2):
            pass
    finally:
        pty.close()
    if em.overruns:
        print(f"grbl_emulator: receive buffer overrun, {em.overruns} bytes lost", file=sys.stderr)
        return 3
    return 0


__all__ = ["ALARM_MEANINGS", "DEFAULT_SETTINGS", "GrblEmulator", "PtyEmulator", "main", "settings_for_board"]

if __name__ == "__main__":
    sys.exit(main())
