"""G-code text: the move array written as Marlin-flavour G-code, a layer at a time.

`gcode_lines` is a generator, so a 100 MB job is never held in memory. Formatting is the hot
loop on a Pi, so a batch of layers (~32k moves) becomes text in one vectorised pass: every row
is laid out as a fixed-width byte matrix (command, then F X Y Z E fields with their digits
computed by integer arithmetic), fields that did not change and padding are blanked, and the
blanks are dropped; the text is then cut back into layers.
Numbers are compact: 3 decimals for F X Y Z and 5 for E, trailing zeros stripped.
"""
from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np

from slicer import moves as mv
from slicer.cooling import fan_byte, layer_fan
from slicer.errors import SliceError
from slicer.jobstats import JobStats, job_stats
from slicer.layers import Layer
from slicer.settings import MachineSpec, SliceSettings

_PAD = 0  # a byte that never appears in G-code; dropped at the end (0: a digit is blanked
# by multiplying it with a bool)
BATCH_ROWS = 1 << 15  # moves formatted per numpy pass (about 2 MB of text matrix)
_TYPE_NAMES = {mv.WALL_OUTER: "WALL-OUTER", mv.WALL_INNER: "WALL-INNER", mv.INFILL: "FILL",
               mv.SKIN: "SKIN", mv.SKIRT: "SKIRT", mv.SUPPORT: "SUPPORT",
               mv.SUPPORT_INTERFACE: "SUPPORT-INTERFACE", mv.BRIDGE: "BRIDGE",
               mv.OVERHANG: "OVERHANG"}
# field letter, move-array column, scale to mm/min or mm, decimals
_FIELDS = (("F", "f", 60.0, 1), ("X", "x", 1.0, 3), ("Y", "y", 1.0, 3), ("Z", "z", 1.0, 3),
           ("E", "e", 1.0, 5))
_EXTRUDING = np.zeros(256, bool)
_EXTRUDING[list(mv.EXTRUDING_KINDS)] = True


def gcode_lines(moves: np.ndarray, layer_starts: np.ndarray, layers: Sequence[Layer],
                settings: SliceSettings, machine: MachineSpec,
                meta: Mapping[str, Any] | None = None) -> Iterator[str]:
    """Lines (without newline) of the whole job: header, start template, layers, end template.

    `meta` may hold `move_times` (seconds per row, from slicer.estimate), `stats` (a JobStats),
    `source` (the STL's name) and `layer_waits` (seconds each layer ends with the head lifted,
    slicer.cooling.lift_waits).
    """
    for block in gcode_blocks(moves, layer_starts, layers, settings, machine, meta):
        yield from block.splitlines()


def gcode_blocks(moves: np.ndarray, layer_starts: np.ndarray, layers: Sequence[Layer],
                 settings: SliceSettings, machine: MachineSpec,
                 meta: Mapping[str, Any] | None = None) -> Iterator[str]:
    """The same text as `gcode_lines`, as newline-terminated blocks (a layer each): the fast
    path for writing a file."""
    meta = dict(meta or {})
    times = meta.get("move_times")
    stats = meta.get("stats") or job_stats(moves, layers, settings, machine, times)
    if len(layer_starts) != len(layers) + 1:
        raise ValueError(f"{len(layer_starts)} layer starts for {len(layers)} layers")
    yield "\n".join(header_lines(stats, meta.get("source"))) + "\n"
    yield _template(machine.start_gcode, "start_gcode", settings, machine)
    yield "M107\n"
    elapsed = np.concatenate([[0.0], np.cumsum(times)]) if times is not None else None
    total = stats.time_s
    state = _FieldState()
    fan = layer_fan(settings, len(layers))
    bridge_fan = fan_byte(settings.bridge_fan_percent)
    waits = meta.get("layer_waits")
    for first, last in _batches(layer_starts):
        lo, hi = int(layer_starts[first]), int(layer_starts[last])
        pieces = _format_pieces(moves[lo:hi], state, layer_starts[first:last + 1] - lo)
        for n, piece in zip(range(first, last), pieces):
            layer = layers[n]
            at = int(layer_starts[n])
            before = float(elapsed[at]) if elapsed is not None else total * n / len(layers)
            head = [f";LAYER:{n}", f";Z:{_num(layer.top)}", f";HEIGHT:{_num(layer.thickness)}",
                    f"M73 P{_percent(before, total)} R{_minutes_left(before, total)}"]
            if fan[n] != (fan[n - 1] if n else 0):
                head.append(_fan_command(fan[n]))
            if n == 1:
                head += _after_first_layer(settings)
            if bridge_fan != fan[n] and ";TYPE:BRIDGE" in piece:
                piece = _with_bridge_fan(piece, bridge_fan, int(fan[n]))
            if waits is not None and waits[n] > 0:
                piece += _lift_and_wait(layer.top, float(waits[n]), settings, machine)
            yield "\n".join(head) + "\n" + piece
    yield "M73 P100 R0\nM107\n"
    yield _template(machine.end_gcode, "end_gcode", settings, machine)


