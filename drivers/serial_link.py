"""The serial port under the protocol: pyserial I/O, one reader thread, a queue of lines.

`SerialLink` opens a port (a device path or any pyserial URL, `sim://...` included) exclusively,
without the DTR pulse that resets Arduino-style boards where the platform lets us, and turns
what arrives into `(line, time)` items on a queue the owner reads; writes go straight out.
When the port disappears the queue gets a `LinkClosed` item and every write raises
ConnectionLost, so the owner learns of an unplugged cable from either side.
"""
from __future__ import annotations

import os
import queue
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from drivers.errors import ConnectionLost

BY_ID_DIR = Path("/dev/serial/by-id")
_READ_TIMEOUT = 0.05  # s a read may block, so close() is noticed quickly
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
class LinkClosed:
    """The last item a link's queue receives: why it stopped."""

    reason: str


@dataclass(frozen=True)
class PortInfo:
    device: str  # /dev/ttyUSB0
    by_id: str  # /dev/serial/by-id/usb-... (stable across replugging), "" when none
    description: str
    hwid: str


class SerialLink:
    def __init__(self, port: str, baud: int, inbox: queue.Queue | None = None) -> None:
        self.port = port
        self.baud = baud
        self.inbox: queue.Queue = inbox if inbox is not None else queue.Queue()
        self._serial = None
        self._reader: threading.Thread | None = None
        self._closing = threading.Event()
        self._write_lock = threading.Lock()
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
        self._reader = threading.Thread(target=self._read_loop, name=f"serial-{self.port}",
                                        daemon=True)
        self._reader.start()

    def write(self, data: bytes) -> None:
        port = self._serial
        if port is None or self._closing.is_set():
            raise ConnectionLost(f"{self.port} is closed")
        try:
            with self._write_lock:
                port.write(data)
        except Exception as exc:  # pyserial raises SerialException, OSError or its timeouts
            raise ConnectionLost(f"{self.port}: write failed: {_reason(exc)}") from None
        self.bytes_written += len(data)

    def close(self) -> None:
        self._closing.set()
        if self._reader is not None and self._reader is not threading.current_thread():
            self._reader.join(timeout=2.0)
        if self._serial is not None:
            try:
                self._serial.close()
            except Exception:  # closing a port that is already gone
                pass

    def _read_loop(self) -> None:
        port = self._serial
        pending = b""
        reason = "closed"
        try:
            while not self._closing.is_set():
                data = port.read(max(1, port.in_waiting))
                if not data:
                    continue
                self.bytes_read += len(data)
                now = time.monotonic()
                pending += data
                if b"\n" not in data and b"\r" not in data:
                    continue
                *lines, pending = pending.replace(b"\r", b"\n").split(b"\n")
                for raw in lines:
                    if raw:
                        self.inbox.put((raw.decode("ascii", "replace"), now))
        except Exception as exc:  # the port went away under us (USB unplugged)
            if not self._closing.is_set():
                reason = f"{self.port}: {_read_failure(exc)}"
        self.inbox.put(LinkClosed(reason))


# What a vanished tty reads as: EOF (pyserial: "device reports readiness to read but returned
# no data (device disconnected or multiple access on port?)") or, when an ioctl notices first,
# EIO, ENXIO or ENODEV; the user is told one thing for all of them.
_GONE = ("disconnected", "[Errno 5]", "[Errno 6]", "[Errno 19]", "Input/output error",
         "No such device")


def _read_failure(exc: BaseException) -> str:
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
