"""Job progress from the lines the firmware confirmed: layer n/N, percent, time remaining.

The slicer's estimate (`;TIME:` in the header, `M73 P.. R..` per layer) says how long the rest
should take on an ideal machine; the clock says how fast this one really goes. The remaining
time shown is the estimate's remainder scaled by that ratio, so heating and slower-than-planned
moves stretch it instead of leaving it stuck at an optimistic figure.
"""
from __future__ import annotations

from drivers.sent_lines import SentLine
from drivers.marlin_parse import command_code, parse_m73
from drivers.session_events import Progress

_MIN_BASIS_S = 30.0  # estimated seconds done before the pace correction is trusted


class ProgressTracker:
    def __init__(self, total_lines: int | None, started: float) -> None:
        self.total_lines = total_lines
        self.started = started
        self.lines_confirmed = 0
        self.layer: int | None = None
        self.layer_count: int | None = None
        self.estimate_total_s: float | None = None
        self.estimate_left_s: float | None = None  # from the last M73 R
        self.percent: float | None = None  # from the last M73 P

    def confirmed(self, line: SentLine) -> bool:
        """Take in a confirmed job line; True when the layer changed."""
        if line.source_index is not None:
            self.lines_confirmed = line.source_index
        new_layer = False
        for key, value in line.markers:
            if key == "LAYER":
                new_layer = self.layer != int(value)
                self.layer = int(value)
            elif key == "LAYER_COUNT":
                self.layer_count = int(value)
            elif key in ("TIME", "PRINT_TIME"):
                self.estimate_total_s = value
        if line.command[:1] in "Mm" and command_code(line.command) == "M73":  # G1s skip it
            percent, minutes = parse_m73(line.command)
            if percent is not None:
                self.percent = percent
            if minutes is not None:
                self.estimate_left_s = minutes * 60.0
        return new_layer

    def fraction(self) -> float | None:
        if self.total_lines:
            return min(1.0, self.lines_confirmed / self.total_lines)
        if self.percent is not None:
            return self.percent / 100.0
        return None

    def remaining(self, now: float) -> float | None:
        elapsed = max(0.0, now - self.started)
        left = self.estimate_left_s
        total = self.estimate_total_s
        fraction = self.fraction()
        if left is None and total is not None and fraction is not None:
            left = total * (1.0 - fraction)
        if left is None:
            if fraction and fraction > 0.02:  # no estimate: extrapolate the pace so far
                return elapsed * (1.0 - fraction) / fraction
            return None
        if total is not None:
            done_estimate = total - left
            if done_estimate > _MIN_BASIS_S:
                left *= elapsed / done_estimate
        return max(0.0, left)

    def snapshot(self, now: float) -> Progress:
        return Progress(lines_confirmed=self.lines_confirmed, lines_total=self.total_lines,
                        layer=self.layer, layer_count=self.layer_count,
                        elapsed_s=max(0.0, now - self.started), remaining_s=self.remaining(now))
