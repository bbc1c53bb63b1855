"""The host side of Marlin's serial protocol as a sans-I/O state machine (in the manner of h11).

It is fed the lines the printer prints and the clock, says which bytes to write next and
emits events; it never reads, writes, sleeps or starts a thread. `drivers.printer` runs it
over a serial link, the tests run it against scripted and simulated firmware.

    proto = MarlinProtocol(command_buffer=4, rx_buffer=128)
    proto.connect(now)                      # M110 N0, then (once ok) M115, numbered
    proto.start_job(lines)                  # any iterable of G-code lines, read lazily
    proto.receive_line("ok", now); data = proto.bytes_to_send(now); proto.poll(now)
    for event in proto.events(): ...        # Ready, Confirmed, Temperatures, Message, JobEnded

Guarantees, each tested: a numbered line goes out again only when the firmware asked for it
(or a later-numbered one never arrived), never with a different number; lines in flight stay
within the command and receive buffers; an `ok` lost on the way back is recovered by a numbered
M105 probe (its `ok T:` proves every earlier line done), so no line is ever sent twice to find
out; a fatal firmware error, a reset or a lost port ends the job at once and says where.
"""
from __future__ import annotations

from collections import deque
from typing import Iterable

from drivers import resend
from drivers.firmware_warnings import FirmwareWarning, parse_firmware_warning
from drivers.flow import FIRMWARE_RULES, FlowWindow, SentLine, SentRing
from drivers.job_lines import JobLines
from drivers.marlin_deadlines import Deadlines
from drivers.marlin_events import (Confirmed, Event, JobEnded, Message, Ready, Stats,
                                   Temperatures)
from drivers.marlin_parse import (clean_command, command_code, escape_for_um2, is_busy, is_start,
                                  is_wait, parse_capability, parse_error, parse_firmware_info,
                                  parse_ok, parse_resend, parse_temperatures,
                                  parse_unknown_command)
from drivers.marlin_sending import Sending
from drivers.move_time import MoveClock
from drivers.resend import ResendPolicy

__all__ = ["MarlinProtocol", "Confirmed", "Event", "FirmwareWarning", "JobEnded", "Message",
           "Ready", "Stats", "Temperatures"]

SAFE_STOP_COMMANDS = ("M104 S0", "M140 S0", "M84")  # heaters off, motors off
HEATER_WAITS = frozenset({"M109", "M190", "M191"})  # the waits M108 ends
# Firmware that sends no busy keepalive and reads nothing while a move waits for the planner:
# its silence is not counted against it while the moves it took may still be running.
SILENT_FIRMWARE = frozenset({"um2"})

State = str  # "new", "connecting", "idle", "printing", "halted", "disconnected"


