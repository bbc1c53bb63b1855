"""The simulated printer: link + firmware + faults on one simulated clock, as discrete events.

Sans-I/O: the host side calls `host_write(data, at)` and `host_read(at)` with sim times; both
run the simulation up to `at` first. Everything that happens in between (moves finishing,
heaters warming, keepalives, auto-reports, faults) is computed at its own sim time, so results
never depend on how fast or how often the host side calls in.
"""
from __future__ import annotations

import math
import re
from dataclasses import replace

from drivers.sim.faults import FaultConfig, Faults
from drivers.sim.firmware import WAIT_INPUT, Firmware, LineSource
from drivers.sim.lineproto import LineReader
from drivers.sim.link import InboundLink, OutboundLink
from drivers.sim.profiles import PrinterSpec, load_printer_spec, with_buffers
from drivers.sim.record import Record

BOOT_TIME = 1.0  # s from reset to `start` (the bootloader waits for an upload first)
_M112 = re.compile(rb"^\s*(N\d+\s*)?M112(\D|$)")
_M108 = re.compile(rb"^\s*(N\d+\s*)?M108(\D|$)")
ERR_KILLED = "Error:Printer halted. kill() called!"
ECHO_M112 = "echo:M112 Shutdown"  # Marlin 2: kill(M112_KILL_STR) says why, then ERR_KILLED
ERR_RUNAWAY = "Error:Thermal Runaway, system stopped! Heater_ID: 0"


class SimulatorStuck(RuntimeError):
    """The event loop made no progress (a bug in the simulator, never the host's fault)."""


class _SerialSource(LineSource):
    def __init__(self, sim: "Simulator"):
        self.sim = sim

    def next_line(self) -> str | None:
        link, reader = self.sim.inbound, self.sim.reader
        link.deliver(self.sim.now)
        while link.ring:
            line = reader.feed_char(chr(link.pop()))
            if line is not None:
                return line
        return None

    def flush(self) -> None:
        self.sim.inbound.flush()
        self.sim.reader.reset()


