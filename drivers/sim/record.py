"""What the simulated printer executed: every accepted command once, in order, with sim times."""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class Executed:
    """One command the firmware took from its queue and ran.

    For a move, `start`/`end` are when the steppers ran it (set once the planner has fixed its
    trapezoid); for anything else, when its handler began and returned. `end` is NaN while a
    move is still waiting in the planner.
    """

    line_number: int | None
    command: str
    start: float = math.nan
    end: float = math.nan

    def __iter__(self):  # (line_number, command, start, end), as a tuple unpacks
        return iter((self.line_number, self.command, self.start, self.end))


class Record(list):
    """A list of Executed, with the views tests ask for."""

    def commands(self) -> list[str]:
        return [e.command for e in self]

    def line_numbers(self) -> list[int | None]:
        return [e.line_number for e in self]

    def total_time(self) -> float:
        """Sim time at which the last executed command (or move) finished."""
        ends = [e.end for e in self if not math.isnan(e.end)]
        return max(ends) if ends else 0.0
