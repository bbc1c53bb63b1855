"""Seams: where each wall loop starts (and ends), `settings.seam`.

- "nearest": the vertex nearest the nozzle, the shortest travel; seams wander over the part.
- "rear": the loop's rear-most vertex (largest y), the middle one of a straight back edge, so
  the seam sits at the back of the part where it is seen least.
- "aligned": the vertex nearest one anchor for the whole job, the rear-left corner of the
  part's walls: every layer's seam lands on the same corner or the same line up a round part.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from slicer.paths import Loop

_TIE = 1e-3  # mm: vertices this close to the rear-most one are as far back

SeamRule = Callable[[np.ndarray, np.ndarray], int]


def job_anchor(layer_walls: Sequence[Sequence[Loop]]) -> np.ndarray | None:
    """The rear-left corner (x min, y max) of every wall of the job."""
    lows = [np.asarray(w.points, float).min(axis=0) for walls in layer_walls for w in walls
            if len(w.points)]
    highs = [np.asarray(w.points, float).max(axis=0) for walls in layer_walls for w in walls
             if len(w.points)]
    if not lows:
        return None
    return np.array([np.min(lows, axis=0)[0], np.max(highs, axis=0)[1]])


def seam_rule(mode: str, anchor: np.ndarray | None) -> SeamRule | None:
    """A function (loop points, nozzle position) -> start vertex; None for "nearest"."""
    if mode == "rear":
        return rear_vertex
    if mode == "aligned" and anchor is not None:
        return lambda points, pos: nearest_vertex(points, anchor)
    return None


def nearest_vertex(points: np.ndarray, pos: np.ndarray) -> int:
    return int(np.argmin(((np.asarray(points, float) - pos) ** 2).sum(axis=1)))


def rear_vertex(points: np.ndarray, pos: np.ndarray) -> int:
    """The rear-most vertex; among equally rear ones the one nearest the loop's middle x."""
    points = np.asarray(points, float)
    y = points[:, 1]
    rear = np.flatnonzero(y >= y.max() - _TIE)
    middle = 0.5 * (points[:, 0].min() + points[:, 0].max())
    return int(rear[np.argmin(np.abs(points[rear, 0] - middle))])
