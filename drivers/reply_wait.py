"""How many reply bytes the host may let gather before it looks: fewer wake-ups than oks.

Streaming over USB serial costs the host one wake-up per `ok` (each a poll, a read and a write,
and the Python around them), more than the protocol's own work per line. Most of those
wake-ups can be merged without waiting on a clock: a working firmware answers every line that
another line followed onto the wire, with its own ok (`ok\\n`, 3 bytes at the least) or, were
it lost or garbled, with an error and a resend request when the line behind it arrives. So
while the job streams plain lines and nothing else is owed or waiting, the host need not look
until the oks of all the lines in flight but the newest have come: the newest is still on the
wire or being read then, so the link stays busy while the host sends the lines that now fit,
in one write.

Anything else (fewer than three lines in flight, a slow command, an M105 of the host's own, a
resend being worked off, oks owed to unchecked commands, the host's own commands waiting, a
firmware that keeps silent while it moves, the handshake) turns it off: the host looks at
every byte. The wait on the port ends at the protocol's next deadline in any case, and what
arrived by then is read before the protocol decides anything on silence; the answer is asked
again before every wait, so a call from another thread (pause, cancel, a command) that wakes
the session is acted on as before.

The newest line gives the host about one line's time on the wire to answer; a host that wakes
later than that (a loaded machine) finds every line in flight answered, the link having stood
idle meanwhile. `ReplyGathering` then looks at every ok for the next BACKOFF_WAKES wake-ups,
twice as many after each late one again (up to MAX_BACKOFF_WAKES), one fewer after each
gathered wake-up on time: on a loaded machine the host rarely gathers, and keeps the rate of a
host that never does; on a quiet one the wake-ups merge.

The session carries this out with the tty's VMIN (drivers.serial_link.SerialLink.wake_after):
Linux reports a tty in non-canonical mode readable to poll only once VMIN bytes wait (when
VTIME is 0), while a read still returns whatever arrived.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from drivers.marlin_events import State

if TYPE_CHECKING:
    from drivers.marlin import MarlinProtocol

OK_BYTES = 3  # b"ok\n", the shortest answer a line gets
MIN_GATHER = 2  # fewer oks than this to wait for merges nothing
BACKOFF_WAKES = 64  # wake-ups at every ok after one that came too late
MAX_BACKOFF_WAKES = 4096  # (about 6 s of a job at 700 lines/s)


def reply_bytes_certain(proto: MarlinProtocol) -> int:
    """The fewest reply bytes the firmware is certain to send before the host needs to look
    (0: look at every byte)."""
    window = proto.window
    gather = len(window) - 1  # the newest line in flight keeps the link busy meanwhile
    if (gather < MIN_GATHER or proto.state is not State.PRINTING or window.has_slow_or_query()
            or window.ghost_bytes or proto.outbox or proto.numbers.rewound
            or proto.acks.stray or proto.resends.oks_owed or proto.resends.target is not None
            or proto.sender.moves is not None):
        return 0
    return gather * OK_BYTES


class ReplyGathering:
    """The session's use of the rule: how many bytes to wait for before each wait, and what
    the wake-up that followed says about the host keeping up."""

    def __init__(self) -> None:
        self.backoff = 0  # wake-ups still to look at every byte
        self.backoff_wakes = BACKOFF_WAKES  # how long the next back-off lasts
        self.late = 0  # wake-ups that found every line in flight answered (for benches)

    def bytes_to_wait(self, proto: MarlinProtocol) -> int:
        if self.backoff:
            self.backoff -= 1
            return 0
        return reply_bytes_certain(proto)

    def woke(self, proto: MarlinProtocol, waited: int) -> None:
        """After the replies that gathered were read; `waited`: what bytes_to_wait said."""
        if not waited:
            return
        if not len(proto.window) and proto.job_active:
            self.late += 1
            self.backoff = self.backoff_wakes
            self.backoff_wakes = min(2 * self.backoff_wakes, MAX_BACKOFF_WAKES)
        elif self.backoff_wakes > BACKOFF_WAKES:
            self.backoff_wakes -= 1
