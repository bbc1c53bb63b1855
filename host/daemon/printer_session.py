"""What a printer worker is handed: the session it streams through (drivers.printer's
PrinterSession, or a test's fake with the same shape) and the slicer it runs STL jobs with.
"""
from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from host.config import PrinterProfile
from host.daemon.settings import PrinterSettings


class SessionLike(Protocol):
    """What the worker uses of drivers.printer.PrinterSession (see the contract there)."""

    temperatures: Any
    temperature_history: Any

    def connect(self, timeout: float = ...) -> Any: ...
    def start_job(self, lines: Any, total_lines: int | None = ..., on_event: Any = ...) -> Any: ...
    def pause(self) -> None: ...
    def resume(self) -> None: ...
    def cancel(self) -> None: ...
    def send_command(self, command: str) -> None: ...
    def close(self) -> None: ...


SessionFactory = Callable[[PrinterSettings, PrinterProfile], SessionLike]


@dataclass(frozen=True)
class SliceRequest:
    source: Path
    output: Path
    profile: str
    preset: str
    overrides: tuple[str, ...]


class SliceFailed(Exception):
    """Slicing did not produce G-code; the message is one line for the user."""


Slicer = Callable[[SliceRequest, threading.Event], None]


def open_printer_session(printer: PrinterSettings, profile: PrinterProfile) -> SessionLike:
    from drivers.printer import PrinterSession

    return PrinterSession(port=printer.port, baud=profile.serial.baud,
                          command_buffer=profile.serial.command_buffer,
                          rx_buffer=profile.serial.rx_buffer, firmware=profile.serial.firmware,
                          flow=profile.serial.flow)
