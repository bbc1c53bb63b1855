"""What the Marlin protocol sends next: lines served again after a rewind, the host's own
commands, then the job, each as long as the flow window (drivers.flow) lets it out.

`Sender` chooses the next line (`next_line`), says whether it may go now (`may_send`) and
books it once written (`commit`): into the numbering and its ring, the window, the move clock
of a silent firmware. It works on the parts it is given; when the job cannot go on (a line no
firmware can take, a file that cannot be read) it says why in `stop_reason`, and when the
job's lines ran out it sets `drained`, for the protocol to act on.
"""
from __future__ import annotations

from typing import Callable

from drivers.flow import MAX_CMD_SIZE, PROBE_RESERVE, FlowWindow
from drivers.job_lines import JobLines
from drivers.liveness import Liveness
from drivers.marlin_events import Stats
from drivers.move_time import MoveClock
from drivers.outbox import Outbox
from drivers.sent_lines import LineNumbers, Origin, SentLine


class Sender:
    def __init__(self, window: FlowWindow, numbers: LineNumbers, outbox: Outbox,
                 liveness: Liveness, stats: Stats,
                 escape: Callable[[str], str] = str) -> None:
        self.window = window
        self.numbers = numbers
        self.outbox = outbox
        self.liveness = liveness
        self.stats = stats
        self.escape = escape  # a job line as the firmware must read it (the UM2's quirks)
        self.moves: MoveClock | None = None  # for firmware that keeps silent while it moves
        self.stop_reason = ""
        self.drained = False

    def next_line(self, job: JobLines | None) -> SentLine | None:
        """The line that goes out next, built but not yet committed; `job` is None unless
        the protocol is printing."""
        numbers = self.numbers
        if numbers.cursor < numbers.next:
            return numbers.ring.get(numbers.cursor)
        if self.outbox:
            command, origin = self.outbox.first()
            return numbers.build(command, origin)
        if job is None or job.paused or job.cancelling:
            return None
        if job.pending is None:
            try:
                job.prepare(self.escape)
            except OSError as exc:
                self.stop_reason = (f"cannot read the job at line {job.read + 1}: "
                                    f"{exc.strerror or exc}")
                return None
            if job.pending is None:
                self.drained = True
                return None
        command, index, markers = job.pending
        sent = numbers.build(command, Origin.JOB, index, markers)
        if not self.window.can_ever_take(len(sent.wire)):
            # waiting for room that never comes would hang the job; stop it and say where
            self.stop_reason = (
                f"line {index} of the job is {len(sent.wire)} bytes with its number and "
                f"checksum, more than the firmware takes in one line "
                f"({min(MAX_CMD_SIZE, self.window.rx_buffer - PROBE_RESERVE)} bytes)")
            return None
        return sent

    def may_send(self, sent: SentLine) -> bool:
        if sent.number > 0 and self.numbers.confirmed < 0:
            # M110 N0 (always line 0) is not yet acknowledged. Marlin reads ahead into its
            # queue and checks each line's N as it reads, but M110 sets the last line number
            # only when it EXECUTES (queue.cpp, M110.cpp): a line read behind it would be
            # numbered against the old count and asked for again for ever. OctoPrint and
            # Printrun wait for this ok too.
            return False
        window = self.window
        if sent.origin is not Origin.PROBE:
            if window.fits(len(sent.wire)):
                return True
            if (self.liveness.stall_pass and self.numbers.rewound
                    and window.fits_probe(len(sent.wire))):
                # after a silence, the lines held back by a rewind go past the command limit
                # (never past the receive buffer): lines in flight the firmware will never
                # answer (a copy it took for a duplicate) must not hold back the probe
                # numbered after them
                self.stats.stall_lines += 1
                return True
            return False
        # a probe served again: mind the old copies
        return window.fits_probe(len(sent.wire), ghosts=self.numbers.rewound,
                                 read=self.liveness.stale_probe_bytes)

    def commit(self, sent: SentLine, job: JobLines | None) -> None:
        """The line was handed out to be written."""
        if self.numbers.commit(sent):  # a new line, not one served again from the ring
            if sent.origin is Origin.JOB:
                job.pending = None
            else:
                self.outbox.pop_first()
            if self.moves is not None:
                self.moves.sent(sent.number, sent.command)
        if sent.origin is Origin.PROBE:
            self.stats.probes += 1
            self.liveness.stale_probe_bytes = 0
        self.window.add(sent)
        self.stats.lines_sent += 1

    def take_stop_reason(self) -> str:
        reason, self.stop_reason = self.stop_reason, ""
        return reason

    def take_drained(self) -> bool:
        drained, self.drained = self.drained, False
        return drained

    # ---------------------------------------------------------------- the move clock

    def restart(self, moves: MoveClock | None) -> None:
        self.moves = moves
        self.stop_reason = ""
        self.drained = False

    def acknowledged(self, number: int) -> None:
        if self.moves is not None:
            self.moves.acknowledged(number)

    def busy(self) -> float:
        """Seconds the firmware may stay silent working through moves it took (silent
        firmware only; the others say `busy:`)."""
        if self.moves is None:
            return 0.0
        return self.moves.backlog(sent.number for sent in self.window)
