"""The G-code a station sends when a job is cancelled, paused or resumed, and where the head
was, so those scripts can lift, park and come back.

Defaults (a profile's [scripts] replaces any of them): cancel turns the heaters and the fan
off, retracts 2 mm, lifts Z by 5 mm and parks; pause retracts, lifts and parks but keeps
the heaters (the part must not cool off the bed); resume returns over the part, lowers to the
saved Z and primes the 2 mm back. The lift never goes past the profile's max_z: the height is
absolute, computed from the highest Z the job has sent, not a relative move that a tall part
could push past the top of the volume.
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

from host.config import PrinterProfile

LIFT_MM = 5.0
RETRACT_MM = 2.0
DEFAULT_CANCEL = ["M104 S0", "M140 S0", "M107", "G91", f"G1 E-{RETRACT_MM:g} F2400", "G90",
                  "G1 Z{lift_z} F600", "G1 X{park_x} Y{park_y} F6000", "M84"]
DEFAULT_PAUSE = ["G91", f"G1 E-{RETRACT_MM:g} F2400", "G90", "G1 Z{lift_z} F600",
                 "G1 X{park_x} Y{park_y} F6000"]
DEFAULT_RESUME = ["G90", "G1 X{x} Y{y} F6000", "G1 Z{z} F600", "G91",
                  f"G1 E{RETRACT_MM:g} F2400", "G90"]


@dataclass
class HeadPosition:
    """The last X, Y, Z the job sent and the highest Z: where the head is once the lines in
    flight have run (a pause stops the sending, so they are the last to run)."""

    x: float | None = None
    y: float | None = None
    z: float | None = None
    highest_z: float = 0.0

    def follow(self, lines: Iterator[str]) -> Iterator[str]:
        for line in lines:
            if line[:2] in ("G0", "G1") and line[2:3] in (" ", ""):
                self._move(line)
            yield line

    def _move(self, line: str) -> None:
        for word in line.split(";", 1)[0].split()[1:]:
            axis = word[:1]
            if axis in "XYZ":
                try:
                    value = float(word[1:])
                except ValueError:
                    continue
                if axis == "X":
                    self.x = value
                elif axis == "Y":
                    self.y = value
                else:
                    self.z = value
                    self.highest_z = max(self.highest_z, value)


def render(profile: PrinterProfile, which: str, head: HeadPosition | None) -> list[str]:
    """The profile's (or the default) script for cancel, pause or resume, filled in."""
    given = getattr(profile.scripts, f"{which}_gcode")
    template = given if given is not None else {
        "cancel": DEFAULT_CANCEL, "pause": DEFAULT_PAUSE, "resume": DEFAULT_RESUME}[which]
    m = profile.machine
    head = head or HeadPosition()
    low_x = -m.bed_x / 2 if m.origin_at_center else 0.0
    high_y = m.bed_y / 2 if m.origin_at_center else m.bed_y
    values = {"lift_z": f"{min(m.max_z, head.highest_z + LIFT_MM):g}",
              "park_x": f"{low_x:g}", "park_y": f"{high_y:g}"}
    known = {"x": head.x, "y": head.y, "z": head.z}
    # a place the job never set (paused while heating, a file without Z moves) is not
    # returned to: that line is left out rather than sending the head to 0
    template = [t for t in template if not any(f"{{{k}}}" in t and v is None
                                               for k, v in known.items())]
    values |= {k: f"{v:g}" for k, v in known.items() if v is not None}
    return [line.format(**values) for line in template]
