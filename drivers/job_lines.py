"""The job as the protocol reads it: G-code lines in, numbered-line-ready commands out.

Read lazily from any iterable (a file is never loaded whole); comments and blank lines are
dropped before numbering, but the slicer's progress comments (`;LAYER:3`, `;TIME:600`) travel
with the next command so the owner sees them when that command is confirmed.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterator

from drivers.marlin_parse import clean_command, command_code, parse_progress_comment


@dataclass
class JobLines:
    source: Iterator[str]
    read: int = 0  # job lines read so far (comments and blanks included)
    pending: tuple[str, int, tuple] | None = None  # next command, its line, markers before it
    exhausted: bool = False
    paused: bool = False
    cancelling: str = ""  # the reason, once cancel() was called
    fenced: bool = False  # the closing M105 is queued
    last_confirmed: int = 0
    resends: int = 0

    def prepare(self, escape: Callable[[str], str]) -> None:
        """Read up to the next command into `pending`, or mark the job exhausted.

        Raises OSError from the source (a file that cannot be read) with `read` saying where.
        """
        if self.pending is not None or self.exhausted:
            return
        markers = []
        for raw in self.source:
            self.read += 1
            command = clean_command(raw)
            if not command:
                if ";" in raw and (marker := parse_progress_comment(raw)) is not None:
                    markers.append(marker)
                continue
            if command[0] in "Mm" and command_code(command) == "M110":
                continue  # the host owns line numbering
            self.pending = (escape(command), self.read, tuple(markers))
            return
        self.exhausted = True

    def stop(self, reason: str) -> None:
        self.cancelling = reason
        self.pending, self.exhausted = None, True
