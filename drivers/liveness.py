"""Is the printer still there? The clocks of the Marlin protocol and the deadlines they give.

The firmware says `ok` for every line, `busy:` while a long command runs and `wait` when idle;
any of these counts as life (`heard`). The protocol polls temperatures every `poll_interval`,
and when nothing was heard for a while it sends a numbered M105, a probe: its `ok T:` proves
every earlier line done, so an ok lost on the way back costs a short line rather than a
resend. How long "a while" is depends on what is in flight: a handshake gets 2 s, homing or
heating `long_timeout`, a filament change for ever; otherwise an ok overdue by many times the
usual gap between oks is probed for early, and `timeout` is the hard limit. `max_probes`
unanswered probes in a row mean the printer is gone.
"""
from __future__ import annotations

from drivers.sent_lines import Wait

EARLY_PROBE_FACTOR = 10.0  # an ok this many mean gaps overdue is probed for
EARLY_PROBE_MIN_S = 0.05
CONNECT_TIMEOUT_S = 2.0  # a handshake line unanswered this long: say hello again
# Marlin 2 says `busy: processing` every DEFAULT_KEEPALIVE_INTERVAL (2 s) while ANY command
# blocks (process_parsed_command sets KEEPALIVE_STATE(IN_HANDLER)): from firmware seen doing
# so, this much silence with a long command in flight means it ended and its ok was lost
# (real Marlin through a relay that drops oks: an M400's lost ok cost the whole 600 s)
KEEPALIVE_SILENCE_S = 6.0


class Liveness:
    def __init__(self, timeout: float = 5.0, long_timeout: float = 600.0,
                 poll_interval: float = 2.0, max_probes: int = 3) -> None:
        self.timeout = timeout
        self.long_timeout = long_timeout
        self.poll_interval = poll_interval
        self.max_probes = max_probes
        self.last_temp = float("-inf")  # a temperature report arrived
        self.last_poll = float("-inf")  # an M105 poll was queued
        self.autoreport = False  # the firmware reports temperatures itself (M155)
        self.keepalive_seen = False  # it said `busy:` at least once (HOST_KEEPALIVE)
        self.restart(0.0)

    def restart(self, now: float) -> None:
        """A new handshake: no pace known, nothing owed."""
        self.last_progress = now  # the firmware last showed life (or the stall clock started)
        self.ok_gap: float | None = None  # a running mean of the time between oks
        self.probes_unanswered = 0
        self.stall_pass = False  # after a silence, lines held back may pass the command limit
        self.stale_probe_bytes = 0  # bytes of probes a full timeout old, for the next probe

    def heard(self, now: float, busy: bool = False) -> None:
        self.last_progress = now
        self.keepalive_seen |= busy

    def paced(self, gap: float) -> None:
        """An ok for a line came `gap` seconds after the one before it."""
        self.ok_gap = gap if self.ok_gap is None else 0.9 * self.ok_gap + 0.1 * gap

    def answered(self) -> None:
        """A line was confirmed: the printer is there and no silence is being worked off."""
        self.probes_unanswered = 0
        self.stall_pass = False

    # ---------------------------------------------------------------- deadlines

    def next_poll(self) -> float:
        interval = self.poll_interval * (3 if self.autoreport else 1)
        return max(self.last_temp, self.last_poll) + interval

    def stall_deadline(self, connecting: bool, waits: Wait, probing: bool,
                       busy: float) -> float | None:
        """When silence becomes worth acting on, with lines owed: `waits` is the slowest kind
        in flight, `probing` whether an M105 of ours is out or queued, `busy` the seconds a
        silent firmware may spend on the moves it took."""
        if waits is Wait.USER:
            return None
        if connecting:
            return self.last_progress + min(self.timeout, CONNECT_TIMEOUT_S)
        if waits is Wait.LONG:
            if self.keepalive_seen:
                return self.last_progress + min(self.long_timeout,
                                                KEEPALIVE_SILENCE_S + self.timeout)
            return self.last_progress + self.long_timeout
        if self.ok_gap is not None and not probing:
            # no move allowance before asking: a probe to a firmware still busy with its
            # moves just waits its turn in the receive buffer, and an ok lost there would
            # otherwise cost the whole backlog of moves standing still
            return self.last_progress + min(self.timeout, self.early_probe_after())
        return self.last_progress + busy + self.timeout

    def early_probe_after(self) -> float:
        """Oks come at a steady pace; one far overdue is probably lost. Asking costs a
        short M105, while waiting the full timeout leaves a blob on the part."""
        return max(EARLY_PROBE_MIN_S, EARLY_PROBE_FACTOR * self.ok_gap)

    def only_overdue(self, now: float, busy: float) -> bool:
        """The early deadline passed but not the timeout: ask, and keep the clock running."""
        return now < self.last_progress + self.timeout + busy

    def probe_unanswered(self) -> bool:
        """A probe went a full timeout without answer; True when that was the last allowed."""
        self.probes_unanswered += 1
        return self.probes_unanswered >= self.max_probes

    def silence_s(self) -> float:
        """How long the printer has been silent when it is given up on."""
        return self.timeout * (self.max_probes + 1)
