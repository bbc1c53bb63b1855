"""What the Marlin protocol does because time passed: when to poll, when silence matters, and
what to do about it (an early probe, a probe after a timeout, settling the host's own M105s,
saying hello again, giving up).

`Deadlines` works on the parts it is given (window, numbering, outbox, liveness, resend
policy, sender) and answers the protocol with a `Stall`; what concerns the job and the
connection (reconnect, give up, finish) the protocol carries out.
"""
from __future__ import annotations

from enum import Enum

from drivers.flow import FlowWindow
from drivers.job_lines import JobLines
from drivers.liveness import Liveness
from drivers.marlin_events import POLLING_STATES, SILENT_STATES, State, Stats
from drivers.marlin_sending import Sender
from drivers.outbox import Outbox
from drivers.resend import ResendPolicy
from drivers.sent_lines import QUERIES, LineNumbers, Origin


class Stall(Enum):
    EARLY_PROBE = "early probe"  # an ok long overdue: asked, the clock keeps running
    RECONNECT = "reconnect"  # a handshake went unanswered: say hello again
    GIVE_UP = "give up"  # the last probe allowed went unanswered
    SETTLED = "settled"  # only the host's M105s were owed, and forgotten (a fence goes again)
    PROBED = "probed"  # no answer for a full timeout: a probe is queued


class Deadlines:
    def __init__(self, window: FlowWindow, numbers: LineNumbers, outbox: Outbox,
                 liveness: Liveness, resends: ResendPolicy, sender: Sender,
                 stats: Stats) -> None:
        self.window = window
        self.numbers = numbers
        self.outbox = outbox
        self.liveness = liveness
        self.resends = resends
        self.sender = sender
        self.stats = stats

    def next_poll(self) -> float | None:
        """When the next temperature poll is due (None while an M105 of ours is pending)."""
        if self.outbox.query_waiting() or self.window.query_in_flight():
            return None
        return self.liveness.next_poll()

    def stall_deadline(self, state: State) -> float | None:
        """When silence becomes worth acting on (None: nothing owed, or nothing may go out)."""
        if state in SILENT_STATES:
            return None
        if not len(self.window) and not self.numbers.rewound:
            return None  # nothing owed: lines held back by a rewind still count below
        return self.liveness.stall_deadline(state is State.CONNECTING,
                                            self.window.slowest_wait(),
                                            self.probe_outstanding(), self.sender.busy())

    def next_deadline(self, state: State) -> float | None:
        """The earliest of the stall deadline and the next poll: when to call poll()."""
        window, live = self.window, self.liveness
        if (state is State.PRINTING and len(window) and not window.has_slow_or_query()
                and live.ok_gap is not None and not self.outbox and self.sender.moves is None):
            # plain streaming (once per wake-up): quick lines only, no M105 of ours in flight
            # or queued, no move clock; what stall_deadline and next_poll give then
            return min(live.last_progress + min(live.timeout, live.early_probe_after()),
                       live.next_poll())
        return self.deadline_by_parts(state)

    def deadline_by_parts(self, state: State) -> float | None:
        """next_deadline worked out in full, in any state (its shortcut must agree)."""
        stall = self.stall_deadline(state)
        poll = self.next_poll() if state in POLLING_STATES else None
        if stall is None or poll is None:
            return poll if stall is None else stall
        return min(stall, poll)

    def probe_outstanding(self) -> bool:
        """An M105 of the host's own is in flight or waiting to go."""
        return self.window.query_in_flight() or self.outbox.query_waiting()

    def on_stall(self, now: float, connecting: bool, job: JobLines | None) -> Stall:
        live = self.liveness
        window = self.window
        if (not connecting and not window.waits()
                and live.only_overdue(now, self.sender.busy())):
            self.stats.early_probes += 1
            self.outbox.probe()  # overdue, not yet timed out: ask, and keep the clock running
            return Stall.EARLY_PROBE
        live.heard(now)
        # After so long every old copy has arrived: what comes now is no echo, and no copy
        # of a dropped line can still sit in the receive buffer.
        self.resends.forget_echoes()
        window.ghost_bytes = 0
        live.stall_pass = self.numbers.rewound
        if connecting:
            return Stall.RECONNECT  # the board may have been booting
        if window.query_in_flight():
            # a probe that went out; one still queued behind held-back lines asked nothing
            if live.probe_unanswered():
                return Stall.GIVE_UP
            if window.only_queries_in_flight():
                self.settle_queries(job)
                if not self.numbers.rewound:
                    return Stall.SETTLED  # only M105s were owed: nothing to probe for
            elif window.rule != "queue":
                # A live firmware has read a probe that waited a full timeout (a Marlin reads
                # its serial while the host waits): its bytes no longer hold back the new
                # probe, which would otherwise never fit a window full of lines whose oks
                # were lost. Not under "queue", whose count of ring bytes is exact: there the
                # old probe may still wait behind lines the queue has no room for.
                live.stale_probe_bytes = sum(len(sent.wire) for sent in window
                                             if sent.origin in QUERIES)
        self.outbox.probe()
        return Stall.PROBED

    def settle_queries(self, job: JobLines | None) -> None:
        """After a full timeout of silence with only the host's own M105s in flight, forget them.

        An `ok T:` retires through the OLDEST M105 in flight, the only thing it proves. With
        one answer lost and nothing but M105s in flight, every later answer is matched to the
        M105 before its own, one M105 always looks owed, and each probe for it is one more
        M105: a loop that never ends a job whose fence lost its answer, nor stops probing an
        idle printer. (With job lines among them, their plain oks retire the phantom M105 and
        the next answer lands on its own M105: no settling is needed, nor safe.)

        An M105 does nothing, so forgetting one that never arrived costs nothing: the next
        numbered line makes the firmware ask for it, and the ring still holds it. Its bytes
        stay counted as ghosts until the next silence, in case the firmware has not read them.
        A fence settled unanswered proves nothing, so it is sent again.
        """
        for sent in self.window.remove(lambda line: line.origin in QUERIES):
            self.window.ghost_bytes += len(sent.wire)
            self.resends.confirmed(sent.number)
            if sent.origin is Origin.FENCE and job is not None:
                job.fenced = False