def _fan_command(value: int) -> str:
    return f"M106 S{int(value)}" if value > 0 else "M107"


def _lift_and_wait(top: float, seconds: float, settings: SliceSettings,
                   machine: MachineSpec) -> str:
    """The head lifted off a layer too small to cool in min_layer_time, and the wait. No F:
    the next layer's moves were formatted expecting the feed rate in force (Marlin caps the
    Z move at its own maximum), and its first move states its Z, so it comes back down."""
    z = min(top + settings.min_layer_time_lift, machine.max_z)
    return f"G0 Z{_num(z)}\nG4 P{max(1, round(seconds * 1000))}\n"


def _after_first_layer(settings: SliceSettings) -> list[str]:
    """The printing temperatures, where the first layer had its own (no waiting: the heaters
    get there while the second layer prints)."""
    out = []
    if settings.first_layer_hotend_temp not in (None, settings.hotend_temp):
        out.append(f"M104 S{_num(settings.hotend_temp)}")
    if settings.first_layer_bed_temp not in (None, settings.bed_temp):
        out.append(f"M140 S{_num(settings.bed_temp)}")
    return out


def _with_bridge_fan(piece: str, bridge: int, normal: int) -> str:
    """The layer's text with the fan at `bridge` while its ;TYPE:BRIDGE lines print and back
    to `normal` after them (a text pass over the few layers with bridges)."""
    out, on = [], False
    for line in piece.split("\n"):
        out.append(line)
        if line.startswith(";TYPE:"):
            if line == ";TYPE:BRIDGE" and not on:
                out.append(_fan_command(bridge))
                on = True
            elif line != ";TYPE:BRIDGE" and on:
                out.append(_fan_command(normal))
                on = False
    if on:
        out.insert(len(out) - 1, _fan_command(normal))  # before the final newline's ''
    return "\n".join(out)


def _batches(layer_starts: np.ndarray) -> Iterator[tuple[int, int]]:
    """Runs of whole layers [first, last) of about BATCH_ROWS rows: numpy's per-call cost is
    paid per batch, not per layer, and memory stays a few MB whatever the job's size."""
    n_layers = len(layer_starts) - 1
    first = 0
    while first < n_layers:
        last = int(np.searchsorted(layer_starts, layer_starts[first] + BATCH_ROWS, "right")) - 1
        last = min(max(last, first + 1), n_layers)
        yield first, last
        first = last


def header_lines(stats: JobStats, source: str | None = None) -> list[str]:
    lo, hi = stats.bounds_min, stats.bounds_max
    lines = [";FLAVOR:Marlin", f";TIME:{math.ceil(stats.time_s)}",
             f";Filament used: {stats.filament_mm / 1000:.5f}m",
             f";Filament weight: {stats.filament_g:.2f}g",
             f";Layer height: {_num(stats.thickness_min)}-{_num(stats.thickness_max)}",
             f";LAYER_COUNT:{stats.layer_count}"]
    lines += [f";MIN{a}:{_num(v)}" for a, v in zip("XYZ", lo)]
    lines += [f";MAX{a}:{_num(v)}" for a, v in zip("XYZ", hi)]
    lines.append(";Generated with adahost")
    if source:
        lines.append(";Source: " + " ".join(source.splitlines()))
    return lines


