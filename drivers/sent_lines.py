"""Numbered lines: what each one is for (`Origin`), how it went out (`SentLine`), and the
numbering that gives each command one number for good (`LineNumbers`, with the ring of the
last lines sent, from which a resend is served without reading the job again).

Marlin checks that each line carries the number after the last one it took; after a resend
request it wants the lines again from the number it asked for. So numbering has two cursors:
`next` (the number a new line gets) and `cursor` (the next line to send), below `next` while
lines held back by a rewind are served again from the ring, with the very same bytes.
"""
from __future__ import annotations

from enum import StrEnum
from typing import NamedTuple

from drivers.marlin_parse import command_code, format_line


class Origin(StrEnum):
    """Why a numbered line was sent."""

    JOB = "job"  # a line of the job file
    USER = "user"  # send_command (a console, OctoPrint's /command)
    HOST = "host"  # the protocol's own set-up (M155 autoreport)
    HANDSHAKE = "handshake"  # M110 N0, M115
    SAFETY = "safety"  # heaters and motors off after a cancel
    POLL = "poll"  # M105 for the temperatures
    PROBE = "probe"  # M105 asking whether an ok was lost
    FENCE = "fence"  # M105 after the job's last line, whose `ok T:` proves it ran


# the host's own M105s: their `ok T:` answers retire every line before them
QUERIES = frozenset({Origin.POLL, Origin.PROBE, Origin.FENCE})


class Wait(StrEnum):
    """How long a line may keep the firmware from answering."""

    QUICK = ""
    LONG = "long"  # homing, probing, heating, M400: minutes
    USER = "user"  # waits for a person (filament change, M0): for ever


# Commands that may keep the firmware from answering for minutes (homing, probing, heating,
# waiting for moves) and those that wait for a person (filament change, pause for user).
LONG_COMMANDS = frozenset({"G28", "G29", "G33", "G34", "G35", "G4", "G76", "M109", "M190",
                           "M191", "M303", "M400", "M48", "M226"})
USER_WAIT_COMMANDS = frozenset({"M0", "M1", "M600", "M25", "M125"})
_PLAIN_MOVES = frozenset({"G0 ", "G1 ", "G2 ", "G3 "})


class SentLine(NamedTuple):
    """A numbered line as it went out, kept so a resend never reads the job again.

    (A NamedTuple: immutable like a frozen dataclass, and built several times faster, which
    counts at one per line.)"""

    number: int
    command: str
    wire: bytes
    origin: Origin
    source_index: int | None = None  # 1-based line of the job file, for job lines
    markers: tuple[tuple[str, float], ...] = ()  # progress comments just before it: ("LAYER", 3)
    waits: Wait = Wait.QUICK


def waits_for(command: str) -> Wait:
    if command[:3] in _PLAIN_MOVES:
        return Wait.QUICK  # most lines of a job: no need to parse the code
    code = command_code(command)
    return Wait.USER if code in USER_WAIT_COMMANDS else Wait.LONG if code in LONG_COMMANDS \
        else Wait.QUICK


class SentRing:
    """The last few hundred numbered lines by number, so a resend is served from memory."""

    def __init__(self, size: int = 1024) -> None:
        self.size = size
        # slot number % size: a new line overwrites the one `size` lines older, no dict churn
        self._lines: list[SentLine | None] = [None] * size

    def add(self, line: SentLine) -> None:
        self._lines[line.number % self.size] = line

    def get(self, number: int) -> SentLine | None:
        line = self._lines[number % self.size]
        return line if line is not None and line.number == number else None

    def clear(self) -> None:
        self._lines = [None] * self.size


class LineNumbers:
    """Which number the next line gets, which line goes out next, and the last confirmed."""

    def __init__(self, ring_size: int = 1024) -> None:
        self.ring = SentRing(ring_size)
        self.reset()

    def reset(self) -> None:
        """Back to line 0 (M110 N0 follows): a new handshake or a restarted printer."""
        self.next = 0  # the number the next new line gets
        self.cursor = 0  # the number of the next line to send; below `next` while rewound
        self.confirmed = -1  # the highest number the firmware acknowledged
        self._built: SentLine | None = None
        self.ring.clear()

    @property
    def rewound(self) -> bool:
        """Lines the firmware threw away are waiting to be sent again."""
        return self.cursor < self.next

    def held_back(self) -> SentLine | None:
        """The next line to serve again after a rewind (None when there is none)."""
        return self.ring.get(self.cursor) if self.cursor < self.next else None

    def build(self, command: str, origin: Origin, index: int | None = None,
              markers: tuple = ()) -> SentLine:
        """The next new line, numbered but not yet committed (asking twice builds it once)."""
        number = self.next
        cached = self._built
        if cached is not None and cached.number == number and cached.command == command \
                and cached.origin is origin:
            return cached
        self._built = SentLine(number, command, format_line(number, command), origin, index,
                               markers, waits_for(command))
        return self._built

    def commit(self, sent: SentLine) -> bool:
        """The line went out; True when it was a new one (False: served again)."""
        if self.cursor < self.next:
            self.cursor += 1
            return False
        self.ring.add(sent)
        self.next += 1
        self.cursor = self.next
        return True

    def rewind(self, number: int) -> None:
        """The firmware asked for `number` again: serve from there."""
        self.cursor = number

    def recount(self, number: int) -> None:
        """An ok was taken for the wrong line: `number` and later are not confirmed after all."""
        self.confirmed = number - 1

    def drop_held_back(self) -> None:
        """Nothing more goes out (the firmware halted): forget the lines held back."""
        self.cursor = self.next

    def confirm(self, number: int) -> None:
        self.confirmed = max(self.confirmed, number)

    def kept(self, number: int) -> bool:
        """Whether the ring still holds line `number` (the newest `ring.size` are kept)."""
        return self.ring.get(number) is not None