class MarlinProtocol(Sending, Deadlines):
    """The state machine: commands from the host and what the printer said are handled here;
    what goes out next is drivers.marlin_sending's, what time does drivers.marlin_deadlines'."""

    def __init__(self, command_buffer: int = 4, rx_buffer: int = 128, *,
                 firmware: str = "marlin2", timeout: float = 5.0, long_timeout: float = 600.0,
                 poll_interval: float = 2.0, max_probes: int = 3, learn_buffer: bool = True,
                 resend_sends_ok: bool = True, ring_size: int = 1024,
                 flow: str | None = None) -> None:
        self._flow = flow  # None: the rule of the firmware (drivers.flow.FIRMWARE_RULES)
        self.window = FlowWindow(command_buffer, rx_buffer, self._flow_rule(firmware))
        self.firmware = firmware
        self._moves = MoveClock() if firmware in SILENT_FIRMWARE else None
        self.timeout = timeout
        self.long_timeout = long_timeout
        self.poll_interval = poll_interval
        self.max_probes = max_probes
        self.learn_buffer = learn_buffer
        self.resends = ResendPolicy(resend_sends_ok)
        self.ring = SentRing(ring_size)
        self.state: State = "new"
        self.stats = Stats()
        self.firmware_info: dict[str, str] = {}
        self.capabilities: dict[str, bool] = {}
        self._events: list[Event] = []
        self._job: JobLines | None = None
        self._host_queue: deque[tuple[str, str]] = deque()  # (command, origin)
        self._urgent: list[bytes] = []
        self._autoreport = False
        self._last_temp = float("-inf")
        self._last_poll = float("-inf")
        self._m108_at = float("-inf")
        self._reset_numbering()

    # ------------------------------------------------------------------ commands from the host

    def connect(self, now: float) -> None:
        """Start (or restart) the handshake: `N0 M110 N0`, alone, then M115 once it is ok."""
        self._reset_numbering()
        self._host_queue = deque(q for q in self._host_queue if q[1] == "user")
        self._host_queue.extendleft([("M115", "handshake"), ("M110 N0", "handshake")])
        self.state = "connecting"
        self._last_progress = now
        self._last_poll = now

    def use_firmware(self, firmware: str) -> None:
        """The firmware turned out to be another (M115 said so): its quirks and flow rule."""
        self.firmware = firmware
        self.window.rule = self._flow_rule(firmware)
        self._moves = MoveClock() if firmware in SILENT_FIRMWARE else None

    def _flow_rule(self, firmware: str) -> str:
        return self._flow or FIRMWARE_RULES.get(firmware, "conservative")

    def start_job(self, lines: Iterable[str]) -> None:
        if self.state != "idle" or self._job is not None:
            raise RuntimeError(f"cannot start a job while the protocol is {self.state}")
        self._job = JobLines(source=iter(lines))
        self.state = "printing"

    def send_command(self, command: str) -> None:
        """Queue a command to go out between job lines (numbered like them)."""
        cleaned = clean_command(command)
        if cleaned:
            self._host_queue.append((self._escaped(cleaned), "user"))

    def pause(self) -> None:
        if self._job is not None:
            self._job.paused = True

    def resume(self) -> None:
        if self._job is not None:
            self._job.paused = False

    def cancel(self, reason: str = "cancelled by the user") -> None:
        """Stop sending the job; the lines in flight finish, then heaters and motors go off."""
        job = self._job
        if job is None or job.cancelling:
            return
        job.stop(reason)
        self._break_heater_wait(float("-inf"))
        self._host_queue.extend((c, "safety") for c in SAFE_STOP_COMMANDS)

    def _break_heater_wait(self, now: float) -> None:
        """M108, which the emergency parser acts on as it arrives: an M109/M190 wait ends.

        It only ends a wait running then (the next wait sets wait_for_heatup again), so a
        cancelled job sends it again (at most twice a second) on each report while a wait is
        in flight: a few bytes, each earning one ok."""
        if not self.capabilities.get("EMERGENCY_PARSER") or now < self._m108_at + 0.5:
            return
        self._m108_at = now
        self._urgent.append(b"M108\n")
        self._stray_oks += 1  # the line also reaches the queue, which just says ok

    def emergency_stop(self, already_sent: bool = False) -> None:
        """M112 ahead of everything; the firmware halts and needs a reset."""
        if not already_sent:
            self._urgent.insert(0, b"M112\n")
        self._end_job("cancelled", "emergency stop (M112): the printer is halted until reset")
        self._halt()

    def connection_lost(self, reason: str) -> None:
        self._end_job("connection_lost", reason)
        self.state = "disconnected"
        self._host_queue.clear()
        self.window.clear()

    # ------------------------------------------------------------------ what the printer said

    def receive_line(self, text: str, now: float) -> None:
        line = text.strip().strip("\x00")
        if not line or self.state in ("new", "disconnected"):
            return
        ok = parse_ok(line)
        if ok is not None:
            self._on_ok(ok, now)
            return
        number = parse_resend(line)
        if number is not None:
            self._on_resend(number, now)
            return
        if is_busy(line) or is_wait(line):
            self._last_progress = now
            if is_wait(line) and len(self.window) and not self._probe_outstanding():
                self._probe()  # an idle firmware with lines in flight: an ok went missing
            return
        if is_start(line):
            self._on_start(now)
            return
        error = parse_error(line)
        if error is not None:
            if error.kind == "line":
                self.resends.on_line_error(error.text)
            elif error.kind == "fatal":
                self._end_job("printer_error", f"the printer stopped: {error.text}")
                self._halt()
            self._emit(Message(f"firmware: {error.text}", "warning"))
            return
        readings = parse_temperatures(line)
        if readings is not None:
            self._last_temp = now
            self._emit(Temperatures(readings, now))
            if self._job is not None and self._job.cancelling and self.window.find(
                    lambda sent: command_code(sent.command) in HEATER_WAITS) is not None:
                # (any in flight, not just the oldest: the ok M108 is owed shifts which
                # line the host takes for the running one until that ok arrives)
                self._break_heater_wait(now)
            return
        capability = parse_capability(line)
        if capability is not None:
            self.capabilities[capability[0]] = capability[1]
            return
        info = parse_firmware_info(line)
        if info is not None:
            self.firmware_info = info
            self._m115_answered = True
            return
        unknown = parse_unknown_command(line)
        ours = None if unknown is None else self.window.find(lambda sent: sent.command == unknown)
        if unknown is not None and ours is None:
            # Not a line of ours: the rest of a line a flush cut, or one whose `N` got
            # corrupted, ran unchecked; the ok it is about to get is not any line's.
            self._stray_oks += 1
        elif (warning := parse_firmware_warning(line)) is not None:
            # said about the line running now: the oldest in flight, as Marlin runs in order
            about = ours or self.window.oldest()
            job_line = about.source_index if about is not None and about.origin == "job" else None
            self._emit(FirmwareWarning(*warning, job_line, about.command if about else ""))
        self._emit(Message(line))

    def _on_ok(self, ok, now: float) -> None:
        self.stats.oks += 1
        self._stale_probe_bytes = 0  # it answers: the next probe waits for room as usual
        gap = min(now - self._last_progress, self.timeout) if (
            len(self.window) and not self._slowest_wait()) else None
        self._last_progress = now
        if ok.temperatures:
            self._last_temp = now
            self._emit(Temperatures(ok.temperatures, now))
        if ok.buffer_free is not None and self.learn_buffer:
            self.window.command_buffer = max(self.window.command_buffer, ok.buffer_free + 1)
        if ok.temperatures:
            # Only M105 answers `ok T:`; the firmware works in order, so every line sent
            # before that M105 is done, even one whose own ok was lost.
            m105 = self.window.find(lambda sent: command_code(sent.command) == "M105")
            if m105 is None:
                # the late answer of an M105 settled at a timeout: it is no other line's ok
                self._emit(Message("a temperature answer came with no M105 in flight",
                                   "warning"))
                return
            for sent in self.window.retire_through(m105.number):
                self._confirm(sent)
            return
        elif self.resends.take_ok():  # the ok Marlin prints after each `Resend:`
            return
        elif self._stray_oks:
            self._stray_oks -= 1
            return
        oldest = self.window.oldest()
        if oldest is not None and oldest.origin == "fence":
            # The fence is an M105, answered `ok T:`, and only M105s follow it: this plain ok
            # is a line's the host already counted done (a recount ran it ahead). Taken for
            # the fence's, the job would end before its last line ran. (Were it the fence's
            # answer garbled, the fence is settled at the timeout and sent again.)
            self._emit(Message("a plain ok came for the closing M105: not its answer", "warning"))
            return
        if (self.state == "connecting" and oldest is not None and oldest.origin == "handshake"
                and oldest.command == "M115" and not self._m115_answered):
            # An ok before M115's answer is not M115's: the firmware was still running an
            # earlier session's commands, and one of their oks was taken for M110's. M110 may
            # then have run after M115 was read, setting back the count M115 was checked
            # against (real Marlin, issue 17): once M115 is answered, the handshake is redone.
            self._handshake_doubtful = True
            return
        sent = self.window.retire_oldest()
        if sent is None:
            self._emit(Message("an ok arrived with nothing in flight", "warning"))
            return
        if gap is not None:  # the pace of oks for lines, not of those after requests
            self._ok_gap = gap if self._ok_gap is None else 0.9 * self._ok_gap + 0.1 * gap
        self._confirm(sent)

    def _on_resend(self, number: int, now: float) -> None:
        self.stats.resend_requests += 1
        self._last_progress = now
        self._probes_unanswered = 0  # it reads what we send: alive, whatever it asks
        self.resends.on_request_line()
        horizon = 2 * self.window.command_buffer + 4
        decision = self.resends.decide(number, self._confirmed, self._next_number,
                                       self.ring.get(number) is not None, horizon)
        if decision == resend.NEVER_SENT:
            self._emit(Message(f"ignored a request to resend line {number}, never sent", "warning"))
        elif decision == resend.STALE:
            self.stats.stale_ignored += 1
        elif decision == resend.ECHO:
            self.stats.echoes_ignored += 1
        elif decision == resend.RESET:
            if self._job is not None:
                self._end_job("reset", f"the printer keeps asking for line {number}, which it "
                              "already executed: it lost its line numbers (did it restart?)")
                self._halt()
        elif self.ring.get(number) is None:
            self._end_job("printer_error", f"the printer asked for line {number} again, "
                          f"older than the {self.ring.size} lines kept")
            self._halt()
        else:
            if number <= self._confirmed:  # an ok was taken for the wrong line: recount
                self._emit(Message(f"the printer asks for line {number} again: resending",
                                   "warning"))
                self._confirmed = number - 1
                self._rewind(number)
                self.resends.recounted = True
            else:
                self._rewind(number)

    def _rewind(self, number: int) -> None:
        self._stale_probe_bytes = 0
        dropped = self.window.drop_from(number)
        self.resends.rewound(number, len(dropped))
        self._cursor = number
        self.stats.resends_honoured += 1
        if self._job is not None:
            self._job.resends += 1

    def _on_start(self, now: float) -> None:
        if self._job is not None:
            self._end_job("reset", "the printer restarted in mid-job (it printed 'start') and "
                          "forgot its state; the job stops here")
        else:
            self._emit(Message("the printer restarted", "warning"))
        self._urgent.clear()
        self.connect(now)

    def _confirm(self, sent: SentLine) -> None:
        if self.resends.confirmed(sent.number):
            self.window.ghost_bytes = 0  # every copy sent before the resent line is gone
        self._confirmed = max(self._confirmed, sent.number)
        if self._moves is not None:
            self._moves.acknowledged(sent.number)
        self._probes_unanswered = 0
        self._stall_pass = False
        job = self._job
        if sent.origin == "job" and job is not None:
            job.last_confirmed = sent.source_index
        elif sent.origin == "handshake" and sent.command == "M115" and self.state == "connecting":
            if self._handshake_doubtful:
                self._emit(Message("the printer was still busy with earlier commands when the "
                                   "handshake began: numbering lines again", "warning"))
                self.connect(self._last_progress)
                return
            self.state = "printing" if job is not None else "idle"
            self._emit(Ready(self.firmware_info.get("FIRMWARE_NAME", ""),
                             dict(self.capabilities), dict(self.firmware_info)))
            if self.capabilities.get("AUTOREPORT_TEMP"):
                self._host_queue.append((f"M155 S{max(1, round(self.poll_interval))}", "host"))
                self._autoreport = True
        self._emit(Confirmed(sent))
        self._maybe_finish()

    def _escaped(self, command: str) -> str:
        return escape_for_um2(command) if self.firmware == "um2" else command

    # ------------------------------------------------------------------ endings

    def _maybe_finish(self) -> None:
        job = self._job
        if (job is None or not job.exhausted or job.pending is not None or len(self.window)
                or self._cursor < self._next_number
                or any(origin in ("safety", "fence") for _, origin in self._host_queue)):
            return
        if not job.fenced:
            # A last line whose N got corrupted runs unchecked and is acknowledged; a numbered
            # M105 after it makes the firmware say so (or prove, with `ok T:`, that all is done).
            job.fenced = True
            self._host_queue.append(("M105", "fence"))
            return
        if job.cancelling:
            self._end_job("cancelled", job.cancelling)
        else:
            self._end_job("done", "")

    def _end_job(self, state: str, reason: str) -> None:
        job = self._job
        if job is None:
            return
        self._job = None
        last = job.read if state == "done" else job.last_confirmed
        self._emit(JobEnded(state, reason, last, job.resends))
        if self.state == "printing":
            self.state = "idle"

    def _halt(self) -> None:
        """The firmware stopped itself: send nothing more; a reset and a new handshake follow."""
        self.state = "halted"
        self._host_queue.clear()
        self.window.clear()
        self._cursor = self._next_number

    def _reset_numbering(self) -> None:
        self._m115_answered = False  # its FIRMWARE_NAME line came, in this handshake
        self._handshake_doubtful = False  # an ok came that was no handshake line's
        self._next_number = 0
        self._cursor = 0
        self._confirmed = -1
        self.resends.reset()
        self._probes_unanswered = 0
        self._stray_oks = 0  # oks owed to commands that ran unchecked, not to our lines
        self._stall_pass = False
        self._stale_probe_bytes = 0  # bytes of probes a full timeout old, for the next probe
        self._ok_gap: float | None = None  # a running mean of the time between oks
        self._last_progress = 0.0
        self._built: SentLine | None = None
        if self._moves is not None:
            self._moves = MoveClock()
        self.window.clear()
        self.ring.clear()

    def _emit(self, event: Event) -> None:
        self._events.append(event)

    def events(self) -> list[Event]:
        events, self._events = self._events, []
        return events

    # ------------------------------------------------------------------ for displays and tests

    @property
    def job_active(self) -> bool:
        return self._job is not None

    @property
    def in_flight(self) -> int:
        return len(self.window)
