"""A run of plain `ok`s taken in one step: what streaming spends most of its replies on.

While a job streams, most reads of the port hold nothing but `ok\\n` two or three times
(drivers.reply_wait gathers them). Taken one by one, each costs the protocol a strip, a parse,
an ack decision and a confirmation, several microseconds of Python a line. When nothing makes
an ok mean anything but "the oldest line in flight is done" (no ok owed to a resend request or
to an unchecked command, no rewound line whose confirmation ends a fault, no slow command or
M105 of the host's own in flight, no silent firmware's move clock, the handshake over), the
run retires that many lines at once, with exactly the state, statistics and events the same
oks fed to `receive_line` one at a time would give (tests/test_ok_runs.py compares the two).
Anything else goes through `receive_line`, ok by ok.
"""
from __future__ import annotations

from drivers.marlin_events import Confirmed, State
from drivers.sent_lines import Origin


class PlainOkRuns:
    """Mixed into drivers.marlin.MarlinProtocol: `receive_oks(count, now)`."""

    def receive_oks(self, count: int, now: float) -> None:
        """`count` plain `ok` lines arrived at `now` (the same as as many receive_line("ok"))."""
        window = self.window
        if (count > len(window) or self.state is not State.PRINTING or self._job is None
                or window.has_slow_or_query() or self.acks.stray or self.resends.oks_owed
                or self.resends.target is not None or self.sender.moves is not None):
            for _ in range(count):
                self.receive_line("ok", now)
            return
        live = self.liveness
        self.stats.oks += count
        live.stale_probe_bytes = 0
        # the first ok's gap since the last one heard, then 0 for each at the same instant
        live.paced(min(now - live.last_progress, live.timeout))
        for _ in range(count - 1):
            live.ok_gap *= 0.9  # (as paced(0) does, rounding included)
        live.last_progress = now
        live.probes_unanswered = 0
        live.stall_pass = False
        job = self._job
        emit = self._events.append
        last = None
        for sent in window.retire_run(count):
            if sent.origin is Origin.JOB:
                last = sent
            emit(Confirmed(sent))
        self.resends.confirmed(sent.number)  # none is the rewound line: forgets a stale request
        self.numbers.confirm(sent.number)
        if last is not None:
            job.last_confirmed = last.source_index
        self._maybe_finish()
