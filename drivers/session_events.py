"""What a printer session tells its owner: the event dataclasses of drivers.printer, in one place.

A job's `on_event` callback receives these, on the session's thread; handle them with `match`:

    match event:
        case Progress(lines_confirmed=n): ...
        case TemperatureReading(): ...
        case LogLine(direction="received", text=text): ...
        case JobOutcome(state="done"): ...

They are plain frozen dataclasses with no behaviour, so the daemon, the CLI and the tests
import them without pulling in the session (and drivers.progress builds `Progress` without
importing drivers.printer).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from drivers.firmware_warnings import FirmwareWarning  # (the protocol's, passed on as it is)

__all__ = ["FirmwareInfo", "FirmwareWarning", "JobOutcome", "JobState", "LogLine", "Progress",
           "SessionEvent", "TemperatureReading"]

JobState = Literal["done", "cancelled", "printer_error", "connection_lost", "reset"]


@dataclass(frozen=True)
class FirmwareInfo:
    name: str  # FIRMWARE_NAME from M115, "" when it did not say
    capabilities: dict[str, bool] = field(default_factory=dict)  # Cap: lines
    raw: str = ""


@dataclass(frozen=True)
class TemperatureReading:
    time: float  # time.monotonic() when received
    hotend: float
    hotend_target: float
    bed: float | None
    bed_target: float | None


@dataclass(frozen=True)
class Progress:
    lines_confirmed: int  # job lines the firmware acknowledged
    lines_total: int | None
    layer: int | None  # from the last ;LAYER:n comment passed
    layer_count: int | None
    elapsed_s: float
    remaining_s: float | None  # from M73 R / the G-code estimate, corrected by progress


@dataclass(frozen=True)
class LogLine:
    direction: Literal["sent", "received", "info"]
    text: str


@dataclass(frozen=True)
class JobOutcome:
    """The last event of every job: how it ended and up to which line the printer confirmed."""

    state: JobState
    last_confirmed_line: int  # 1-based index into the job's lines; 0 when none confirmed
    reason: str = ""  # one line for the user when state != "done"
    elapsed_s: float = 0.0
    resends: int = 0


SessionEvent = (FirmwareInfo | TemperatureReading | Progress | LogLine | FirmwareWarning
                | JobOutcome)
