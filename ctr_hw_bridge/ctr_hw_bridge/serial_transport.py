"""Serial link to one GRBL board (pyserial): open with the reset/banner wait, line reads, writes.

A port is a device path (``/dev/ttyACM0``, a pseudo-terminal, a symlink) or any pyserial URL
(``socket://host:port``, ``rfc2217://host:port``, ``loop://``). Every I/O failure, including the
device disappearing, is raised as `TransportError`; the caller decides when to reconnect
(``BoardClient`` retries every ``reconnect_period``).
"""

from __future__ import annotations

import threading
import time

import serial

from .grbl_protocol import SOFT_RESET, Banner, parse_line

DEFAULT_BAUD = 115200


class TransportError(IOError):
    """The serial link failed (could not open, disconnected, write/read error)."""


class SerialTransport:
    """One GRBL serial port.

    ``open()`` opens the port; an Arduino Uno resets when its port opens, so it waits up to
    ``banner_timeout`` for the ``Grbl 1.1h ['$' for help]`` banner, and if none comes (a board
    that does not auto-reset, a pseudo-terminal) sends a soft reset (0x18) and waits again.
    Lines are read with ``readline()`` (``None`` after ``timeout`` seconds without a full line).
    ``write()`` is thread-safe, so real-time bytes can be sent while another thread streams.
    """

    def __init__(self, port: str, baudrate: int = DEFAULT_BAUD, timeout: float = 0.01,
                 banner_timeout: float = 2.5, write_timeout: float = 1.0) -> None:
        self.port = port
        self.baudrate = baudrate
        self.timeout = timeout
        self.banner_timeout = banner_timeout
        self.write_timeout = write_timeout
        self._serial: serial.SerialBase | None = None
        self._buf = bytearray()
        self._wlock = threading.Lock()
        self.banner: Banner | None = None
        self.early_lines: list[str] = []  # lines that followed the banner during open()

    @property
    def is_open(self) -> bool:
        return self._serial is not None and self._serial.is_open

    def open(self, wait_banner: bool = True) -> Banner | None:
        """Open the port; with ``wait_banner`` return the banner (``TransportError`` if none came)."""
        self.close()
        try:
            self._serial = serial.serial_for_url(self.port, baudrate=self.baudrate, timeout=self.timeout,
                                                 write_timeout=self.write_timeout)
        except (serial.SerialException, OSError, ValueError) as exc:
            self._serial = None
            raise TransportError(f"cannot open {self.port}: {exc}") from exc
        self._buf.clear()
        self.banner = None
        self.early_lines = []
        if not wait_banner:
            return None
        banner = self._wait_banner(self.banner_timeout)
        if banner is None:
            self.write(SOFT_RESET)
            banner = self._wait_banner(self.banner_timeout)
        if banner is None:
            self.close()
            raise TransportError(f"no GRBL banner from {self.port} within {2 * self.banner_timeout:.1f} s")
        self.banner = banner
        return banner

    def _wait_banner(self, timeout: float) -> Banner | None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            line = self.readline()
            if line is None:
                continue
            reply = parse_line(line)
            if isinstance(reply, Banner):
                # collect what the board says right after its banner ([MSG:'$H'|'$X' to unlock])
                self.early_lines = []
                settle = time.monotonic() + 0.05
                while time.monotonic() < settle:
                    nxt = self.readline()
                    if nxt is not None and nxt.strip():
                        self.early_lines.append(nxt)
                return reply
        return None

    def readline(self) -> str | None:
        """One received line without its line ending (``\\r\\n``), or None after ``timeout``."""
        if self._serial is None:
            raise TransportError(f"{self.port} is not open")
        while True:
            nl = self._buf.find(b"\n")
            if nl >= 0:
                raw = bytes(self._buf[:nl])
                del self._buf[: nl + 1]
                return raw.rstrip(b"\r").decode("ascii", "replace")
            try:
                waiting = self._serial.in_waiting
                data = self._serial.read(max(1, waiting))
            except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
                raise TransportError(f"{self.port} disconnected: {exc}") from exc
            if not data:
                return None
            self._buf += data

    def write(self, data: bytes) -> None:
        """Send bytes (a line with its newline, or a real-time byte)."""
        with self._wlock:
            if self._serial is None:
                raise TransportError(f"{self.port} is not open")
            try:
                self._serial.write(data)
            except (serial.SerialException, serial.SerialTimeoutException, OSError) as exc:
                raise TransportError(f"write to {self.port} failed: {exc}") from exc

    def close(self) -> None:
        s, self._serial = self._serial, None
        if s is not None:
            try:
                s.close()
            except (serial.SerialException, OSError):
                pass