class Simulator:
    """One simulated printer. `state` is booting, running, halted, silent or unplugged."""

    def __init__(self, printer: str | PrinterSpec = "generic_marlin", *, latency: float = 0.0,
                 baud: int | None = None, rx_buffer: int | None = None,
                 command_buffer: int | None = None, advanced_ok: bool | None = None,
                 faults: FaultConfig | None = None, boot_time: float = BOOT_TIME,
                 usb_packet: int = 0):
        spec = load_printer_spec(printer) if isinstance(printer, str) else printer
        spec = with_buffers(spec, command_buffer or spec.serial.command_buffer, advanced_ok)
        serial = replace(spec.serial, baud=baud or spec.serial.baud,
                         rx_buffer=rx_buffer or spec.serial.rx_buffer)
        self.spec = replace(spec, serial=serial)
        fw = self.spec.firmware
        self.now = 0.0
        self.boot_time = boot_time
        self.inbound = InboundLink(serial.baud, latency, serial.rx_buffer,
                                   eol=b"\r\n:" if fw.colon_ends_line else b"\r\n",
                                   usb_packet=usb_packet)
        self.outbound = OutboundLink(serial.baud, latency)
        self.faults = Faults(faults)
        self.record = Record()
        self.reader = LineReader(fw)
        self.firmware = Firmware(self.spec, _SerialSource(self), self._emit, self.record)
        self.firmware.on_accept = self._on_accept
        self.firmware.spurious_resend = self.faults.spurious_resend
        self.firmware.halt_requested = False
        self.transcript: list[tuple[float, str, str]] = []  # (sim time, "<"/">", text)
        self.keep_transcript = True
        self.state = "booting"
        self._gen = None
        self._wake = math.inf
        self._boot_done = math.inf
        self._kill_times: list[float] = []
        self._ep_line = bytearray()
        self._line_faults: list[str] = []
        self.reset()

    # -- host side ----------------------------------------------------------------------------
    def host_write(self, data: bytes, at: float) -> None:
        at = max(at, self.now)
        self.run_until(at)
        if self.state == "unplugged" or not data:
            return
        if self.keep_transcript:
            self.transcript.append((at, ">", data.decode("latin-1")))
        out = bytearray()
        for piece in data.splitlines(keepends=True):
            out += self.faults.inbound_line(piece)
        arrivals = self.inbound.send(bytes(out), at)
        if self.spec.firmware.emergency_parser:
            self._scan_emergency(bytes(out), arrivals)

    def host_read(self, at: float) -> bytes:
        self.run_until(max(at, self.now))
        return self.outbound.arrived(self.now)

    def discard_output(self, at: float) -> None:
        """No host listens up to `at`: what the board has said by then is lost, the bytes
        still in flight included (they would otherwise reach the next client)."""
        self.run_until(max(at, self.now))
        self.outbound.clear()

    def next_event_time(self) -> float:
        """The next sim time at which anything happens, output reaching the host included."""
        return min(self._next_internal(), self.outbound.next_arrival())

    def reset(self) -> None:
        """A board reset (DTR toggled on open, or the reset fault): reboot, forget everything."""
        self.state = "booting"
        self._gen = None
        self._wake = math.inf
        self._boot_done = self.now + self.boot_time
        self.firmware.now = self.now
        self.firmware.halt_requested = False
        self.firmware.reset_state()
        self.reader.reset()
        self.inbound.flush()
        self._kill_times.clear()

    # -- the event loop -----------------------------------------------------------------------
    def run_until(self, t_end: float) -> None:
        same_time_steps = 0
        last = self.now
        while True:
            t = self._next_internal()
            if t > t_end:
                break
            self._set_now(t)
            if self.now == last:
                same_time_steps += 1
                if same_time_steps > 100000:
                    raise SimulatorStuck(f"no progress at sim time {self.now:.6f}")
            else:
                same_time_steps, last = 0, self.now
            self._dispatch()
        self._set_now(t_end)

    def _set_now(self, t: float) -> None:
        if t > self.now:
            self.now = t
        self.firmware.now = self.now

    def _next_internal(self) -> float:
        t_fault = self.faults.next_timed()[0]
        if self.state == "booting":
            return min(self._boot_done, t_fault)
        if self.state != "running":
            return t_fault if self.state != "unplugged" else math.inf
        kill = self._kill_times[0] if self._kill_times else math.inf
        return min(self._firmware_wake(), self.firmware.next_periodic(), kill, t_fault)

    def _firmware_wake(self) -> float:
        """When the firmware's generator resumes: its own time, or a line's end arriving
        sooner if it is reading (its main loop waiting for input, or idle() in a handler)."""
        if self.firmware.listening:
            return min(self._wake, self.inbound.next_eol_arrival())
        return self._wake

    def _dispatch(self) -> None:
        now = self.now
        t_fault, kind = self.faults.next_timed()
        if t_fault <= now:
            self.faults.fired.add(kind)
            self._fault(kind)
            return
        if self.state == "booting":
            if now >= self._boot_done:
                self._finish_boot()
            return
        if self.state != "running":
            return
        if self._kill_times and self._kill_times[0] <= now:
            self._kill_times.pop(0)
            self._emit(ECHO_M112, now)  # kill(M112_KILL_STR): seen on the real firmware
            self._halt(ERR_KILLED)
            return
        if self.firmware.next_periodic() <= now:
            self.firmware.run_periodic()
            return
        if self._firmware_wake() <= now:
            self._step_firmware()

    def _step_firmware(self) -> None:
        wake = next(self._gen)
        self._wake = wake if wake == WAIT_INPUT else max(wake, self.now)
        if self.firmware.halt_requested:
            self._halt(None)
        while self._line_faults and self.state == "running":
            kind = self._line_faults.pop(0)
            self.faults.fired.add(kind)
            self._fault(kind)
        self._line_faults.clear()

    def _finish_boot(self) -> None:
        self.inbound.discard_until(self.now)  # the bootloader ate whatever came meanwhile
        self.state = "running"
        for line in self.spec.firmware.banner:
            self._emit(line, self.now)
        self._gen = self.firmware.main_loop()
        self._wake = self.now

    # -- faults and fatal states ------------------------------------------------------------
    def _on_accept(self, line_number: int) -> None:
        self._line_faults.extend(self.faults.line_triggers(line_number))

    def _fault(self, kind: str) -> None:
        if kind == "reset":
            self.reset()
        elif kind == "runaway" and self.state == "running":
            self._emit(ERR_RUNAWAY, self.now)
            self._halt(ERR_KILLED)
        elif kind == "unplug":
            self.state = "unplugged"
        elif kind == "silent" and self.state == "running":
            self.state = "silent"

    def _halt(self, message: str | None) -> None:
        """kill(): heaters off, steppers stopped, a dead loop until the board is reset."""
        if message:
            self._emit(message, self.now)
        self.state = "halted"
        self._gen = None
        self.firmware.planner.clear(self.now)
        self.firmware.hotend.set_target(0.0, self.now)
        self.firmware.bed.set_target(0.0, self.now)

    def _emit(self, text: str, at: float) -> None:
        if self.state in ("silent", "unplugged"):
            return
        out = self.faults.outbound_line(text)
        if out is None:
            return
        if self.keep_transcript:
            self.transcript.append((at, "<", out))
        self.outbound.send((out + "\n").encode("latin-1"), at)

    def _scan_emergency(self, data: bytes, arrivals: list[float]) -> None:
        """EMERGENCY_PARSER: the RX interrupt sees every byte (even dropped ones) and kills on
        M112 at the end of its line, whatever the main loop is busy with; M108 ends a heater
        wait the same way."""
        for byte, t in zip(data, arrivals):
            if byte in (10, 13):
                if _M112.match(bytes(self._ep_line)):
                    self._kill_times.append(t)
                elif _M108.match(bytes(self._ep_line)):
                    self.firmware.break_wait(t)  # wait_for_heatup = false, from the ISR
                self._ep_line.clear()
            else:
                self._ep_line.append(byte)
        self._kill_times.sort()
