"""Run G-code through the simulated firmware and planner with no serial link, as fast as it can.

The host side is infinitely fast here: the command queue is refilled the moment it has room, so
the sim time that passes is the machine's own (moves, dwells, homing, heating). This is the
reference the G-code time estimate (slicer/estimate.py) is checked against; it shares no code
with the estimate.
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass

from drivers.sim.firmware import WAIT_INPUT, Firmware, LineSource
from drivers.sim.profiles import PrinterSpec, load_printer_spec, with_buffers
from drivers.sim.record import Record


@dataclass(frozen=True)
class RunResult:
    record: Record  # every command executed, in order, with sim start/end times
    total_time: float  # sim s from the first command to the last move's end
    halted: bool = False  # M112 (or kill) stopped the run early

    def time_of(self, *codes: str) -> float:
        """Sim seconds spent in commands starting with one of `codes` (e.g. "M109", "M190")."""
        return sum(e.end - e.start for e in self.record
                   if e.command.split(" ", 1)[0].upper() in codes)


class _Lines(LineSource):
    def __init__(self, lines: Iterable[str]):
        self._it: Iterator[str] = iter(lines)
        self.exhausted = False

    def next_line(self) -> str | None:
        for raw in self._it:
            text = raw.split(";", 1)[0].strip()
            if text:
                return text
        self.exhausted = True
        return None


def run_gcode(lines: Iterable[str], printer: str | PrinterSpec = "generic_marlin") -> RunResult:
    """Execute `lines` (plain G-code, comments allowed) on a simulated `printer`."""
    spec = load_printer_spec(printer) if isinstance(printer, str) else printer
    spec = with_buffers(spec, spec.serial.command_buffer)
    source = _Lines(lines)
    fw = Firmware(spec, source, emit=lambda text, at: None)
    fw.keepalive_interval = 0.0  # nobody listens; keepalives only cost time here
    fw.halt_requested = False
    loop = fw.main_loop()
    while True:
        wake = next(loop)
        if fw.halt_requested:
            break
        if wake == WAIT_INPUT:
            if source.exhausted:
                break
            continue
        if wake > fw.now:
            fw.now = wake
    end = fw.planner.drain_time(fw.now) if not fw.halt_requested else fw.now
    return RunResult(fw.record, max(end, fw.record.total_time()), fw.halt_requested)
