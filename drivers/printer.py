"""A connected printer: the Marlin protocol (drivers.marlin) driven over a serial link.

This is the one object the CLI (`adahost print`) and the daemon both use to run a job.
CONTRACT (implemented by the streaming work; the daemon codes against exactly this):

    session = PrinterSession(port="sim://ultimaker2plus" | "/dev/ttyUSB0", baud=250000,
                             command_buffer=8, rx_buffer=128)
    info = session.connect(timeout=10.0)      # opens the port, waits for the firmware, M110, M115
    outcome = session.run_job(lines, total_lines=n, on_event=callback)   # blocks until finished
    # from other threads while run_job runs:
    session.pause(); session.resume(); session.cancel(); session.emergency_stop()
    session.send_command("M105")              # queued between job lines (OctoPrint's /command)
    session.temperatures                      # latest TemperatureReading or None
    session.temperature_history               # list of the last few hundred readings
    session.close()

`on_event` is called from the session's thread with one of the event dataclasses below; it
must return quickly (hand off to a queue). `run_job` never raises for printer faults: it
returns a JobOutcome whose `state` says how the job ended and `last_confirmed_line` where.
It raises ConnectionLost only from `connect`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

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
    state: JobState
    last_confirmed_line: int  # 1-based index into the job's lines; 0 when none confirmed
    reason: str = ""  # one line for the user when state != "done"
    elapsed_s: float = 0.0
    resends: int = 0
