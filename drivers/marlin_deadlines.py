"""What MarlinProtocol does because time passed: temperature polls, the stall deadline, and
the numbered M105 probes that find a lost `ok` (or a printer that stopped answering).

A mixin of drivers.marlin.MarlinProtocol, apart because the timeouts are a concern of their
own; it works on the protocol's clocks (`_last_progress`, `_last_poll`, `_last_temp`,
`_ok_gap`) and probe counters, which the protocol creates and resets.
"""
from __future__ import annotations

from collections import deque

from drivers.marlin_events import Message

QUERIES = ("poll", "probe", "fence")  # origins of the host's own M105 lines
EARLY_PROBE_FACTOR = 10.0  # an ok this many mean gaps overdue is probed for
EARLY_PROBE_MIN_S = 0.05


class Deadlines:
    """Polls, stall deadline and probes of MarlinProtocol (mixed into it)."""

    def poll(self, now: float) -> None:
        """Temperature polling and the communication timeout; call at next_deadline()."""
        if self.state in ("idle", "printing"):
            poll_at = self._next_poll()
            if poll_at is not None and now >= poll_at:
                self._host_queue.append(("M105", "poll"))
                self._last_poll = now
        deadline = self._stall_deadline()
        if deadline is not None and now >= deadline:
            self._on_stall(now)

    def next_deadline(self) -> float | None:
        stall = self._stall_deadline()
        poll = self._next_poll() if self.state in ("idle", "printing") else None
        if stall is None or poll is None:
            return poll if stall is None else stall
        return min(stall, poll)

    def _next_poll(self) -> float | None:
        if self._query_queued() or self._query_in_flight():
            return None
        last = max(self._last_temp, self._last_poll)
        interval = self.poll_interval * (3 if self._autoreport else 1)
        return last + interval

    def _stall_deadline(self) -> float | None:
        if self.state in ("new", "halted", "disconnected"):
            return None
        if not len(self.window) and self._cursor >= self._next_number:
            return None  # nothing owed: lines held back by a rewind still count below
        waits = self._slowest_wait()
        if waits == "user":
            return None
        if self.state == "connecting":
            return self._last_progress + min(self.timeout, 2.0)
        if waits:
            return self._last_progress + self.long_timeout
        if self._ok_gap is not None and not self._probe_outstanding():
            # no move allowance before asking: a probe to a firmware still busy with its
            # moves just waits its turn in the receive buffer, and an ok lost there would
            # otherwise cost the whole backlog of moves standing still
            return self._last_progress + min(self.timeout, self._early_probe_after())
        return self._last_progress + self._busy() + self.timeout

    def _busy(self) -> float:
        """Seconds the firmware may stay silent working through moves it took (silent
        firmware only; the others say `busy:`)."""
        if self._moves is None:
            return 0.0
        return self._moves.backlog(sent.number for sent in self.window)

    def _early_probe_after(self) -> float:
        """Oks come at a steady pace; one far overdue is probably lost. Asking costs a
        short M105, while waiting the full timeout leaves a blob on the part."""
        return max(EARLY_PROBE_MIN_S, EARLY_PROBE_FACTOR * self._ok_gap)

    def _on_stall(self, now: float) -> None:
        if (self.state != "connecting" and not self.window.waits()
                and now < self._last_progress + self.timeout + self._busy()):
            self.stats.early_probes += 1
            self._probe()  # overdue, not yet timed out: ask, and keep the clock running
            return
        self._last_progress = now
        # After so long every old copy has arrived: what comes now is no echo, and no copy
        # of a dropped line can still sit in the receive buffer.
        self.resends.forget_echoes()
        self.window.ghost_bytes = 0
        self._stray_oks = 0
        self._stall_pass = self._cursor < self._next_number
        if self.state == "connecting":
            self.connect(now)  # the board may have been booting: say hello again
            return
        if self._query_in_flight():
            # a probe that went out; one still queued behind held-back lines asked nothing
            self._probes_unanswered += 1
            if self._probes_unanswered >= self.max_probes:
                waited = self.timeout * (self.max_probes + 1)
                self.connection_lost(f"the printer stopped answering (nothing for {waited:.0f} s)")
                return
            if self._only_queries_in_flight():
                self._settle_queries()
                if self._cursor >= self._next_number:
                    self._maybe_finish()  # only M105s were owed: nothing to probe for
                    return
            elif self.window.rule != "queue":
                # A live firmware has read a probe that waited a full timeout (a Marlin reads
                # its serial while the host waits): its bytes no longer hold back the new
                # probe, which would otherwise never fit a window full of lines whose oks
                # were lost. Not under "queue", whose count of ring bytes is exact: there the
                # old probe may still wait behind lines the queue has no room for.
                self._stale_probe_bytes = sum(len(sent.wire) for sent in self.window
                                              if sent.origin in QUERIES)
        self._emit(Message("no answer from the printer: probing with M105", "warning"))
        self._probe()

    def _settle_queries(self) -> None:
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
            if sent.origin == "fence" and self._job is not None:
                self._job.fenced = False

    def _only_queries_in_flight(self) -> bool:
        for sent in self.window:
            if sent.origin not in QUERIES:
                return False
        return True

    def _probe(self) -> None:
        queue = self._host_queue
        if queue and queue[0][1] == "probe":
            return
        # A queued poll is the same M105, but as a poll it waits for room in the window, and
        # with an ok lost the window never frees: it becomes the probe, which goes first and
        # may pass the command limit.
        self._host_queue = deque(q for q in queue if q[1] not in ("poll", "probe"))
        self._host_queue.appendleft(("M105", "probe"))

    def _probe_outstanding(self) -> bool:
        """An M105 of the host's own is in flight or waiting to go."""
        return self._query_in_flight() or self._query_queued()

    # Plain loops below, not window.find(lambda)/any(genexpr): these run twice per line and the
    # window holds a handful of lines, so the closures and generators were most of their cost.

    def _query_in_flight(self) -> bool:
        for sent in self.window:
            if sent.origin in QUERIES:
                return True
        return False

    def _query_queued(self) -> bool:
        for _, origin in self._host_queue:
            if origin in QUERIES:
                return True
        return False

    def _slowest_wait(self) -> str:
        """"user", "long" or "": the slowest kind of command in flight (window.waits())."""
        kind = ""
        for sent in self.window:
            if sent.waits == "user":
                return "user"
            if sent.waits:
                kind = sent.waits
        return kind
