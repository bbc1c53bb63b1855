"""G2/G3 as the simulated firmware plans them: Marlin's plan_arc, chord by chord.

The firmware side of arcs (the slicer's estimate reads them with slicer/arcs.py; drivers never
import the slicer, and each side models the firmware on its own): centre from I/J or R, angle by
one atan2 (clockwise: minus a full turn; zero back to the start: a whole circle), chords of
MM_PER_ARC_SEGMENT, at least MIN_CIRCLE_SEGMENTS a turn, Z and E shared out evenly.
"""
from __future__ import annotations

import math

MM_PER_ARC_SEGMENT = 1.0
MIN_CIRCLE_SEGMENTS = 72


def arc_targets(position: list[float], target: list[float], p: dict, clockwise: bool
                ) -> list[list[float]]:
    """The XYZE end point of every chord of the arc from `position` to `target`; [] when the
    parameters are bad (Marlin: "Error:G2/G3 bad parameters") or the arc is under 1 um."""
    (x0, y0), (x1, y1) = position[:2], target[:2]
    r = p.get("R")
    if r is not None:
        dx, dy = (x1 - x0) / 2, (y1 - y0) / 2
        half = math.hypot(dx, dy)
        if not r or not half:
            return []
        e = -1.0 if clockwise ^ (r < 0) else 1.0
        h = math.sqrt(max((r - half) * (r + half), 0.0))
        i, j = dx - dy / half * e * h, dy + dx / half * e * h
    else:
        i, j = p.get("I") or 0.0, p.get("J") or 0.0
        if not i and not j:
            return []
    cx, cy = x0 + i, y0 + j
    ra, rb = -i, -j
    ta, tb = x1 - cx, y1 - cy
    turn = math.atan2(ra * tb - rb * ta, ra * ta + rb * tb)
    if turn < 0:
        turn += 2 * math.pi
    least = max(math.ceil(MIN_CIRCLE_SEGMENTS * turn / (2 * math.pi)), 1)
    if clockwise:
        turn -= 2 * math.pi
    if abs(turn) < 1e-6 and abs(x1 - x0) < 1e-6 and abs(y1 - y0) < 1e-6:
        turn, least = 2 * math.pi, MIN_CIRCLE_SEGMENTS
    rise = target[2] - position[2]
    flat = math.hypot(ra, rb) * turn
    travel = math.hypot(flat, rise) if rise else abs(flat)
    if travel < 1e-3:
        return []
    count = max(math.floor(travel / MM_PER_ARC_SEGMENT), least)
    chords = []
    for k in range(1, count):
        a = turn * k / count
        c, s = math.cos(a), math.sin(a)
        chords.append([cx + ra * c - rb * s, cy + ra * s + rb * c,
                       position[2] + rise * k / count,
                       position[3] + (target[3] - position[3]) * k / count])
    chords.append(list(target))
    return chords
