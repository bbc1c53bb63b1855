"""A connected printer: the Marlin protocol (drivers.marlin) driven over a serial link.

This is the one object the CLI (`adahost print`) and the daemon both use to run a job:

    session = PrinterSession(port="sim://ultimaker2plus" | "/dev/ttyUSB0", baud=250000,
                             command_buffer=8, rx_buffer=128)
    info = session.connect(timeout=10.0)      # opens the port, waits for the firmware, M110, M115
    job = session.start_job(lines, total_lines=n, on_event=callback)   # returns at once
    job.wait(timeout) -> JobOutcome | None; job.progress; job.done
    job.pause(); job.resume(); job.cancel(); job.emergency_stop()      # from any thread
    session.send_command("M105")              # queued between job lines (OctoPrint's /command)
    session.temperatures                      # latest TemperatureReading or None
    session.temperature_history               # list of the last few hundred readings
    session.on_log = callback                 # optional: every LogLine, job or not (a terminal)
    session.close()

`on_event` is called from the session's thread with one of the dataclasses of
drivers.session_events; it must return quickly (hand off to a queue). A job never raises for
printer faults: its last event, and what `wait` returns, is a JobOutcome whose `state` says
how it ended and `last_confirmed_line` where. Only `connect` raises ConnectionLost.
`run_job(...)` is `start_job(...).wait()`, for scripts and benchmarks.
"""
from __future__ import annotations

import os
import select
import selectors
import threading
import time
from collections import deque
from typing import TYPE_CHECKING, Callable, Iterable

from drivers.marlin import MarlinProtocol
from drivers.errors import ConnectionLost
from drivers.marlin_events import Confirmed, JobEnded, Message, Ready, State, Temperatures
from drivers.marlin_parse import hotend_and_bed
from drivers.print_job import EventCallback, PrintJob, Steer
from drivers.reply_wait import ReplyGathering
from drivers.sent_lines import Origin
from drivers.serial_link import SerialLink
from drivers.session_events import (FirmwareInfo, FirmwareWarning, JobOutcome, JobState,
                                    LogLine, Progress, SessionEvent, TemperatureReading)

if TYPE_CHECKING:
    from drivers.serial_log import SerialLog

__all__ = ["FirmwareInfo", "FirmwareWarning", "JobOutcome", "JobState", "LogLine", "PrintJob",
           "PrinterSession", "Progress", "SessionEvent", "TemperatureReading"]

_CLOSE = object()
MAX_WAIT_S = 0.5  # the loop looks at the clock at least this often
_START_CHECK_S = 0.1  # start_job looks this often whether the session's thread still runs


