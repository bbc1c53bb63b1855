"""pyserial URL handler for `sim://PRINTER?option=value&...` (pyserial's protocol_<scheme> rule).

    serial.protocol_handler_packages.append("drivers.sim")
    port = serial.serial_for_url("sim://ultimaker2plus?speedup=100&latency_ms=4", timeout=1)
    port.simulator.record   # what the printer executed

The port behaves like a real one: read(size) returns what arrived within `timeout` (b"" when
nothing did), opening it resets the board (DTR), and once the simulated USB cable is pulled every
read/write raises serial.SerialException. The host's baudrate setting is not checked: the link
runs at the printer's (or the `baud` option's) rate. Options are listed in drivers/sim/__init__.
"""
from __future__ import annotations

import math
import threading
import time
import urllib.parse

import serial

from drivers.sim.clock import SimClock
from drivers.sim.options import SimOptionError, SimOptions
from drivers.sim.simulator import Simulator

_MAX_WAIT = 0.05  # s of real time between looks at the clock while waiting for data


class Serial(serial.SerialBase):
    """A serial port with a simulated Marlin printer on the other end."""

    simulator: Simulator | None = None
    options: SimOptions | None = None

    def open(self) -> None:
        if self._port is None:
            raise serial.SerialException("Port must be configured before it can be used.")
        if self.is_open:
            raise serial.SerialException("Port is already open.")
        self.options = self.from_url(self.portstr)
        self._lock = threading.Condition()
        self._rx = bytearray()
        self.simulator = self.options.build()
        start = 0.0
        if not self.options.reset_on_open:  # the board has been running since long before
            start = self.simulator.boot_time + 1.0
            self.simulator.run_until(start)
            self.simulator.host_read(start)
        self.clock = SimClock(self.options.speedup, start)
        self._dtr_prev = True
        self.is_open = True
        self.reset_input_buffer()

    def close(self) -> None:
        self.is_open = False

    def from_url(self, url: str) -> SimOptions:
        parts = urllib.parse.urlsplit(url)
        if parts.scheme != "sim":
            raise serial.SerialException(
                f"expected a URL of the form sim://PRINTER[?option=value...], not {url!r}")
        options = {k: v[-1] for k, v in urllib.parse.parse_qs(parts.query,
                                                               keep_blank_values=True).items()}
        try:
            return SimOptions.parse(parts.netloc or parts.path.strip("/"), options)
        except SimOptionError as exc:
            raise serial.SerialException(f"{url}: {exc}") from None

    # -- data ---------------------------------------------------------------------------------
    def _check(self) -> None:
        if not self.is_open:
            raise serial.PortNotOpenError()
        if self.simulator.state == "unplugged":
            raise serial.SerialException(
                "device reports readiness to read but returned no data "
                "(device disconnected or multiple access on port?)")

    def _pull(self) -> None:
        self._rx += self.simulator.host_read(self.clock.now())

    @property
    def in_waiting(self) -> int:
        with self._lock:
            self._check()
            self._pull()
            return len(self._rx)

    def read(self, size: int = 1) -> bytes:
        deadline = None if self._timeout is None else time.monotonic() + self._timeout
        out = bytearray()
        with self._lock:
            while True:
                self._check()
                self._pull()
                take = self._rx[:size - len(out)]
                del self._rx[:len(take)]
                out += take
                if len(out) >= size:
                    break
                wait = _MAX_WAIT
                nxt = self.simulator.next_event_time()
                if math.isfinite(nxt):
                    wait = min(wait, self.clock.real_delay(nxt - self.clock.now()))
                if deadline is not None:
                    remaining = deadline - time.monotonic()
                    if remaining <= 0:
                        break
                    wait = min(wait, remaining)
                if wait > 0:
                    self._lock.wait(wait)
        return bytes(out)

    def write(self, data) -> int:
        with self._lock:
            self._check()
            payload = bytes(data)
            self.simulator.host_write(payload, self.clock.now())
            self._lock.notify_all()
        return len(payload)

    def reset_input_buffer(self) -> None:
        with self._lock:
            self._check()
            self._pull()
            self._rx.clear()

    def reset_output_buffer(self) -> None:
        pass  # bytes are on the wire as soon as they are written

    @property
    def out_waiting(self) -> int:
        return 0

    # -- lines --------------------------------------------------------------------------------
    def _reconfigure_port(self) -> None:
        pass

    def _update_dtr_state(self) -> None:
        """DTR going high resets the board, as the auto-reset circuit of Arduino boards does."""
        rising = self._dtr_state and not getattr(self, "_dtr_prev", True)
        self._dtr_prev = self._dtr_state
        sim = self.simulator
        if rising and sim is not None and self.options.reset_on_open and self.is_open:
            with self._lock:
                sim.run_until(self.clock.now())
                if sim.state != "unplugged":
                    sim.reset()

    def _update_rts_state(self) -> None:
        pass

    def _update_break_state(self) -> None:
        pass

    @property
    def cts(self) -> bool:
        return True

    @property
    def dsr(self) -> bool:
        return True

    @property
    def ri(self) -> bool:
        return False

    @property
    def cd(self) -> bool:
        return True
