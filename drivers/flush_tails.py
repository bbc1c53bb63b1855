"""Lines a receive-buffer flush cut in two, which Marlin 2 runs unchecked: what the host can see.

After a line error Marlin empties its receive buffer while the stream keeps coming, so the line
that was half in it arrives without its `N`. Marlin 2 runs a line that does not start with N
unchecked (queue.cpp: `npos = (*command == 'N') ? command : nullptr`; 1.x refused one with a
`*`): a tail that begins at its command runs out of order, and again when its line is sent
again, and the firmware says only `ok`. No host can stop that once the bytes are on their way,
but it can see it: every line sent after the rewind arrives behind the tail, so an M105 behind
the lines sent again is answered after the tail's ok, and that extra ok comes where only the
M105's `ok T:` can. Then the job can no longer run every line once and in order: it stops, and
says where. Without a rewind (no flush), or once the host's own count was found off (a recount,
an `ok T:` with no M105 in flight, as a spurious request for a line the firmware had taken
leaves it), an extra ok proves nothing and the job goes on.
"""
from __future__ import annotations

from drivers.outbox import Outbox
from drivers.sent_lines import QUERIES, LineNumbers, Origin, SentLine

REFUSES_STARRED_TAILS = frozenset({"um2", "marlin1"})  # "No Line Number with checksum"


class FlushTails:
    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """A new job or a new handshake."""
        self.unproven_from = 0  # line number from which an answered M105 proves no tail ran
        self.resent_from = 0  # the job line the printer last asked for again
        self.doubtful = False  # the host's own count was found off (a recount, a stray answer)

    def rewound(self, number: int, numbers: LineNumbers, outbox: Outbox, firmware: str) -> None:
        """The printer asked for line `number` again: its flush may have cut a line behind it."""
        asked = numbers.ring.get(number)
        self.resent_from = asked.source_index if asked and asked.origin is Origin.JOB else 0
        if firmware in REFUSES_STARRED_TAILS:
            return
        self.unproven_from = number
        if not outbox.query_waiting() and not any(
                sent is not None and sent.origin in QUERIES
                for sent in map(numbers.ring.get, range(number, numbers.next))):
            outbox.add("M105", Origin.POLL)

    def answered(self, confirmed: tuple[SentLine, ...]) -> None:
        """An `ok T:` retired `confirmed` (the M105 last)."""
        if self.unproven_from and confirmed and confirmed[-1].number >= self.unproven_from:
            self.unproven_from = 0

    def doubt(self) -> None:
        """The host's count of oks was found off: from here on an extra ok proves nothing."""
        self.doubtful = True

    def suspect(self) -> bool:
        """Whether a tail may have run and not yet shown its ok."""
        return bool(self.unproven_from) and not self.doubtful

    def stop_reason(self) -> str:
        """After an ok that came where only an M105's answer could: why the job stops, or ""
        when that proves nothing."""
        if not self.suspect():
            return ""
        where = f" after it asked for job line {self.resent_from} again" \
            if self.resent_from else ""
        return (f"the printer ran a command it was never sent as a numbered line{where} (its "
                "receive buffer was flushed in the middle of a line, and Marlin runs the rest "
                "of such a line unchecked): a move may have run twice or out of order, so the "
                "job stops here")