class _FieldState:
    """The last value written for each field, carried from layer to layer (None: unknown, so
    the first move of the job states every axis)."""

    def __init__(self) -> None:
        self.values: dict[str, int | None] = {name: None for name, *_ in _FIELDS}
        self.values["E"] = 0  # the start template ends with G92 E0


def format_moves(rows: np.ndarray, state: _FieldState | None = None) -> str:
    """G-code for consecutive rows of the move array, newline-terminated (empty for none).

    A row that moves no axis at the written precision is not sent; F is written when it differs
    from the last F sent.
    """
    return _format_pieces(rows, state or _FieldState(), np.array([0, len(rows)]))[0]


def _format_pieces(rows: np.ndarray, state: _FieldState, bounds: np.ndarray) -> list[str]:
    """The text of rows[bounds[i]:bounds[i + 1]] for each i, formatted in one pass; each piece
    (a layer) starts its extrusion with a `;TYPE:` line."""
    quantised = {letter: np.rint(rows[column] * (scale * 10 ** decimals)).astype(np.int64)
                 for letter, column, scale, decimals in _FIELDS}
    moving = np.zeros(len(rows), bool)
    for letter in "XYZE":
        moving |= _changed(quantised[letter], state.values[letter])
    # how many sent rows come before each bound
    sent_before = np.concatenate([[0], np.cumsum(moving)])[np.asarray(bounds)]
    if not moving.any():
        return [""] * (len(bounds) - 1)
    kinds = rows["kind"][moving]
    blocks = [_command_block(kinds)]
    for letter, _, _, decimals in _FIELDS:
        q = quantised[letter][moving]
        changed = _changed(q, state.values[letter])
        state.values[letter] = int(q[-1])
        if changed.all():
            blocks.append(_number_block(q, decimals, letter))
        elif changed.any():
            at = np.flatnonzero(changed)
            written = _number_block(q[at], decimals, letter)
            block = np.zeros((len(q), written.shape[1]), np.uint8)
            block[at] = written
            blocks.append(block)
    blocks.append(np.full((len(kinds), 1), ord("\n"), np.uint8))
    piece = np.searchsorted(sent_before[1:], np.arange(len(kinds)), side="right")
    type_block = _type_block(kinds, piece)
    if type_block is not None:
        blocks.insert(0, type_block)
    matrix = np.concatenate(blocks, axis=1)
    keep = matrix != _PAD
    ends = np.concatenate([[0], np.cumsum(keep.sum(axis=1))])[sent_before]
    # np.compress on the flat views: ~10x faster than the 2-D boolean index matrix[keep]
    text = np.compress(keep.ravel(), matrix.ravel()).tobytes().decode("ascii")
    return [text[a:b] for a, b in zip(ends[:-1], ends[1:])]


def _changed(q: np.ndarray, before: int | None) -> np.ndarray:
    """Where each value differs from the one before it (`before`: the last one written)."""
    changed = np.empty(len(q), bool)
    changed[1:] = q[1:] != q[:-1]
    if len(q):
        changed[0] = before is None or q[0] != before
    return changed


def _command_block(kinds: np.ndarray) -> np.ndarray:
    block = np.empty((len(kinds), 2), np.uint8)
    block[:, 0] = ord("G")
    block[:, 1] = np.where(kinds == mv.TRAVEL, ord("0"), ord("1"))
    return block


def _number_block(q: np.ndarray, decimals: int, letter: str) -> np.ndarray:
    """' <letter><number>' per row as bytes (padded): sign, integer digits without leading
    zeros, the fraction without trailing zeros, no point when the number is whole. `q` is the
    value times 10**decimals; the width follows the largest value."""
    n = len(q)
    whole, frac = np.divmod(np.abs(q), 10 ** decimals)
    int_digits = len(str(int(whole.max()))) if n else 1
    out = np.zeros((n, 4 + int_digits + decimals), np.uint8)
    out[:, 0] = ord(" ")
    out[:, 1] = ord(letter)
    out[:, 2] = np.where(q < 0, ord("-"), _PAD)
    digits = out[:, 3:3 + int_digits]
    _put_digits(digits, whole)
    for k in range(int_digits - 1):  # leading zeros: the column's power exceeds the number
        digits[:, k] *= whole >= 10 ** (int_digits - 1 - k)
    fraction = out[:, 4 + int_digits:]
    _put_digits(fraction, frac)
    # trailing zeros (column by column from the end, while all zero) become padding
    trailing = np.ones(n, bool)
    for k in range(decimals - 1, -1, -1):
        trailing &= fraction[:, k] == ord("0")
        fraction[:, k] *= ~trailing
    out[:, 3 + int_digits] = np.where(trailing, _PAD, ord("."))
    return out


