"""The firmware's main loop, sans-I/O: read lines into the command queue, run them, say ok.

The loop is a generator that yields the sim time it wants to resume at (math.inf: only when
input arrives); handlers block the same way (`yield from`), exactly where Marlin blocks in
idle(). `listening` says whether the firmware also wakes when a line's end arrives.

Where a handler blocks, Marlin 1.1/2.x call idle() -> manage_inactivity() ->
get_available_commands(), which moves complete lines from the RX ring into free command-queue
slots (a slot is freed only after its command ran), so `read_while_busy` profiles read there
too, through the same line checks (errors and resends alike) and with the ok still sent after
each command. The UM2's Marlin 1.0 reads only from its main loop: while it blocks the ring
fills and then drops bytes.
"""
from __future__ import annotations

import math
import re
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import replace

import drivers.sim.commands as commands
import drivers.sim.heaters as heaters
from drivers.sim.extrusion import EXTRUDE_MINTEMP
from drivers.sim.lineproto import Accepted, LineError, LineReader, check_line
from drivers.sim.planner import Planner
from drivers.sim.profiles import PrinterSpec
from drivers.sim.record import Executed, Record

WAIT_INPUT = math.inf
_FLOAT = re.compile(r"\s*[+-]?(\d+\.?\d*|\.\d+)")
STR_ERR_STOPPED = ("Printer stopped due to errors. Fix the error and use M999 to restart. "
                   "(Temperature is reset. Set it after restarting)")


class LineSource:
    """Where the firmware reads lines from: the RX ring (serial) or an iterator (offline)."""

    def next_line(self) -> str | None:  # a complete raw line, or None when nothing is ready
        raise NotImplementedError

    def flush(self) -> None:
        pass


