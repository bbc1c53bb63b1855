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
from drivers.marlin_parse import command_code
from drivers.resend import ResendPolicy
from drivers.sent_lines import Origin, SentLine

_NONE: tuple[SentLine, ...] = ()


class Acks:
    def __init__(self, window: FlowWindow, resends: ResendPolicy) -> None:
        self.window = window
        self.resends = resends
        self.note = ""  # why the last ok confirmed nothing, when that is worth a warning
        self.restart()

    def restart(self) -> None:
        """A new handshake."""
        self.stray = 0  # oks owed to commands that ran unchecked, not to our lines
        self.handshake_doubtful = False  # an ok came that was no handshake line's

    def owe(self) -> None:
        """A command of no line of ours reached the firmware's queue: its ok is no line's."""
        self.stray += 1

    def retire(self, temperatures: bool, m115_unanswered: bool = False) -> tuple[SentLine, ...]:
        """The lines an ok confirms, oldest first (none when it is owed elsewhere);
        `m115_unanswered`: the handshake's M115 has not printed its FIRMWARE_NAME yet."""
        window = self.window
        if temperatures:
            m105 = window.find(lambda sent: command_code(sent.command) == "M105")
            if m105 is None:
                # the late answer of an M105 settled at a timeout: it is no other line's ok
                self.note = "a temperature answer came with no M105 in flight"
                return _NONE
            return tuple(window.retire_through(m105.number))
        if self.resends.take_ok():  # the ok Marlin prints after each `Resend:`
            return _NONE
        if self.stray:
            self.stray -= 1
            return _NONE
        oldest = window.oldest()
        if oldest is not None and oldest.origin is Origin.FENCE:
            # The fence is an M105, answered `ok T:`, and only M105s follow it: this plain ok
            # is a line's the host already counted done (a recount ran it ahead). Taken for
            # the fence's, the job would end before its last line ran. (Were it the fence's
            # answer garbled, the fence is settled at the timeout and sent again.)
            self.note = "a plain ok came for the closing M105: not its answer"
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
            return _NONE
        return (sent,)

    def take_note(self) -> str:
        note, self.note = self.note, ""
        return note
