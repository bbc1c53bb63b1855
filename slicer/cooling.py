"""Cooling: the part-cooling fan per layer and the minimum layer time.

Fan: off for the first `fan_off_layers` layers (the plastic must stay hot to grip the bed), then
`fan_percent`; lines of `;TYPE:BRIDGE` get `bridge_fan_percent` while they print (slicer/gcode.py
writes the M106 lines from `layer_fan`).

Minimum layer time, as Cura and PrusaSlicer do it: a layer the estimate says takes less than
`min_layer_time` seconds has its extruding moves slowed by one factor so that it takes that long,
never below `min_print_speed` (travels keep their speed: slowing them cools nothing). The layer
times come from the planner model (slicer.estimate), and the job is estimated again afterwards.
A layer still quicker than that at `min_print_speed` (a tiny one) can, with
`min_layer_time_lift` > 0, end by lifting the head that far off the part and waiting out the
rest (G4), as Cura's "lift head" does; the wait is added to the layer's last move time, so the
job's time, M73 progress and estimates count it (`lift_waits`).
"""
from __future__ import annotations

import numpy as np

from slicer import moves as mv
from slicer.settings import SliceSettings

_EXTRUDING = np.zeros(256, bool)
_EXTRUDING[list(mv.EXTRUDING_KINDS)] = True


def fan_byte(percent: float) -> int:
    """M106's S value (0-255) for a percentage."""
    return int(round(255 * min(max(percent, 0.0), 100.0) / 100))


def layer_fan(settings: SliceSettings, n_layers: int) -> np.ndarray:
    """The fan's S value (0-255) for each layer."""
    fan = np.full(n_layers, fan_byte(settings.fan_percent), dtype=np.int64)
    fan[:settings.fan_off_layers] = 0
    return fan


def layer_seconds(times: np.ndarray, layer_starts: np.ndarray) -> np.ndarray:
    """Seconds of each layer from the per-move times."""
    elapsed = np.concatenate([[0.0], np.cumsum(times)])
    return elapsed[layer_starts[1:]] - elapsed[layer_starts[:-1]]


def slow_short_layers(moves: np.ndarray, layer_starts: np.ndarray, times: np.ndarray,
                      settings: SliceSettings) -> tuple[np.ndarray, np.ndarray]:
    """The moves with the extrusion of layers quicker than `min_layer_time` slowed down, and
    the factor (<= 1) each layer's extrusion feed rates were scaled by."""
    n = len(layer_starts) - 1
    factor = np.ones(n)
    if settings.min_layer_time <= 0 or n == 0 or len(moves) == 0:
        return moves, factor
    row_layer = np.repeat(np.arange(n), np.diff(layer_starts))
    extruding = _EXTRUDING[moves["kind"]]
    printing = np.bincount(row_layer, weights=np.where(extruding, times, 0.0), minlength=n)
    total = layer_seconds(times, layer_starts)
    other = total - printing
    short = (total < settings.min_layer_time) & (printing > 0)
    if not short.any():
        return moves, factor
    # the printing moves must fill what the travels leave of the minimum time
    wanted = np.maximum(settings.min_layer_time - other, printing)
    factor[short] = printing[short] / wanted[short]
    slowed = moves.copy()
    rows = extruding & short[row_layer]
    scaled = slowed["f"][rows] * factor[row_layer[rows]]
    floor = np.minimum(settings.min_print_speed, slowed["f"][rows])  # never speeds a move up
    slowed["f"][rows] = np.maximum(scaled, floor)
    return slowed, factor


def lift_waits(times: np.ndarray, layer_starts: np.ndarray, settings: SliceSettings,
               machine) -> tuple[np.ndarray, np.ndarray]:
    """(move times with each wait added to its layer's last move, seconds each layer waits
    with the head lifted). No layer waits without `min_layer_time_lift`, nor the last one
    (nothing prints after it), nor one that prints nothing; the lift's own up and down
    moves at the Z feed rate come out of the wait."""
    n = len(layer_starts) - 1
    waits = np.zeros(max(n, 0))
    if settings.min_layer_time_lift <= 0 or settings.min_layer_time <= 0 or n < 2:
        return times, waits
    lift_s = 2 * settings.min_layer_time_lift / machine.max_feedrate[2]
    short = settings.min_layer_time - layer_seconds(times, layer_starts) - lift_s
    waits[:-1] = np.where(short[:-1] > 0.05, short[:-1], 0.0)
    waits[np.diff(layer_starts) == 0] = 0.0
    if not waits.any():
        return times, waits
    times = times.copy()
    at = np.flatnonzero(waits)
    times[layer_starts[at + 1] - 1] += waits[at] + lift_s
    return times, waits
