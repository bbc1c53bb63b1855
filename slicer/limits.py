"""What the printer can do, checked before any of it is asked: temperatures within the
profile's maxima, every move inside the build volume, and the heater commands of a G-code file
someone else sliced (`gcode_heat_refusal`, for `adahost print job.gcode` and the daemon).

Each refusal is one SliceError line naming the value and the limit, so `adahost slice`,
`print`, `estimate` and the daemon all stop with exit code 1 before a heater is set too hot or
the nozzle is sent past an end stop. The part's own size against the volume is checked where
it is placed (slicer.mesh.place_on_bed); the moves are checked here because the skirt or brim
reach past the part.
"""
from __future__ import annotations

import re
from typing import TYPE_CHECKING

from slicer.errors import SliceError
from slicer.settings import MachineSpec, SliceSettings

if TYPE_CHECKING:  # numpy only names a type here: `adahost print job.gcode` never loads it
    import numpy as np

# mm: moves this close to the volume's edge are inside (float noise of the offsets)
EDGE_EPS = 1e-6


def temperature_limits(settings: SliceSettings,
                       machine: MachineSpec) -> list[tuple[str, float, str, float]]:
    """(setting, value, profile key, maximum) for every temperature the job sets."""
    hotend = [("hotend_temp", settings.hotend_temp),
              ("first_layer_hotend_temp", settings.first_layer_hotend_temp)]
    bed = [("bed_temp", settings.bed_temp),
           ("first_layer_bed_temp", settings.first_layer_bed_temp)]
    return ([(k, v, "hotend_max_temp", machine.hotend_max_temp) for k, v in hotend
             if v is not None]
            + [(k, v, "bed_max_temp", machine.bed_max_temp) for k, v in bed if v is not None])


def check_temperatures(settings: SliceSettings, machine: MachineSpec) -> None:
    """SliceError for the first temperature above the printer profile's maximum."""
    for key, value, limit_key, limit in temperature_limits(settings, machine):
        if value > limit:
            raise SliceError(f"{key} {value:g} C is above the printer's {limit_key} "
                             f"{limit:g} C")


def bed_bounds(machine: MachineSpec) -> tuple[float, float, float, float]:
    """x0, y0, x1, y1 of the bed in machine coordinates."""
    if machine.origin_at_center:
        return -machine.bed_x / 2, -machine.bed_y / 2, machine.bed_x / 2, machine.bed_y / 2
    return 0.0, 0.0, machine.bed_x, machine.bed_y


def check_inside_build_volume(moves: np.ndarray, machine: MachineSpec, name: str) -> None:
    """SliceError naming the axis, the value and the limit when a move would leave the
    printer's build volume."""
    if len(moves) == 0:
        raise SliceError(f"part {name}: nothing to print (every section is empty)")
    x0, y0, x1, y1 = bed_bounds(machine)
    for axis, lo, hi in (("x", x0, x1), ("y", y0, y1), ("z", 0.0, machine.max_z)):
        low, high = float(moves[axis].min()), float(moves[axis].max())
        if low < lo - EDGE_EPS:
            raise SliceError(f"part {name}: the toolpath reaches {axis} = {low:.2f} mm, below "
                             f"the build volume's {lo:g} mm (the volume is {lo:g} to {hi:g} mm)")
        if high > hi + EDGE_EPS:
            raise SliceError(f"part {name}: the toolpath reaches {axis} = {high:.2f} mm, past "
                             f"the build volume's {hi:g} mm (the volume is {lo:g} to {hi:g} mm)")


# a heater command and its words up to a comment or the end of the line. Each pattern starts
# with a literal, which re finds by a fast search (about 20x the speed of one line-anchored
# case-blind pattern on a 40 MB file); Marlin also takes a lower-case command letter
_HEAT_COMMANDS = tuple(re.compile(letter + rb"(104|109|140|190)(?![0-9.])([^;\n]*)")
                       for letter in (b"M", b"m"))
_LINE_HEAD = re.compile(rb"[ \t]*(?:[Nn]\d+[ \t]*)?")  # what may come before it on its line
_TARGET_WORD = re.compile(rb"([SR])[ \t]*([-+]?(?:\d+\.?\d*|\.\d+))", re.IGNORECASE)
_HEATERS = {b"104": "hotend", b"109": "hotend", b"140": "bed", b"190": "bed"}


def gcode_heat_refusal(text: bytes, machine: MachineSpec,
                       end: int | None = None) -> tuple[int, str] | None:
    """(offset in `text`, one line) of the first M104/M109/M140/M190 whose target (S, or R:
    M109/M190's heat-or-cool target) is above the profile's hotend_max_temp / bed_max_temp;
    None when every one is within them. `text[:end]` is whole lines of G-code."""
    end = len(text) if end is None else end
    commands = [m for pattern in _HEAT_COMMANDS for m in pattern.finditer(text, 0, end)]
    for command in sorted(commands, key=lambda m: m.start()):
        line_start = text.rfind(b"\n", 0, command.start()) + 1
        if _LINE_HEAD.fullmatch(text, line_start, command.start()) is None:
            continue  # in a comment, or a word of another command
        code = command.group(1)
        heater = _HEATERS[code]
        key = f"{heater}_max_temp"
        limit = machine.hotend_max_temp if heater == "hotend" else machine.bed_max_temp
        for word in _TARGET_WORD.finditer(command.group(2)):
            value = float(word.group(2))
            if value > limit:
                letter = word.group(1).decode().upper()
                return line_start, (f"M{code.decode()} {letter}{value:g} sets the {heater} "
                                    f"to {value:g} C, above the printer's {key} "
                                    f"{limit:g} C")
    return None
