"""The serial port under the protocol: pyserial opens it, the session's own loop reads it.

`SerialLink` opens a port (a device path or any pyserial URL, `sim://...` included) exclusively,
without the DTR pulse that resets Arduino-style boards where the platform lets us. It has a
file descriptor that is readable when bytes arrive: the tty's own for a device or a pty, else
(sim://, in-process ports) the read end of a pipe one feeder thread fills from pyserial's
read(). The session waits on it with `selectors` and calls `receive(on_line)`, which reads what
arrived and hands over each complete line; there is no reader thread and no queue of lines for
a tty. A vanished port raises ConnectionLost from `receive` and from `write`, so the owner
learns of an unplugged cable from either side.
"""
from __future__ import annotations

import os
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from drivers.errors import ConnectionLost

BY_ID_DIR = Path("/dev/serial/by-id")
_READ_TIMEOUT = 0.05  # s a feeder thread's read may block, so close() is noticed quickly
_CHUNK = 4096
# what pyserial says of a tty that reads end-of-file: the device went away
_EOF_TEXT = ("device reports readiness to read but returned no data (device disconnected or "
             "multiple access on port?)")
_handlers_registered = False


def register_sim_urls() -> None:
    """Let `serial_for_url` open `sim://PRINTER?...` (pyserial's protocol_<scheme> lookup)."""
    global _handlers_registered
    if not _handlers_registered:
        import serial

        if "drivers.sim" not in serial.protocol_handler_packages:
            serial.protocol_handler_packages.append("drivers.sim")
        _handlers_registered = True


@dataclass(frozen=True)
class PortInfo:
    device: str  # /dev/ttyUSB0
    by_id: str  # /dev/serial/by-id/usb-... (stable across replugging), "" when none
    description: str
    hwid: str


