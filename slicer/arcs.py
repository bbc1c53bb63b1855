"""G2/G3 arcs as the chords Marlin's plan_arc cuts them into, so a file of arcs is timed and
measured as the firmware will run it.

Marlin (bugfix-2.1.x, G2_G3.cpp) takes the centre from I/J (offset from the start) or from R
(negative R: the longer way round), measures the angle counter-clockwise with one atan2 (a
clockwise arc is that minus a full turn), reads a zero angle back to the start as a full
circle, and cuts the arc into segments of MM_PER_ARC_SEGMENT (1 mm), at least MIN_CIRCLE_SEGMENTS
per full turn; Z and E move linearly with the segment count (helical arcs).
"""
from __future__ import annotations

import math

import numpy as np

MM_PER_ARC_SEGMENT = 1.0
MIN_CIRCLE_SEGMENTS = 72
_NEAR = 1e-6


def arc_centre_offset(start: tuple[float, float], end: tuple[float, float], i: float | None,
                      j: float | None, r: float | None, clockwise: bool
                      ) -> tuple[float, float] | None:
    """The centre as an offset from the start (Marlin's I/J), or None when the arc is invalid
    (no I/J/R, a zero offset, or R with the end on the start)."""
    if r is not None:
        dx, dy = (end[0] - start[0]) / 2, (end[1] - start[1]) / 2
        half = math.hypot(dx, dy)
        if not r or half == 0:
            return None
        side = -1.0 if clockwise ^ (r < 0) else 1.0
        h2 = (r - half) * (r + half)
        h = math.sqrt(h2) if h2 >= 0 else 0.0
        return dx - dy / half * side * h, dy + dx / half * side * h
    offset = (i or 0.0, j or 0.0)
    return None if offset == (0.0, 0.0) else offset


def arc_fractions(start: tuple[float, float], end: tuple[float, float],
                  offset: tuple[float, float], clockwise: bool, dz: float = 0.0
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The chord end points (K, 2) of the arc, the last one exactly `end`, and the fraction of
    the move (Z, E) done at each; empty when the arc is shorter than 1 um."""
    ax, ay = -offset[0], -offset[1]  # radius vector from the centre to the start
    cx, cy = start[0] + offset[0], start[1] + offset[1]
    bx, by = end[0] - cx, end[1] - cy
    radius = math.hypot(ax, ay)
    angle = math.atan2(ax * by - ay * bx, ax * bx + ay * by)
    if angle < 0:
        angle += 2 * math.pi
    min_segments = max(math.ceil(MIN_CIRCLE_SEGMENTS * angle / (2 * math.pi)), 1)
    if clockwise:
        angle -= 2 * math.pi
    if abs(angle) < _NEAR and abs(bx - ax) < _NEAR and abs(by - ay) < _NEAR:
        angle = 2 * math.pi  # back to the start: a whole circle
        min_segments = MIN_CIRCLE_SEGMENTS
    flat = radius * angle
    travel = math.hypot(flat, dz) if dz else abs(flat)
    if travel < 1e-3:
        return np.zeros((0, 2)), np.zeros(0)
    segments = max(math.floor(travel / MM_PER_ARC_SEGMENT), min_segments)
    k = np.arange(1, segments + 1)
    theta = angle * k / segments
    cos, sin = np.cos(theta), np.sin(theta)
    points = np.column_stack([cx + ax * cos - ay * sin, cy + ax * sin + ay * cos])
    points[-1] = end
    return points, k / segments
