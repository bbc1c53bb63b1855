"""The host side of Marlin's serial protocol as a sans-I/O state machine (in the manner of h11).

Fed the lines the printer prints and the clock, it says which bytes to write next and emits
events; it never reads, writes, sleeps or starts a thread (drivers.printer runs it over a
serial link, the tests against scripted and simulated firmware).

    proto = MarlinProtocol(command_buffer=4, rx_buffer=128)
    proto.connect(now)                      # M110 N0, then (once ok) M115, numbered
    proto.start_job(lines)                  # any iterable of G-code lines, read lazily
    proto.receive_line("ok", now); data = proto.bytes_to_send(now); proto.poll(now)
    for event in proto.events(): ...        # Ready, Confirmed, Temperatures, Message, JobEnded

It is made of parts with their own state and tests: numbering and the sent ring (sent_lines),
the flow window (flow), the host's own commands (outbox), clocks (liveness) and what silence
calls for (marlin_deadlines), resend requests (resend), the job (job_lines) and the next line
out (marlin_sending). This class reads the printer's replies and decides.

Guarantees, each tested: a numbered line goes out again only when the firmware asked for it
(or a later-numbered one never arrived), never with a different number; lines in flight stay
within the command and receive buffers; a lost `ok` is recovered by a numbered M105 probe (its
`ok T:` proves every earlier line done), so no line is ever sent twice to find out; a fatal
firmware error, a reset or a lost port ends the job at once and says where.
"""
from __future__ import annotations

from typing import Iterable

from drivers.acks import Acks
from drivers.flush_tails import FlushTails
from drivers.firmware_warnings import FirmwareWarning, parse_firmware_warning
from drivers.flow import FIRMWARE_RULES, FlowWindow
from drivers.handshake_end import HandshakeEnd
from drivers.job_lines import JobLines
from drivers.liveness import Liveness
from drivers.marlin_events import (POLLING_STATES, SILENT_STATES, Confirmed, Event, JobEnded,
                                   Message, Ready, State, Stats, Temperatures)
from drivers.marlin_parse import (PLAIN_OK, clean_command, command_code, escape_for_um2,
                                  is_busy, is_start, is_wait, parse_capability, parse_error, parse_firmware_info,
                                  parse_ok, parse_resend, parse_temperatures,
                                  parse_unknown_command)
from drivers.marlin_deadlines import Deadlines, Stall
from drivers.marlin_sending import Sender
from drivers.move_time import MoveClock
from drivers.ok_runs import PlainOkRuns
from drivers.outbox import Outbox
from drivers.resend import Decision, ResendPolicy
from drivers.sent_lines import LineNumbers, Origin, SentLine, Wait
from drivers.session_events import JobState

__all__ = ["MarlinProtocol", "Confirmed", "Event", "FirmwareWarning", "JobEnded", "Message",
           "Ready", "State", "Stats", "Temperatures"]

SAFE_STOP_COMMANDS = ("M104 S0", "M140 S0", "M84")  # heaters off, motors off
HANDSHAKE = ("M110 N0", "M115")
HEATER_WAITS = frozenset({"M109", "M190", "M191"})  # the waits M108 ends
# Firmware that sends no busy keepalive and reads nothing while a move waits for the planner:
# its silence is not counted against it while the moves it took may still be running.
SILENT_FIRMWARE = frozenset({"um2"})
_AFTER_FENCE = frozenset({Origin.SAFETY, Origin.FENCE})