class SerialLink:
    def __init__(self, port: str, baud: int) -> None:
        self.port = port
        self.baud = baud
        self._serial = None
        self._fd = -1  # the tty's descriptor, when writes go straight to it
        self._read_fd = -1  # what the session waits on: the tty, or the feeder's pipe
        self._feeder: threading.Thread | None = None
        self._feed_error = ""
        self._closing = threading.Event()
        self._write_lock = threading.Lock()
        self._pending = b""  # the start of a line whose end has not arrived
        self._tty_attrs: list | None = None  # the tty's termios, once wake_after changed it
        self._vmin = 1  # bytes that must wait before the tty reports itself readable
        self._can_gather = False  # the port is a tty the session reads directly
        self.bytes_written = 0
        self.bytes_read = 0

    @property
    def serial(self):
        """The pyserial object (a sim:// port exposes `.simulator` for tests)."""
        return self._serial

    def open(self) -> None:
        import serial

        register_sim_urls()
        try:
            port = serial.serial_for_url(self.port, baudrate=self.baud, timeout=_READ_TIMEOUT,
                                         write_timeout=5.0, exclusive=True, do_not_open=True)
            # Asked low before opening, DTR and RTS stay low where the driver allows it, so
            # opening the port does not reset the board (Linux still pulses DTR unless HUPCL
            # was cleared; the protocol copes with the banner either way).
            port.dtr = False
            port.rts = False
            port.open()
        except (serial.SerialException, OSError, ValueError) as exc:
            raise ConnectionLost(f"cannot open {self.port}: {_reason(exc)}") from None
        self._serial = port
        fd = getattr(port, "fd", None)  # pyserial's posix ports: a non-blocking descriptor
        if isinstance(fd, int) and fd >= 0:
            self._fd = self._read_fd = fd
            self._can_gather = os.isatty(fd)
        else:
            self._read_fd, write_end = os.pipe()
            self._feeder = threading.Thread(target=self._feed, args=(write_end,),
                                            name=f"serial-{self.port}", daemon=True)
            self._feeder.start()

    def fileno(self) -> int:
        """Readable when bytes arrived (or the port went away): what the session waits on."""
        return self._read_fd

    @property
    def gathering(self) -> bool:
        """The port reports itself readable only once several bytes arrived (wake_after)."""
        return self._vmin > 1

    def wake_after(self, count: int) -> None:
        """Be readable (to the session's wait) only once `count` bytes arrived, where the port
        is a tty; 0 or 1: at the first byte. Linux's n_tty reports a non-canonical tty
        readable to poll only when VMIN bytes wait (VTIME 0); a non-blocking read still
        returns whatever is there. A line begun waits for its rest, which may be shorter."""
        count = 1 if self._pending else min(max(count, 1), 255)
        if count == self._vmin or not self._can_gather:
            return
        import termios

        try:
            if self._tty_attrs is None:
                self._tty_attrs = termios.tcgetattr(self._fd)
            cc = self._tty_attrs[6]
            cc[termios.VMIN], cc[termios.VTIME] = count, 0
            termios.tcsetattr(self._fd, termios.TCSANOW, self._tty_attrs)
        except (termios.error, OSError):  # no tty after all: look at every byte
            self._can_gather = False
            return
        self._vmin = count

    def receive(self, on_line: Callable[[str, float], None], now: float,
                on_oks: Callable[[int, float], None] | None = None) -> None:
        """Read what has arrived (by `now`) and call `on_line(text, now)` for each complete
        line; a read of nothing but `ok` lines goes to `on_oks(count, now)` instead, if given.

        Raises ConnectionLost when the port is gone (end of file, or an error reading it)."""
        try:
            data = os.read(self._read_fd, _CHUNK)
        except BlockingIOError:
            return
        except OSError as exc:
            raise ConnectionLost(f"{self.port}: {_port_failure(exc)}") from None
        if not data:
            raise ConnectionLost(self._feed_error
                                 or f"{self.port}: {_port_failure(EOFError(_EOF_TEXT))}")
        self.bytes_read += len(data)
        if on_oks is not None and not self._pending and data.endswith(b"ok\n"):
            count = data.count(b"ok\n")
            if 3 * count == len(data):  # (occurrences of it cannot overlap)
                on_oks(count, now)
                return
        if b"\n" not in data and b"\r" not in data:
            self._pending += data
            return
        if self._pending:
            data = self._pending + data
        *lines, self._pending = data.replace(b"\r", b"\n").split(b"\n")
        for raw in lines:
            if raw:
                on_line(raw.decode("ascii", "replace"), now)

    def write(self, data: bytes) -> None:
        port = self._serial
        if port is None or self._closing.is_set():
            raise ConnectionLost(f"{self.port} is closed")
        try:
            with self._write_lock:
                written = 0
                if self._fd >= 0:
                    try:
                        written = os.write(self._fd, data)
                    except BlockingIOError:
                        pass
                if written < len(data):  # the tty's buffer is full: pyserial waits for room
                    port.write(data[written:])
        except Exception as exc:  # pyserial raises SerialException, OSError or its timeouts
            raise ConnectionLost(f"{self.port}: write failed: {_port_failure(exc)}") from None
        self.bytes_written += len(data)

    def close(self) -> None:
        self._closing.set()
        if self._feeder is not None and self._feeder is not threading.current_thread():
            self._feeder.join(timeout=2.0)
        if self._feeder is not None and self._read_fd >= 0:
            os.close(self._read_fd)
            self._read_fd = -1
        if self._serial is not None:
            self.wake_after(1)  # the tty as pyserial left it, for whoever opens it next
            try:
                self._serial.close()
            except Exception:  # closing a port that is already gone
                pass

    def _feed(self, write_end: int) -> None:
        """For a port with no descriptor: what pyserial reads goes into the pipe; its end,
        with the reason kept, tells the session the port is gone."""
        port = self._serial
        try:
            while not self._closing.is_set():
                data = port.read(max(1, port.in_waiting))
                if data:
                    os.write(write_end, data)
        except Exception as exc:  # the port went away under us (USB unplugged)
            if not self._closing.is_set():
                self._feed_error = f"{self.port}: {_port_failure(exc)}"
        finally:
            os.close(write_end)


# What a vanished tty reads as: EOF (pyserial: "device reports readiness to read but returned
# no data (device disconnected or multiple access on port?)") or, when an ioctl or a write
# notices first, EIO, ENXIO or ENODEV; the user is told one thing for all of them.
_GONE = ("disconnected", "[Errno 5]", "[Errno 6]", "[Errno 19]", "Input/output error",
         "No such device")


def _port_failure(exc: BaseException) -> str:
    text = _reason(exc)
    if any(sign in text for sign in _GONE):
        return f"disconnected (the port went away: unplugged or switched off?) [{text}]"
    return text


def _reason(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def list_ports() -> list[PortInfo]:
    """Serial ports with their stable /dev/serial/by-id names (what a udev rule or config uses)."""
    from serial.tools import list_ports as tools

    by_id = {}
    if BY_ID_DIR.is_dir():
        for link in sorted(BY_ID_DIR.iterdir()):
            by_id[os.path.realpath(link)] = str(link)
    ports = []
    for info in sorted(tools.comports(), key=lambda p: p.device):
        ports.append(PortInfo(info.device, by_id.get(os.path.realpath(info.device), ""),
                              info.description or "", info.hwid or ""))
    return ports
