"""G-code text (from adahost or any slicer) back into the move array, streamed in chunks.

One pass over the lines keeps the modal state Marlin keeps (G90/G91, M82/M83, G92, G20/G21,
the feed rate) and turns every G0/G1 into a row of absolute machine coordinates. `e` stays a
continuous filament position across G92 E resets and relative extrusion, so `np.diff(e)` is
what the extruder really did. Rows are gathered in fixed-size numpy chunks, so a 100 MB file
costs the final array (56 bytes a move), not a Python object per number.

Also read: `;LAYER:n` (Cura, adahost) or `;LAYER_CHANGE` (PrusaSlicer) for the layer field,
`;TYPE:` for the kind of extrusion, `;TIME:` and `M73 P R` for what the file claims, and the
commands that empty the planner (G4 dwell, G28, M400, M109/M190 waits) as `stops`, with the
dwell seconds added up. Arcs (G2/G3) become the chords Marlin cuts them into (slicer/arcs.py).
"""
from __future__ import annotations

import io
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from slicer import moves as mv
from slicer.arcs import arc_centre_offset, arc_fractions
from slicer.errors import SliceError

CHUNK_ROWS = 1 << 16
_INCH = 25.4

# ;TYPE: names of Cura / adahost and PrusaSlicer / OrcaSlicer, lower-cased
_TYPE_KINDS = {
    "wall-outer": mv.WALL_OUTER, "wall-inner": mv.WALL_INNER, "fill": mv.INFILL,
    "infill": mv.INFILL, "skin": mv.SKIN, "top/bottom": mv.SKIN, "skirt": mv.SKIRT,
    "skirt/brim": mv.SKIRT, "brim": mv.SKIRT, "support": mv.SUPPORT,
    "support-interface": mv.SUPPORT_INTERFACE, "bridge": mv.BRIDGE, "overhang": mv.OVERHANG,
    "external perimeter": mv.WALL_OUTER, "outer wall": mv.WALL_OUTER,
    "perimeter": mv.WALL_INNER, "inner wall": mv.WALL_INNER, "overhang perimeter": mv.OVERHANG,
    "internal infill": mv.INFILL, "sparse infill": mv.INFILL, "solid infill": mv.SKIN,
    "internal solid infill": mv.SKIN, "top solid infill": mv.SKIN, "top surface": mv.SKIN,
    "bottom surface": mv.SKIN, "bridge infill": mv.BRIDGE, "gap fill": mv.SKIN,
    "wall-outer-first": mv.WALL_OUTER, "support material": mv.SUPPORT,
    "support material interface": mv.SUPPORT_INTERFACE, "support transition": mv.SUPPORT,
    "overhang wall": mv.OVERHANG,
}
_STOP_CODES = {"G4", "G28", "M400", "M109", "M190", "M116"}


@dataclass
class GcodeMeta:
    lines: int = 0
    layers: int = 0
    stops: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    row_line: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    dwell_s: float = 0.0  # G4 P/S, added to the time estimate
    heat_waits: int = 0  # M109/M190/M116: their duration is the heater's, not modelled
    homings: int = 0  # G28: read as a travel to 0 on the homed axes
    arcs: int = 0  # G2/G3 lines, each read as the chords Marlin plans for it
    header_time_s: float | None = None  # ;TIME: of the file's slicer
    m73: list[tuple[int, float, float | None]] = field(default_factory=list)  # row, %, min left