class MarlinProtocol(PlainOkRuns, HandshakeEnd):
    """Commands from the host and what the printer said are handled here; what goes out next
    is the Sender's (drivers.marlin_sending), when silence matters is Liveness's."""

    def __init__(self, command_buffer: int = 4, rx_buffer: int = 128, *,
                 firmware: str = "marlin2", timeout: float = 5.0, long_timeout: float = 600.0,
                 poll_interval: float = 2.0, max_probes: int = 3, learn_buffer: bool = True,
                 resend_sends_ok: bool = True, ring_size: int = 1024,
                 flow: str | None = None) -> None:
        self._flow = flow  # None: the rule of the firmware (drivers.flow.FIRMWARE_RULES)
        self.window = FlowWindow(command_buffer, rx_buffer, self._flow_rule(firmware))
        self.firmware = firmware
        self.learn_buffer = learn_buffer
        self.numbers = LineNumbers(ring_size)
        self.outbox = Outbox()
        self.liveness = Liveness(timeout, long_timeout, poll_interval, max_probes)
        self.resends = ResendPolicy(resend_sends_ok)
        self.tails = FlushTails()
        self.stats = Stats()
        self.sender = Sender(self.window, self.numbers, self.outbox, self.liveness, self.stats,
                             self._escaped)
        self.acks = Acks(self.window, self.resends, self.tails)
        self.deadlines = Deadlines(self.window, self.numbers, self.outbox, self.liveness,
                                   self.resends, self.sender, self.stats)
        self.state = State.NEW
        self.firmware_info: dict[str, str] = {}
        self.capabilities: dict[str, bool] = {}
        self._events: list[Event] = []
        self._job: JobLines | None = None
        self._m108_at = float("-inf")
        self._restart_numbering(0.0)

    # ------------------------------------------------------------------ commands from the host

    def connect(self, now: float) -> None:
        """Start (or restart) the handshake: `N0 M110 N0`, alone, then M115 once it is ok."""
        self._restart_numbering(now)
        self.outbox.restart(HANDSHAKE)
        self.state = State.CONNECTING
        self.liveness.last_poll = now

    def use_firmware(self, firmware: str) -> None:
        """The firmware turned out to be another (M115 said so): its quirks and flow rule."""
        self.firmware = firmware
        self.window.rule = self._flow_rule(firmware)
        self.sender.moves = MoveClock() if firmware in SILENT_FIRMWARE else None

    def _flow_rule(self, firmware: str) -> str:
        return self._flow or FIRMWARE_RULES.get(firmware, "conservative")

    def start_job(self, lines: Iterable[str]) -> None:
        if self.state is not State.IDLE or self._job is not None:
            raise RuntimeError(f"cannot start a job while the protocol is {self.state}")
        self._job = JobLines(source=iter(lines))
        self.tails.reset()
        self.state = State.PRINTING

    def send_command(self, command: str) -> None:
        """Queue a command to go out between job lines (numbered like them)."""
        cleaned = clean_command(command)
        if cleaned:
            self.outbox.add(self._escaped(cleaned), Origin.USER)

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
        self.outbox.add_all(SAFE_STOP_COMMANDS, Origin.SAFETY)

    def _break_heater_wait(self, now: float) -> None:
        """M108, which the emergency parser acts on as it arrives: an M109/M190 wait ends.

        It only ends a wait running then (the next wait sets wait_for_heatup again), so a
        cancelled job sends it again (at most twice a second) on each report while a wait is
        in flight: a few bytes, each earning one ok."""
        if not self.capabilities.get("EMERGENCY_PARSER") or now < self._m108_at + 0.5:
            return
        self._m108_at = now
        self.outbox.urgent(b"M108\n")
        self.acks.owe()  # the line also reaches the queue, which just says ok

    def emergency_stop(self, already_sent: bool = False) -> None:
        """M112 ahead of everything; the firmware halts and needs a reset."""
        if not already_sent:
            self.outbox.urgent(b"M112\n", first=True)
        self._end_job("cancelled", "emergency stop (M112): the printer is halted until reset")
        self._halt()

    def connection_lost(self, reason: str) -> None:
        self._end_job("connection_lost", reason)
        self.state = State.DISCONNECTED
        self.outbox.clear()
        self.window.clear()

    # ------------------------------------------------------------------ what goes out

    def bytes_to_send(self, now: float) -> bytes | None:
        out = self.outbox.take_urgent()
        if self.state not in SILENT_STATES:
            sender = self.sender
            was_empty = not len(self.window)
            job = self._job if self.state is State.PRINTING else None
            while True:
                sent = sender.next_line(job)
                if sent is None:
                    if sender.stop_reason:  # the job cannot go on (reason: which line, why)
                        self.cancel(sender.take_stop_reason())
                    elif sender.take_drained():
                        self._maybe_finish()
                    break
                if not sender.may_send(sent):
                    break
                sender.commit(sent, job)
                out.append(sent.wire)
            if was_empty and len(self.window):
                self.liveness.heard(now)  # the stall clock starts with the first line out
        if not out:
            return None
        data = b"".join(out)
        self.stats.bytes_sent += len(data)
        return data

    # ------------------------------------------------------------------ what the printer said

    def receive_line(self, text: str, now: float) -> None:
        line = text.strip().strip("\x00")
        if not line or self.state is State.NEW or self.state is State.DISCONNECTED:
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
            self.liveness.heard(now, busy=is_busy(line))
            if is_wait(line) and len(self.window) and not self.deadlines.probe_outstanding():
                self.outbox.probe()  # an idle firmware with lines in flight: an ok went missing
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
            self.liveness.last_temp = now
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
            self.acks.owe()
        elif (warning := parse_firmware_warning(line)) is not None:
            # said about the line running now: the oldest in flight, as Marlin runs in order
            about = ours or self.window.oldest()
            job_line = about.source_index if about is not None and about.origin is Origin.JOB \
                else None
            self._emit(FirmwareWarning(*warning, job_line, about.command if about else ""))
        self._emit(Message(line))

    def _on_ok(self, ok, now: float) -> None:
        self.stats.oks += 1
        live = self.liveness
        live.stale_probe_bytes = 0  # it answers: the next probe waits for room as usual
        gap = min(now - live.last_progress, live.timeout) if (
            len(self.window) and self.window.slowest_wait() is Wait.QUICK) else None
        live.heard(now)
        if ok.temperatures:
            live.last_temp = now
            self._emit(Temperatures(ok.temperatures, now))
        if ok.buffer_free is not None and self.learn_buffer:
            self.window.command_buffer = max(self.window.command_buffer, ok.buffer_free + 1)
        confirmed = self.acks.retire(bool(ok.temperatures), self.state is State.CONNECTING
                                     and not self._m115_answered, ok is PLAIN_OK)
        if not confirmed:
            if self.acks.note:
                self._emit(Message(self.acks.take_note(), "warning"))
            if self.acks.take_extra() and self._job and (why := self.tails.stop_reason()):
                self.cancel(why)
            return
        if ok.temperatures:
            self.tails.answered(confirmed)
        if gap is not None and not ok.temperatures:
            live.paced(gap)  # the pace of oks for lines, not of those after requests
        for sent in confirmed:
            self._confirm(sent)

    def _on_resend(self, number: int, now: float) -> None:
        self.stats.resend_requests += 1
        self.liveness.heard(now)
        self.liveness.probes_unanswered = 0  # it reads what we send: alive, whatever it asks
        self.resends.on_request_line()
        horizon = 2 * self.window.command_buffer + 4
        numbers = self.numbers
        decision = self.resends.decide(number, numbers.confirmed, numbers.next,
                                       numbers.kept(number), horizon)
        if decision is Decision.NEVER_SENT:
            self._emit(Message(f"ignored a request to resend line {number}, never sent", "warning"))
        elif decision is Decision.STALE:
            self.stats.stale_ignored += 1
        elif decision is Decision.ECHO:
            self.stats.echoes_ignored += 1
        elif decision is Decision.RESET:
            if self._job is not None:
                self._end_job("reset", f"the printer keeps asking for line {number}, which it "
                              "already executed: it lost its line numbers (did it restart?)")
                self._halt()
        elif not numbers.kept(number):
            self._end_job("printer_error", f"the printer asked for line {number} again, "
                          f"older than the {numbers.ring.size} lines kept")
            self._halt()
        else:
            if number <= numbers.confirmed:  # an ok was taken for the wrong line: recount
                self._emit(Message(f"the printer asks for line {number} again: resending",
                                   "warning"))
                self.tails.doubt()
                numbers.recount(number)
                self._rewind(number)
                self.resends.recounted = True
            else:
                self._rewind(number)

    def _rewind(self, number: int) -> None:
        self.liveness.stale_probe_bytes = 0
        dropped = self.window.drop_from(number)
        self.resends.rewound(number, len(dropped))
        self.numbers.rewind(number)
        self.stats.resends_honoured += 1
        if self._job is not None:
            self._job.resends += 1
            self.tails.rewound(number, self.numbers, self.outbox, self.firmware)

    def _on_start(self, now: float) -> None:
        if self._job is not None:
            self._end_job("reset", "the printer restarted in mid-job (it printed 'start') and "
                          "forgot its state; the job stops here")
        else:
            self._emit(Message("the printer restarted", "warning"))
        self.outbox.drop_urgent()
        self.connect(now)

    def _confirm(self, sent: SentLine) -> None:
        if self.resends.confirmed(sent.number):
            self.window.ghost_bytes = 0  # every copy sent before the resent line is gone
        self.numbers.confirm(sent.number)
        self.sender.acknowledged(sent.number)
        self.liveness.answered()
        job = self._job
        if sent.origin is Origin.JOB and job is not None:
            job.last_confirmed = sent.source_index
        elif (sent.origin is Origin.HANDSHAKE and sent.command == "M115"
              and self.state is State.CONNECTING) and not self._handshake_answered(job):
            return
        self._emit(Confirmed(sent))
        self._maybe_finish()

    def _escaped(self, command: str) -> str:
        return escape_for_um2(command) if self.firmware == "um2" else command

    # ------------------------------------------------------------------ time passing

    def poll(self, now: float) -> None:
        """Temperature polling and the communication timeout; call at next_deadline()."""
        if self.state in POLLING_STATES:
            poll_at = self.deadlines.next_poll()
            if poll_at is not None and now >= poll_at:
                self.outbox.add("M105", Origin.POLL)
                self.liveness.last_poll = now
        deadline = self.deadlines.stall_deadline(self.state)
        if deadline is not None and now >= deadline:
            self._on_stall(now)

    def next_deadline(self) -> float | None:
        return self.deadlines.next_deadline(self.state)

    def _on_stall(self, now: float) -> None:
        stall = self.deadlines.on_stall(now, self.state is State.CONNECTING, self._job)
        if stall is Stall.EARLY_PROBE:
            return
        self.acks.stray = 0  # after so long, no ok owed to an unchecked line is still coming
        if stall is Stall.RECONNECT:
            self.connect(now)
        elif stall is Stall.GIVE_UP:
            self.connection_lost(f"the printer stopped answering (nothing for "
                                 f"{self.liveness.silence_s():.0f} s)")
        elif stall is Stall.SETTLED:
            self._maybe_finish()
        else:
            self._emit(Message("no answer from the printer: probing with M105", "warning"))

    # ------------------------------------------------------------------ endings

    def _maybe_finish(self) -> None:
        job = self._job
        if (job is None or not job.exhausted or job.pending is not None or len(self.window)
                or self.numbers.rewound or self.outbox.holds(_AFTER_FENCE)):
            return
        if not job.fenced:
            # A last line whose N got corrupted runs unchecked and is acknowledged; a numbered
            # M105 after it makes the firmware say so (or prove, with `ok T:`, that all is done).
            job.fenced = True
            self.outbox.add("M105", Origin.FENCE)
            return
        if job.cancelling:
            self._end_job("cancelled", job.cancelling)
        else:
            self._end_job("done", "")

    def _end_job(self, state: JobState, reason: str) -> None:
        job = self._job
        if job is None:
            return
        self._job = None
        last = job.read if state == "done" else job.last_confirmed
        self._emit(JobEnded(state, reason, last, job.resends))
        if self.state is State.PRINTING:
            self.state = State.IDLE

    def _halt(self) -> None:
        """The firmware stopped itself: send nothing more; a reset and a new handshake follow."""
        self.state = State.HALTED
        self.outbox.clear()
        self.window.clear()
        self.numbers.drop_held_back()

    def _restart_numbering(self, now: float) -> None:
        self._m115_answered = False  # its FIRMWARE_NAME line came, in this handshake
        self.numbers.reset()
        self.resends.reset()
        self.liveness.restart(now)
        self.acks.restart()
        self.sender.restart(MoveClock() if self.firmware in SILENT_FIRMWARE else None)
        self.window.clear()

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