class Firmware:
    def __init__(self, spec: PrinterSpec, source: LineSource, emit: Callable[[str, float], None],
                 record: Record | None = None):
        self.spec = spec
        self.fw = spec.firmware
        self.machine = replace(spec.machine)
        self.source = source
        self._emit = emit
        self.record = record if record is not None else Record()
        self.hotend = heaters.hotend()
        self.bed = heaters.bed()
        self.now = 0.0
        self.on_accept: Callable[[int], None] | None = None  # line-number fault triggers
        self.spurious_resend: Callable[[], bool] = lambda: False
        self.halt_requested = False  # kill(): the simulator halts the board after this step
        self.listening = False  # the next yield also ends when a complete line arrives
        self.reset_state()

    # -- state --------------------------------------------------------------------------------
    def reset_state(self) -> None:
        """Power-on state; heaters keep their physical temperature."""
        self.planner = Planner(self.machine, self.fw)
        self.queue: deque[Accepted] = deque()
        self.last_n = 0
        x, y, z = self.machine.bed
        # Marlin believes it is at 0, 0, 0 at power-on (M114 says so); the carriage really is
        # elsewhere (first boot: mid-bed, 10 mm up), which only homing's distance feels
        was = self.position if hasattr(self, "position") else [0.0, 0.0, 0.0]
        self.carriage_offset = [w + o for w, o in zip(was, self.carriage_offset)] if hasattr(
            self, "carriage_offset") else [x / 2, y / 2, min(10.0, z)]
        self.position = [0.0, 0.0, 0.0, 0.0]
        self.unplanned = [0.0, 0.0, 0.0, 0.0]  # mm of segments too short to plan, carried on
        self.relative = False
        self.e_relative = False
        self.feedrate = 1500.0 / 60.0  # Marlin's power-on feedrate, mm/s
        self.feed_pct = 100.0
        self.autoreport_interval = 0.0
        self.autoreport_next = math.inf
        self.keepalive_interval = 2.0  # DEFAULT_KEEPALIVE_INTERVAL
        self.busy_next = math.inf
        self.stopped = False
        self.wait_broken_at = math.inf  # when an M108 reached the emergency parser
        self.extrude_min_temp = EXTRUDE_MINTEMP  # M302
        self.hotend.set_target(0.0, self.now)
        self.bed.set_target(0.0, self.now)

    def emit(self, text: str) -> None:
        self._emit(text, self.now)

    def break_wait(self, at: float) -> None:
        """M108 seen by the emergency parser at `at`: a heater wait running then ends."""
        self.wait_broken_at = min(self.wait_broken_at, at)

    def ok(self, acc: Accepted | None) -> None:
        if self.fw.advanced_ok:
            n = f" N{acc.line_number}" if acc is not None and acc.line_number is not None else ""
            self.emit(f"ok{n} P{self.planner.free_slots()} B{self.fw.bufsize - len(self.queue)}")
        else:
            self.emit("ok")
        if acc is not None and acc.line_number is not None and self.spurious_resend():
            self.emit(f"Resend: {acc.line_number}")
            if self.fw.resend_ok:
                self.emit("ok")

    def request_resend(self) -> None:
        """flush_and_request_resend() / FlushSerialRequestResend()."""
        self.source.flush()
        self.emit(f"Resend: {self.last_n + 1}")
        if self.fw.resend_ok:
            self.emit("ok")

    # -- reading ------------------------------------------------------------------------------
    def read_serial(self) -> None:
        if len(self.queue) >= self.fw.read_below:
            return
        while len(self.queue) < self.fw.bufsize:
            line = self.source.next_line()
            if line is None:
                return
            result = check_line(line, self.last_n, self.fw)
            if isinstance(result, LineError):
                self.emit(f"Error:{result.message}")
                if result.resend:
                    self.request_resend()
                return
            if result.line_number is not None:
                self.last_n = result.line_number
            if self.fw.kill_on_read and line.lstrip(" ") == "M112":
                # get_serial_commands(): strcmp(command, "M112") == 0 -> kill(), before queueing
                self.emit("echo:M112 Shutdown")
                self.emit("Error:Printer halted. kill() called!")
                self.halt_requested = True
                return
            is_move = self._is_move(result.command)
            if self.stopped and is_move:
                self.emit(("Error:" if self.fw.ok_moves_on_receive else "") + STR_ERR_STOPPED)
            elif self.fw.ok_moves_on_receive and is_move:
                self.emit("ok")  # the UM2 firmware acknowledges moves as it queues them
            self.queue.append(result)
            if result.line_number is not None and self.on_accept is not None:
                self.on_accept(result.line_number)

    def _is_move(self, command: str) -> bool:
        return _g_number(command, self.fw.n_anywhere) in (0, 1, 2, 3)

    # -- the loop -----------------------------------------------------------------------------
    def main_loop(self) -> Iterator[float]:
        while True:
            self.read_serial()
            if self.halt_requested:
                self.listening = False
                yield WAIT_INPUT
                continue
            if not self.queue:
                self.listening = True
                yield WAIT_INPUT
                continue
            acc = self.queue[0]
            yield from self.execute(acc)
            if self.queue and self.queue[0] is acc:
                self.queue.popleft()

    def execute(self, acc: Accepted) -> Iterator[float]:
        entry = Executed(acc.line_number, acc.command, start=self.now)
        self.record.append(entry)
        code, params = commands.parse(acc.command)
        self.busy_next = self.now + self.keepalive_interval if (
            self.fw.keepalive and self.keepalive_interval > 0) else math.inf
        say_ok = yield from self._idle_reads(commands.run(self, code, params, acc, entry))
        self.busy_next = math.inf
        if code not in commands.MOVES or math.isnan(entry.end):
            if code not in commands.MOVES:
                entry.end = self.now
        if say_ok:
            self.ok(acc)

    def _idle_reads(self, handler: Iterator[float]) -> Iterator[float]:
        """Run a handler; each time it blocks, idle() reads serial into free queue slots
        (read_while_busy) until the handler's own wake-up time. The handler resumes only at
        that time, so its timing is the same whether lines arrive meanwhile or not."""
        while True:
            self.listening = False
            try:
                wake = next(handler)
            except StopIteration as stop:
                return stop.value
            if not self.fw.read_while_busy:
                yield wake
                continue
            self.read_serial()
            while not self.halt_requested:
                self.listening = self._has_room()
                yield wake
                if self.now >= wake:
                    break
                self.read_serial()  # woken by a line's end arriving
            if self.halt_requested:
                self.listening = False
                yield WAIT_INPUT  # the simulator drops this generator

    def _has_room(self) -> bool:
        return len(self.queue) < min(self.fw.read_below, self.fw.bufsize)

    # -- blocking helpers used by handlers ----------------------------------------------------------
    def sleep_until(self, t: float) -> Iterator[float]:
        while self.now < t:
            yield t

    def synchronize(self) -> Iterator[float]:
        """planner.synchronize(): wait until every queued move has run."""
        end = self.planner.drain_time(self.now)
        yield from self.sleep_until(end)
        self.planner.advance(self.now)

    def wait_planner_slot(self) -> Iterator[float]:
        self.planner.advance(self.now)
        while self.planner.full():
            yield max(self.now, self.planner.next_change())
            self.planner.advance(self.now)

    # -- periodic duties (idle()) ---------------------------------------------------------------
    def next_periodic(self) -> float:
        return min(self.autoreport_next, self.busy_next)

    def run_periodic(self) -> None:
        if self.now >= self.autoreport_next:
            self.emit(commands.heater_states(self))
            self.autoreport_next += self.autoreport_interval
        if self.now >= self.busy_next:
            self.emit("echo:busy: processing")
            self.busy_next += self.keepalive_interval


def _g_number(command: str, anywhere: bool) -> int | None:
    """The G number as the firmware finds it: the command word (Marlin 2), or strchr 'G' (UM2)."""
    if anywhere:
        g = command.find("G")
        if g < 0:
            return None
        m = _FLOAT.match(command, g + 1)
        return int(float(m.group())) if m else 0  # strtod() of no digits is 0
    code, _ = commands.parse(command)
    return int(code[1:]) if code.startswith("G") and code[1:].isdigit() else None
