"""The serial log: every line sent to and received from a printer, with the time, in a file.

What users of every print host ask for when a real printer misbehaves ("attach your
serial.log"). A session holds one or none (`PrinterSession.serial_log`); with none it costs a
None check per line. Written through the standard library's RotatingFileHandler (the daemon
keeps a few files of a bounded size; the CLI one file, never rotated), one line per line:

    2026-12-17 00:20:01.123 > N12 G1 X10 Y20*87
    2026-12-17 00:20:01.131 < ok
    2026-12-17 00:20:01.140 # the printer asks for line 12 again: resending

Switching it off (`close`) may race the session's thread writing a line: writes after close
are dropped, never reopening the file.
"""
from __future__ import annotations

import logging
import logging.handlers
import sys
import threading
import time
from pathlib import Path

MAX_BYTES = 5_000_000  # the daemon's per-printer log: rotated at this size
BACKUPS = 3  # serial.log.1 .. serial.log.3 kept


class SerialLog:
    def __init__(self, path: str | Path, max_bytes: int = 0, backups: int = 0) -> None:
        """Opens (appends to) `path`; raises OSError when it cannot be written."""
        self.path = Path(path)
        self._handler = logging.handlers.RotatingFileHandler(
            self.path, maxBytes=max_bytes, backupCount=backups, encoding="utf-8")
        self._handler.terminator = "\n"
        self._handler.handleError = self._failed  # (logging would print a traceback)
        self._lock = threading.Lock()
        self._closed = False
        self.lines = 0
        self.error: str | None = None  # why it stopped writing (a full disk), if it did

    def sent(self, data: bytes) -> None:
        text = data.decode("ascii", "replace")
        for line in text.splitlines():
            self._write(">", line)

    def received(self, line: str) -> None:
        self._write("<", line.rstrip("\r\n"))

    def note(self, text: str) -> None:
        """What the host did or decided (a resend, a timeout): `#` lines."""
        self._write("#", text)

    def _write(self, way: str, line: str) -> None:
        now = time.time()
        stamp = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(now))
        record = logging.makeLogRecord({"msg": f"{stamp}.{int(now % 1 * 1000):03d} {way} {line}"})
        with self._lock:
            if self._closed:
                return
            self._handler.emit(record)
            self.lines += 1

    def _failed(self, record) -> None:
        exc = sys.exc_info()[1]
        self.error = f"{self.path}: {getattr(exc, 'strerror', None) or exc}"
        self._closed = True  # under the lock already (called from emit)
        self._handler.close()

    def flush(self) -> None:
        with self._lock:
            if not self._closed:
                self._handler.flush()

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._handler.close()


def rotating(path: str | Path) -> SerialLog:
    """The daemon's per-printer log: MAX_BYTES a file, BACKUPS old files kept."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    return SerialLog(path, MAX_BYTES, BACKUPS)