# the two ASCII digits of 0..99, for writing numbers two digits per division
_TENS = (np.arange(100) // 10 + ord("0")).astype(np.uint8)
_ONES = (np.arange(100) % 10 + ord("0")).astype(np.uint8)


def _put_digits(columns: np.ndarray, values: np.ndarray) -> None:
    """Write the non-negative `values` as ASCII digits into the (n, width) `columns`, least
    significant in the last column, zero-filled on the left (two digits per divmod: the
    divisions were most of the G-code text's time)."""
    rest = values
    k = columns.shape[1]
    while k >= 2:
        rest, pair = np.divmod(rest, 100)
        columns[:, k - 2] = _TENS[pair]
        columns[:, k - 1] = _ONES[pair]
        k -= 2
    if k == 1:
        columns[:, 0] = (rest % 10 + ord("0")).astype(np.uint8)


_TYPE_WIDTH = max(len(f";TYPE:{name}\n") for name in _TYPE_NAMES.values())
_TYPE_TABLE = np.zeros((256, _TYPE_WIDTH), np.uint8)
for _kind, _name in _TYPE_NAMES.items():
    _text = f";TYPE:{_name}\n".encode()
    _TYPE_TABLE[_kind, :len(_text)] = np.frombuffer(_text, np.uint8)


def _type_block(kinds: np.ndarray, piece: np.ndarray) -> np.ndarray | None:
    """A `;TYPE:` comment line before each row that starts a new kind of extrusion, and before
    the first extrusion of each piece (layer), as Cura writes them."""
    extruding = _EXTRUDING[kinds]
    if not extruding.any():
        return None
    at = np.flatnonzero(extruding)
    new = np.ones(len(at), bool)
    new[1:] = (kinds[at][1:] != kinds[at][:-1]) | (piece[at][1:] != piece[at][:-1])
    block = np.zeros((len(kinds), _TYPE_WIDTH), np.uint8)
    starts = at[new]
    block[starts] = _TYPE_TABLE[kinds[starts]]
    return block


class _Compact(float):
    """A float that prints without trailing zeros in templates (`S200`, not `S200.0`) but still
    honours an explicit format spec (`{bed_x:.1f}`)."""

    def __format__(self, spec: str) -> str:
        return format(float(self), spec) if spec else _num(self)


def _template(text: str, name: str, settings: SliceSettings, machine: MachineSpec) -> str:
    # the start template heats for the first layer
    hotend = settings.first_layer_hotend_temp
    bed = settings.first_layer_bed_temp
    values = dict(hotend_temp=settings.hotend_temp if hotend is None else hotend,
                  bed_temp=settings.bed_temp if bed is None else bed,
                  bed_x=machine.bed_x, bed_y=machine.bed_y, max_z=machine.max_z,
                  filament_diameter=machine.filament_diameter)
    try:
        out = text.format(**{k: _Compact(v) for k, v in values.items()})
    except (KeyError, IndexError) as exc:
        known = ", ".join(values)
        raise SliceError(f"printer profile {name}: unknown placeholder {{{exc.args[0]}}} "
                         f"(known: {known})") from None
    except ValueError as exc:
        raise SliceError(f"printer profile {name}: {exc} (write a literal brace as {{{{ }}}})"
                         ) from None
    out = out.strip("\n")
    return out + "\n" if out else ""


def _num(value: float, decimals: int = 3) -> str:
    text = f"{value:.{decimals}f}".rstrip("0").rstrip(".")
    return "0" if text in ("", "-0") else text


def _percent(done: float, total: float) -> int:
    return min(100, int(100 * done / total)) if total > 0 else 0


def _minutes_left(done: float, total: float) -> int:
    return max(0, math.ceil((total - done) / 60))
