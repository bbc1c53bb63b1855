"""Which lines an `ok` confirms.

Marlin works through its queue in order and says `ok` for each line, so a plain ok retires
the oldest line in flight, unless it is owed elsewhere: to a resend request (each `Resend:`
is followed by one, drivers.resend), or to a command that ran unchecked (the tail of a line a
flush cut, a line whose `N` got corrupted, M108 from the emergency parser). Only M105 answers
`ok T:`; since the firmware works in order, every line sent before that M105 is done, even
one whose own ok was lost. `Acks` keeps the count of oks owed to unchecked commands and says,
for each ok, which lines it confirms; anything odd is said in `note` for the log.
"""
from __future__ import annotations

from drivers.flow import FlowWindow
from drivers.flush_tails import FlushTails
from drivers.marlin_parse import command_code
from drivers.resend import ResendPolicy
from drivers.sent_lines import QUERIES, Origin, SentLine

_NONE: tuple[SentLine, ...] = ()


class Acks:
    def __init__(self, window: FlowWindow, resends: ResendPolicy, tails: FlushTails) -> None:
        self.window = window
        self.resends = resends
        self.tails = tails
        self.note = ""  # why the last ok confirmed nothing, when that is worth a warning
        self.restart()

    def restart(self) -> None:
        """A new handshake."""
        self.stray = 0  # oks owed to commands that ran unchecked, not to our lines
        self.extra = 0  # plain oks that came when only an M105's answer could (see retire)
        self.handshake_doubtful = False  # an ok came that was no handshake line's

    def owe(self) -> None:
        """A command of no line of ours reached the firmware's queue: its ok is no line's."""
        self.stray += 1

    def retire(self, temperatures: bool, m115_unanswered: bool = False,
               plain: bool = True) -> tuple[SentLine, ...]:
        """The lines an ok confirms, oldest first (none when it is owed elsewhere);
        `m115_unanswered`: the handshake's M115 has not printed its FIRMWARE_NAME yet; `plain`:
        the ok is exactly `ok` (anything after it may be a garbled `ok T:`)."""
        window = self.window
        if temperatures:
            m105 = window.find(lambda sent: command_code(sent.command) == "M105")
            if m105 is None:
                # the late answer of an M105 settled at a timeout: it is no other line's ok
                self.note = "a temperature answer came with no M105 in flight"
                self.tails.doubt()  # the host's count is behind: an extra ok would prove nothing
                return _NONE
            return tuple(window.retire_through(m105.number))
        if self.resends.take_ok():  # the ok Marlin prints after each `Resend:`
            return _NONE
        if self.stray:
            self.stray -= 1
            return _NONE
        oldest = window.oldest()
        extra = oldest is not None and oldest.origin in QUERIES and plain and \
            self.tails.suspect()
        if extra or (oldest is not None and oldest.origin is Origin.FENCE):
            # Only M105 answers `ok T:`, so this plain ok is not the M105's: the firmware
            # acknowledged one command more than the host counted. Either a recount ran the
            # host ahead, or a command ran that was never sent as a numbered line (the rest of
            # a line a receive-buffer flush cut: drivers.flush_tails). Taken for the fence's,
            # a job would end before its last line ran. (Were the answer garbled, the M105 is
            # settled at the timeout and sent again.) Elsewhere a lost answer of a poll or a
            # probe is likelier, and this ok is taken for it, as the next `ok T:` corrects.
            self.extra += extra
            self.note = f"a plain ok came with the host's M105 (line {oldest.number}) oldest " \
                        "in flight: not its answer"
            return _NONE
        if (m115_unanswered and oldest is not None and oldest.origin is Origin.HANDSHAKE
                and oldest.command == "M115"):
            # An ok before M115's answer is not M115's: the firmware was still running an
            # earlier session's commands, and one of their oks was taken for M110's. M110 may
            # then have run after M115 was read, setting back the count M115 was checked
            # against (real Marlin, issue 17): once M115 is answered, the handshake is redone.
            self.handshake_doubtful = True
            return _NONE
        sent = window.retire_oldest()
        if sent is None:
            self.note = "an ok arrived with nothing in flight"
            self.tails.doubt()
            return _NONE
        return (sent,)

    def take_extra(self) -> bool:
        """Whether an ok came that only an M105's answer could have been (then forgotten)."""
        extra, self.extra = self.extra > 0, 0
        return extra

    def take_note(self) -> str:
        note, self.note = self.note, ""
        return note