class PrinterSession:
    """One printer on one port. The protocol runs on the session's own thread, which reads the
    port itself (selectors on the port and a wake-up pipe); every call from outside is handed
    to that thread, so the protocol is never touched by two threads."""

    def __init__(self, port: str, baud: int = 250000, command_buffer: int = 8,
                 rx_buffer: int = 128, *, firmware: str = "marlin2", timeout: float = 5.0,
                 long_timeout: float = 600.0, poll_interval: float = 2.0, max_probes: int = 3,
                 learn_buffer: bool = True, history: int = 300, log_traffic: bool = False,
                 flow: str | None = None) -> None:
        self.port = port
        self.baud = baud
        self.log_traffic = log_traffic
        self.protocol = MarlinProtocol(
            command_buffer, rx_buffer, firmware=firmware, timeout=timeout,
            long_timeout=long_timeout, poll_interval=poll_interval, max_probes=max_probes,
            learn_buffer=learn_buffer, flow=flow)
        self.firmware: FirmwareInfo | None = None
        self.temperatures: TemperatureReading | None = None
        self._history: deque[TemperatureReading] = deque(maxlen=history)
        # calls from other threads, run on the session's (a deque's append and popleft are
        # atomic), each followed by a byte down the wake-up pipe
        self._calls: deque = deque()
        self._wake: tuple[int, ...] = ()
        self._wake_lock = threading.Lock()
        self._link: SerialLink | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._lost: str | None = None
        self._job: PrintJob | None = None  # set by start_job, cleared by this thread
        self._job_lock = threading.Lock()
        # the firmware's replies to send_command() arrive between jobs too, when no run_job
        # callback listens; a terminal sets this (called on the session's thread: be quick)
        self.on_log: Callable[[LogLine], None] | None = None
        # every line both ways with the time (drivers.serial_log); set or cleared at any time
        self.serial_log: SerialLog | None = None
        self.gathering = ReplyGathering()  # when oks are woken for together (drivers.reply_wait)

    # ------------------------------------------------------------------ the contract

    @property
    def temperature_history(self) -> list[TemperatureReading]:
        return list(self._history)

    @property
    def link(self) -> SerialLink | None:
        """The serial link (its `.serial` is the pyserial port; sim:// exposes `.simulator`)."""
        return self._link

    @property
    def connected(self) -> bool:
        return self._ready.is_set() and self._lost is None

    def connect(self, timeout: float = 10.0) -> FirmwareInfo:
        link = SerialLink(self.port, self.baud)
        link.open()
        self._link = link
        self._wake = os.pipe()
        for fd in self._wake:
            os.set_blocking(fd, False)
        # the handshake starts before the session's thread does: no other thread touches the
        # protocol yet, and its first line goes out before any reply is read
        self.protocol.connect(time.monotonic())
        self._thread = threading.Thread(target=self._loop, name=f"printer-{self.port}",
                                        daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout) or self._lost is not None:
            reason = self._lost or (f"{self.port}: no answer from the printer within "
                                    f"{timeout:g} s (is it on, and is {self.baud} baud right?)")
            self.close()
            raise ConnectionLost(reason)
        assert self.firmware is not None
        return self.firmware

    def start_job(self, lines: Iterable[str], total_lines: int | None = None,
                  on_event: EventCallback | None = None) -> PrintJob:
        """Start streaming `lines` (read lazily) and return with the job's handle as soon as
        its first lines are on the wire (or it ended), so a cancel that follows always finds
        the job running."""
        job = PrintJob(self, lines, total_lines, on_event)
        with self._job_lock:
            if self._job is not None:
                raise RuntimeError("a job is already running on this printer")
            if not self.connected:
                job.end(JobOutcome("connection_lost", 0, self._lost or f"{self.port} is not "
                                   "connected"))
                return job
            self._job = job
        self._call(lambda now: self._start(job, now))
        thread = self._thread
        while thread is not threading.current_thread() and not job.wait_started(_START_CHECK_S):
            if thread is None or not thread.is_alive():
                break  # the loop ended: it has ended the job too
        return job

    def run_job(self, lines: Iterable[str], total_lines: int | None = None,
                on_event: EventCallback | None = None) -> JobOutcome:
        """start_job and wait for the outcome (the caller's thread blocks)."""
        outcome = self.start_job(lines, total_lines, on_event).wait()
        assert outcome is not None
        return outcome

    def steer(self, job: PrintJob, action: Steer) -> None:
        """A handle's pause/resume/cancel/emergency_stop, for that job only."""
        if action == "emergency_stop":
            if self._job is job and not job.done:
                self.emergency_stop()
            return
        self._call(lambda now: self._job is job and getattr(self.protocol, action)())

    def pause(self) -> None:
        self._call(lambda now: self.protocol.pause())

    def resume(self) -> None:
        self._call(lambda now: self.protocol.resume())

    def cancel(self) -> None:
        self._call(lambda now: self.protocol.cancel())

    def emergency_stop(self) -> None:
        """M112 straight onto the wire from the calling thread. The protocol's call is queued
        before it, so the session's thread, which runs calls before it reads, never takes the
        firmware's "kill() called" for a fault of its own."""
        self._calls.append(lambda now: self.protocol.emergency_stop(already_sent=True))
        link = self._link
        if link is not None:
            if self.serial_log is not None:
                self.serial_log.sent(b"M112\n")
            try:
                link.write(b"M112\n")
            except ConnectionLost:
                pass
        self._call(None)

    def send_command(self, command: str) -> None:
        self._call(lambda now: self.protocol.send_command(command))

    def close(self) -> None:
        self._call(_CLOSE)
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=5.0)
        if self._link is not None:
            self._link.close()
        if thread is None or not thread.is_alive():  # never under a loop that still runs
            with self._wake_lock:  # nor under a _call writing to it (its number is reused)
                for fd in self._wake:
                    os.close(fd)
                self._wake = ()

    # ------------------------------------------------------------------ the session's thread

    def _call(self, fn) -> None:
        """Run `fn(now)` on the session's thread, woken through its pipe (None: only wake it)."""
        if fn is not None:
            self._calls.append(fn)
        with self._wake_lock:
            if self._wake:
                try:
                    os.write(self._wake[1], b"!")
                except (BlockingIOError, OSError):  # a full pipe has woken it already
                    pass

    def _loop(self) -> None:
        """Wait for the port, a call or the protocol's next deadline; then let it send.

        The deadline is computed once per wake-up, after sending: poll() runs only once it has
        passed (what arrived meanwhile may have moved it earlier; then the next computation
        finds it past and the wait is 0, so poll() still runs at once)."""
        proto = self.protocol
        link = self._link
        port_fd, wake_fd = link.fileno(), self._wake[0]
        waiter = _Waiter(port_fd, wake_fd)
        gathering = self.gathering
        deadline = float("-inf")
        try:
            while True:
                # first what goes out (the handshake before anything is read), then the wait
                now = time.monotonic()
                if now >= deadline:
                    proto.poll(now)
                self._send(now)
                events = proto.events()
                if events:
                    self._dispatch(events, now)
                if self._lost is not None and proto.state is State.DISCONNECTED:
                    return
                next_at = proto.next_deadline()
                if next_at is None:
                    deadline, wait = float("inf"), MAX_WAIT_S
                else:
                    deadline, wait = next_at, min(MAX_WAIT_S, next_at - time.monotonic())
                # oks of lines that others followed onto the wire are woken for together
                gather = gathering.bytes_to_wait(proto)
                link.wake_after(gather)
                ready = waiter.wait(wait if wait > 0 else 0)
                port_ready = wake_ready = False
                for fd, _ in ready:
                    if fd == port_fd:
                        port_ready = True
                    else:
                        wake_ready = True
                # calls first: one handed over before this read (an M112 put on the wire by
                # the caller) must reach the protocol before the firmware's answer to it does
                if (wake_ready or (port_ready and self._calls)) and self._take_calls():
                    proto.connection_lost("the session was closed")
                    self._dispatch(proto.events(), time.monotonic())
                    return
                if port_ready or (not ready and link.gathering):
                    # (at a deadline, what gathered is read before silence is acted on)
                    # (the serial log may be switched on at any time: asked per read)
                    plain = self.serial_log is None and not self.log_traffic
                    try:
                        if plain:
                            link.receive(proto.receive_line, time.monotonic(),
                                         proto.receive_oks)
                        else:
                            link.receive(self._received, time.monotonic())
                    except ConnectionLost as exc:
                        waiter.forget(port_fd)
                        self._lose(str(exc))
                    gathering.woke(proto, gather)
        finally:
            waiter.close()
            self._lost = self._lost or "the printer session stopped"
            self._ready.set()  # wake a connect() that is still waiting
            job = self._job
            if job is not None:
                self._end(job, JobOutcome("connection_lost", job.lines_confirmed, self._lost))

    def _take_calls(self) -> bool:
        """Run the calls handed over; True when one of them closes the session."""
        try:
            os.read(self._wake[0], 4096)
        except BlockingIOError:
            pass
        calls = self._calls
        while calls:
            fn = calls.popleft()
            if fn is _CLOSE:
                return True
            fn(time.monotonic())
        return False

    def _received(self, text: str, at: float) -> None:
        serial_log = self.serial_log
        if serial_log is not None:
            serial_log.received(text)
        if self.log_traffic:
            self._emit(LogLine("received", text))
        self.protocol.receive_line(text, at)

    def _lose(self, reason: str) -> None:
        self._lost = reason
        self.protocol.connection_lost(reason)

    def _send(self, now: float) -> None:
        try:
            data = self.protocol.bytes_to_send(now)
        except Exception as exc:  # the job's line source failed: stop it safely
            self.protocol.cancel(f"the job's lines could not be read: {exc}")
            data = self.protocol.bytes_to_send(now)
        if not data:
            return
        serial_log = self.serial_log
        if serial_log is not None:
            serial_log.sent(data)
        if self.log_traffic:
            for line in data.decode("ascii", "replace").splitlines():
                self._emit(LogLine("sent", line))
        try:
            self._link.write(data)
        except ConnectionLost as exc:
            self._lose(str(exc))

    def _dispatch(self, events: list, now: float) -> None:
        job = self._job
        tracked = job is not None and job.tracker is not None
        confirmed = []  # the job's lines, handed over together (in order, before what follows)
        for event in events:
            if type(event) is Confirmed:  # nearly every event: one per line
                if tracked and event.line.origin is Origin.JOB:
                    confirmed.append(event.line)
                continue
            if confirmed:
                job.confirmed(confirmed, now)
                confirmed = []
            match event:
                case Temperatures():
                    self._temperatures(event)
                case Message(text=text, level=level):
                    self._emit(LogLine("info", text))
                    if self.serial_log is not None and level == "warning":
                        self.serial_log.note(text)
                case FirmwareWarning():
                    self._emit(event)
                case Ready():
                    self._on_ready(event)
                case JobEnded() if job is not None:
                    self._end(job, job.ended(event, now))
        if confirmed:
            job.confirmed(confirmed, now)

    def _on_ready(self, ready: Ready) -> None:
        if "ultimaker2" in ready.firmware_name.lower():
            self.protocol.use_firmware("um2")  # its quirks, whatever the profile said
        raw = " ".join(f"{k}:{v}" for k, v in ready.info.items())
        self.firmware = FirmwareInfo(ready.firmware_name, ready.capabilities, raw)
        self.protocol.send_command("M105")  # temperatures at once, not at the first poll
        self._ready.set()

    def _temperatures(self, event: Temperatures) -> None:
        (hotend, hotend_target), bed = hotend_and_bed(event.readings)
        last = self.temperatures
        if hotend_target is None:  # M109's wait lines carry no target: keep the last one
            hotend_target = last.hotend_target if last else 0.0
        bed_actual, bed_target = bed if bed is not None else (None, None)
        if bed_target is None and bed_actual is not None:
            bed_target = last.bed_target if last else None
        reading = TemperatureReading(event.time, hotend, hotend_target, bed_actual, bed_target)
        self.temperatures = reading
        self._history.append(reading)
        self._emit(reading)

    def _start(self, job: PrintJob, now: float) -> None:
        job.started(now)
        try:
            self.protocol.start_job(job.lines)
        except RuntimeError as exc:  # the printer is halted or still greeting
            self._end(job, JobOutcome("printer_error", 0, f"cannot start the job: {exc}"))
        self._send(now)
        job.streaming()

    def _end(self, job: PrintJob, outcome: JobOutcome) -> None:
        """The job is over: the session is free again before anyone waiting hears so."""
        with self._job_lock:
            if self._job is job:
                self._job = None
        job.end(outcome)

    def _emit(self, event: SessionEvent) -> None:
        job = self._job
        if job is not None:
            job.emit(event)
        on_log = self.on_log
        if on_log is not None and isinstance(event, LogLine):
            try:
                on_log(event)
            except Exception:  # a terminal failing must not stop the printer
                pass


class _Waiter:
    """Waits until the port or the wake-up pipe is readable: epoll where there is one (the
    selectors module around it costs a few microseconds a wake-up, at one or more per line),
    else the selectors module."""

    def __init__(self, *fds: int) -> None:
        if hasattr(select, "epoll"):
            self._epoll = select.epoll(len(fds))
            for fd in fds:
                self._epoll.register(fd, select.EPOLLIN)
            self._selector = None
        else:  # pragma: no cover - not Linux
            self._epoll = None
            self._selector = selectors.DefaultSelector()
            for fd in fds:
                self._selector.register(fd, selectors.EVENT_READ)

    def wait(self, timeout: float) -> list[tuple[int, int]]:
        """(descriptor, events) of those readable within `timeout` seconds (waiting that long
        at most); epoll's own list, as it comes."""
        if self._epoll is not None:
            return self._epoll.poll(timeout)
        return [(key.fd, events) for key, events in self._selector.select(timeout)]

    def forget(self, fd: int) -> None:
        if self._epoll is not None:
            self._epoll.unregister(fd)
        else:
            self._selector.unregister(fd)

    def close(self) -> None:
        (self._epoll or self._selector).close()
