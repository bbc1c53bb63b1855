"""Which resend requests to serve: one fault makes Marlin ask many times, some asks are stale.

Marlin answers a bad line with `Error:...`, `Resend: <k>` and `ok`, flushes its receive buffer,
and then answers each line that was still on its way the same way: one fault, several requests
for the same k. Serving each of them again is the resend loop users of other hosts know.
`ResendPolicy` keeps the little state this takes and says, for each request, what to do; the
protocol carries it out. It also owns the bookkeeping of the `ok` that follows each request,
so that ok is never taken for a line's.
"""
from __future__ import annotations

from collections import deque
from enum import Enum


class Decision(Enum):
    """What to do about one `Resend: k`."""

    NEVER_SENT = "never-sent"  # k was never sent: ignore (and say so)
    STALE = "stale"  # an old request arriving late, for a line already confirmed: ignore
    ECHO = "echo"  # another request caused by the fault already being served: ignore
    REWIND = "rewind"  # send again from k
    RESET = "reset"  # the firmware lost its numbering: stop the job



class ResendPolicy:
    def __init__(self, resend_sends_ok: bool = True) -> None:
        self.resend_sends_ok = resend_sends_ok
        self.reset()

    def reset(self) -> None:
        self.target: int | None = None  # the line last rewound to, until it is confirmed
        self.echo_budget = 0  # requests for `target` still expected from lines behind it
        self.oks_owed = 0  # plain oks that belong to requests, not to lines
        self.recounted = False  # the last rewind went below the lines counted confirmed
        self._error_counted = False
        self._error_before = self._bare = False
        self._stale_number: int | None = None
        self._stale_repeats = 0
        self._served: deque[int] = deque(maxlen=64)

    # the ok after each request ---------------------------------------------------------------
    def on_line_error(self, text: str) -> None:
        """Count the coming ok here, so a garbled `Resend:` line does not leave it unowned."""
        if "no line number" in text.lower():
            return  # a line without N is dropped with neither resend nor ok
        self._error_before = True
        if self.resend_sends_ok:
            self.oks_owed += 1
            self._error_counted = True

    def on_request_line(self) -> None:
        # Marlin prints `Error:...` before each request; one without is a repeated line
        self._bare, self._error_before = not self._error_before, False
        if self._error_counted:
            self._error_counted = False
        elif self.resend_sends_ok:
            self.oks_owed += 1

    def take_ok(self) -> bool:
        """Whether a plain ok that just arrived is a request's rather than a line's."""
        if not self.oks_owed:
            return False
        self.oks_owed -= 1
        self._error_counted = False
        return True

    # the request itself ----------------------------------------------------------------------
    def decide(self, number: int, confirmed: int, next_number: int, kept: bool,
               horizon: int) -> Decision:
        """What to do about `Resend: number`, given the last line confirmed and the next new one.

        A request for a line the host counted as confirmed is, once, an old reply arriving late
        (or a spurious one): ignored. Repeated, it means an ok was taken for the wrong line (a
        line whose `N` got corrupted runs unchecked and is acknowledged): served. Never far
        back though: a firmware asking for line 1, or for a line many buffers ago, has lost its
        numbering (a reset whose banner got lost) and must not be fed the job again.
        """
        if number >= next_number:
            return Decision.NEVER_SENT
        if number <= confirmed:
            self._stale_repeats = self._stale_repeats + 1 if number == self._stale_number else 1
            self._stale_number = number
            near = number > 1 and number > confirmed - horizon and kept
            if near and self._stale_repeats >= (3 if number in self._served else 2):
                self._stale_number, self._stale_repeats = None, 0
                return Decision.REWIND
            if not near and self._stale_repeats >= 3:
                return Decision.RESET
            return Decision.STALE
        if number == self.target and self._bare:
            return Decision.ECHO  # the same request printed twice, not a new fault
        if number == self.target and self.echo_budget > 0:
            self.echo_budget -= 1
            return Decision.ECHO
        return Decision.REWIND

    def rewound(self, number: int, dropped: int) -> None:
        """The protocol rewound to `number`, dropping that many lines from the window."""
        self._served.append(number)
        self.recounted = False
        self.target = number
        self.echo_budget = max(0, dropped - 1)  # each later line in flight may echo once

    def confirmed(self, number: int) -> bool:
        """A line was confirmed; True when it was the rewound one (its fault is over)."""
        self._stale_number = None
        if number != self.target:
            return False
        self.target, self.echo_budget = None, 0
        recounted, self.recounted = self.recounted, False
        # after a recount the ok may be a later line's (the firmware had it all along), so
        # the copies of the dropped lines may still sit in its receive buffer
        return not recounted

    def forget_echoes(self) -> None:
        """After a long silence every old copy has arrived: what comes now is no echo."""
        self.echo_budget = 0