class _Rows:
    """Fixed-size numpy chunks of move rows plus each row's source line."""

    def __init__(self) -> None:
        self.done: list[np.ndarray] = []
        self.done_lines: list[np.ndarray] = []
        self.done_stops: list[np.ndarray] = []
        self._new()

    def _new(self) -> None:
        self.buf = mv.empty(CHUNK_ROWS)
        self.lines = np.zeros(CHUNK_ROWS, dtype=np.int64)
        self.stops = np.zeros(CHUNK_ROWS, dtype=bool)
        self.n = 0

    def add(self, x, y, z, e, f, kind, layer, line, stop) -> None:
        self.buf[self.n] = (x, y, z, e, f, kind, layer)
        self.lines[self.n] = line
        self.stops[self.n] = stop
        self.n += 1
        if self.n == CHUNK_ROWS:
            self._flush()

    def _flush(self) -> None:
        self.done.append(self.buf[: self.n].copy())
        self.done_lines.append(self.lines[: self.n].copy())
        self.done_stops.append(self.stops[: self.n].copy())
        self._new()

    @property
    def count(self) -> int:
        return sum(len(c) for c in self.done) + self.n

    def finish(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        self._flush()
        return (np.concatenate(self.done), np.concatenate(self.done_lines),
                np.concatenate(self.done_stops))


def _open_lines(source: str | os.PathLike | Iterable[str]) -> tuple[Iterable[str], str]:
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        try:
            return path.open("r", encoding="utf-8", errors="replace", buffering=1 << 20), str(path)
        except FileNotFoundError:
            raise SliceError(f"{path}: no such G-code file") from None
        except IsADirectoryError:
            raise SliceError(f"{path}: is a directory, not a G-code file") from None
    return source, "<lines>"


def read_moves(source: str | os.PathLike | Iterable[str]) -> tuple[np.ndarray, GcodeMeta]:
    """The move array of a G-code file (a path) or of an iterable of lines, and what else it said.

    The first row is the position before the first move (0, 0, 0 after homing), so every G0/G1
    row's time is its own.
    """
    lines, name = _open_lines(source)
    meta = GcodeMeta()
    rows = _Rows()
    # modal state: logical position = machine position - offset (G92 moves the offset)
    pos = [0.0, 0.0, 0.0]
    offset = [0.0, 0.0, 0.0]
    e_logical = 0.0
    e_total = 0.0
    feed = 25.0  # mm/s until the file sets one (Marlin's default feed rate)
    rel_xyz = rel_e = False
    scale = 1.0
    layer = -1
    kind_print = mv.WALL_OUTER
    stop_pending = False
    rows.add(0.0, 0.0, 0.0, 0.0, feed, mv.TRAVEL, -1, 0, False)
    number = 0
    try:
        for number, raw in enumerate(lines, start=1):
            code, _, comment = raw.partition(";")
            if comment:
                c = comment.strip()
                if c.startswith("LAYER:"):
                    layer = _int_or(c[6:], layer + 1)
                    meta.layers += 1
                elif c.startswith("LAYER_CHANGE"):
                    layer += 1
                    meta.layers += 1
                elif c.startswith("TYPE:"):
                    kind_print = _TYPE_KINDS.get(c[5:].strip().lower(), mv.INFILL)
                elif c.startswith("TIME:") and meta.header_time_s is None:
                    meta.header_time_s = _float_or(c[5:], None)
            if "*" in code:
                code = code.partition("*")[0]
            words = code.split()
            if not words:
                continue
            cmd = words[0].upper()
            if cmd[0] == "N" and len(words) > 1:  # a numbered line: N123 G1 ... *cs
                words = words[1:]
                cmd = words[0].upper()
            if cmd in ("G1", "G0", "G2", "G3", "G01", "G00"):
                target = list(pos)
                e_new = None
                arc = {}
                for w in words[1:]:
                    letter = w[0].upper()
                    if letter in "XYZ":
                        i = "XYZ".index(letter)
                        v = float(w[1:]) * scale
                        target[i] = target[i] + v if rel_xyz else v + offset[i]
                    elif letter == "E":
                        v = float(w[1:]) * scale
                        e_new = v if rel_e else v - e_logical
                    elif letter == "F":
                        feed = float(w[1:]) * scale / 60.0
                    elif letter in "IJR":
                        arc[letter] = float(w[1:]) * scale
                de = 0.0 if e_new is None else e_new
                if cmd in ("G2", "G3"):
                    meta.arcs += 1
                    centre = arc_centre_offset((pos[0], pos[1]), (target[0], target[1]),
                                               arc.get("I"), arc.get("J"), arc.get("R"),
                                               clockwise=cmd == "G2")
                    if centre is None:
                        continue  # Marlin answers "Error:G2/G3 bad parameters" and skips it
                    chords, done = arc_fractions((pos[0], pos[1]), (target[0], target[1]),
                                                 centre, cmd == "G2", target[2] - pos[2])
                    kind = kind_print if de > 0 else mv.TRAVEL
                    z0, e0 = pos[2], e_total
                    for (cx, cy), t in zip(chords.tolist(), done.tolist()):
                        rows.add(cx, cy, z0 + (target[2] - z0) * t, e0 + de * t, feed, kind,
                                 layer, number, stop_pending)
                        stop_pending = False
                    if len(chords):
                        e_logical += de
                        e_total += de
                        pos = target
                    continue
                moved = target != pos
                if not moved and de == 0.0:
                    continue  # a feed-rate-only line
                e_logical += de
                e_total += de
                if moved:
                    kind = kind_print if de > 0 else mv.TRAVEL
                else:
                    kind = mv.RETRACT if de < 0 else mv.UNRETRACT
                pos = target
                rows.add(pos[0], pos[1], pos[2], e_total, feed, kind, layer, number,
                         stop_pending)
                stop_pending = False
            elif cmd == "G92":
                for w in words[1:]:
                    letter = w[0].upper()
                    if letter in "XYZ":
                        i = "XYZ".index(letter)
                        offset[i] = pos[i] - float(w[1:]) * scale
                    elif letter == "E":
                        e_logical = float(w[1:]) * scale
                if len(words) == 1:
                    offset = list(pos)
                    e_logical = 0.0
            elif cmd == "G90":
                rel_xyz = rel_e = False
            elif cmd == "G91":
                rel_xyz = rel_e = True
            elif cmd == "M82":
                rel_e = False
            elif cmd == "M83":
                rel_e = True
            elif cmd == "G20":
                scale = _INCH
            elif cmd == "G21":
                scale = 1.0
            elif cmd == "M73":
                percent, left = _m73(words[1:])
                if percent is not None:
                    meta.m73.append((rows.count, percent, left))
            if cmd in _STOP_CODES:
                stop_pending = True
                if cmd == "G4":
                    meta.dwell_s += _dwell_seconds(words[1:])
                elif cmd == "G28":
                    meta.homings += 1
                    axes = [w[0].upper() for w in words[1:] if w[0].upper() in "XYZ"]
                    target = list(pos)
                    for i, a in enumerate("XYZ"):
                        if not axes or a in axes:
                            target[i] = 0.0
                            offset[i] = 0.0
                    if target != pos:
                        pos = target
                        rows.add(pos[0], pos[1], pos[2], e_total, feed, mv.TRAVEL, layer,
                                 number, True)
                else:
                    meta.heat_waits += cmd != "M400"
    except ValueError as exc:
        raise SliceError(f"{name}: line {number}: cannot read a number ({exc})") from None
    except UnicodeDecodeError:
        raise SliceError(f"{name}: not a text G-code file") from None
    finally:
        if isinstance(lines, io.IOBase):
            lines.close()
    moves, meta.row_line, meta.stops = rows.finish()
    meta.lines = number
    return moves, meta


def _int_or(text: str, default: int) -> int:
    try:
        return int(text.strip())
    except ValueError:
        return default


def _float_or(text: str, default):
    try:
        return float(text.strip())
    except ValueError:
        return default


def _dwell_seconds(words: list[str]) -> float:
    for w in words:
        letter = w[0].upper()
        if letter == "P":
            return float(w[1:]) / 1000.0
        if letter == "S":
            return float(w[1:])
    return 0.0


def _m73(words: list[str]) -> tuple[float | None, float | None]:
    percent = left = None
    for w in words:
        letter = w[0].upper()
        if letter == "P":
            percent = float(w[1:])
        elif letter == "R":
            left = float(w[1:])
    return percent, left
