"""How long a silent firmware may be busy with the moves it has taken (distance / feed rate).

The UM2's Marlin 1.0 sends no busy keepalive and reads nothing while a move waits for planner
space: with its planner full of slow long moves the next `ok` can be minutes away, and that
silence is no sign of a lost printer. `MoveClock` follows the G0/G1 lines as they go out
(modal feed rate, absolute or relative positioning) and keeps the durations of the lines in
flight and of the last planner-full of moves acknowledged; their sum is what the protocol adds
to its timeout for such firmware. It over-estimates on purpose (no acceleration, no overlap
with the moves already done): a late "connection lost" costs a wait, a false one costs a part.
"""
from __future__ import annotations

from collections import deque
from math import sqrt

DEFAULT_FEED_MM_MIN = 1500.0  # Marlin's feed rate before any F word
MIN_FEED_MM_MIN = 1.0


class MoveClock:
    def __init__(self, planner_moves: int = 16) -> None:
        self._position = {"X": 0.0, "Y": 0.0, "Z": 0.0, "E": 0.0}
        self._feed = DEFAULT_FEED_MM_MIN
        self._relative = False
        self._relative_e = False
        self._in_flight: dict[int, float] = {}  # line number -> seconds of its move
        self._planned: deque[float] = deque(maxlen=planner_moves)  # acknowledged moves

    def sent(self, number: int, command: str) -> None:
        """A new line went out: follow its effect on position and feed rate."""
        head = command[:4]
        if head[:1] == "G":
            code = head.split(None, 1)[0]
            if code in ("G0", "G1", "G00", "G01"):
                seconds = self._move_seconds(command)
                if seconds > 0.0:
                    self._in_flight[number] = seconds
            elif code == "G90":
                self._relative = self._relative_e = False
            elif code == "G91":
                self._relative = self._relative_e = True
            elif code == "G92":
                self._set_position(command)
            elif code == "G28":
                for axis in "XYZ":
                    self._position[axis] = 0.0
        elif head == "M82 " or command == "M82":
            self._relative_e = False
        elif head == "M83 " or command == "M83":
            self._relative_e = True

    def acknowledged(self, number: int) -> None:
        seconds = self._in_flight.pop(number, 0.0)
        if seconds:
            self._planned.append(seconds)

    def backlog(self, numbers) -> float:
        """Seconds of motion the firmware may still owe: the planner's and those of the lines
        numbered `numbers` (the ones in flight; a line dropped and sent again keeps its
        number, and its move)."""
        in_flight = self._in_flight
        return sum(self._planned) + sum(in_flight.get(n, 0.0) for n in numbers)

    def _words(self, command: str):
        for word in command.split()[1:]:
            letter = word[:1].upper()
            try:
                yield letter, float(word[1:])
            except ValueError:
                continue

    def _move_seconds(self, command: str) -> float:
        squared = 0.0
        extrusion = 0.0
        for letter, value in self._words(command):
            if letter == "F":
                self._feed = max(MIN_FEED_MM_MIN, value)
            elif letter in "XYZ":
                old = self._position[letter]
                new = old + value if self._relative else value
                squared += (new - old) ** 2
                self._position[letter] = new
            elif letter == "E":
                old = self._position["E"]
                new = old + value if self._relative_e else value
                extrusion = abs(new - old)
                self._position["E"] = new
        distance = sqrt(squared) if squared else extrusion
        return distance * 60.0 / self._feed

    def _set_position(self, command: str) -> None:
        for letter, value in self._words(command):
            if letter in self._position:
                self._position[letter] = value
