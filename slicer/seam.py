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
    points = [np.asarray(w.points, float) for walls in layer_walls for w in walls
              if len(w.points)]
    if not points:
        return None
    every = np.concatenate(points)  # one reduction per column, not two per loop
    return np.array([every[:, 0].min(), every[:, 1].max()])


def seam_rule(mode: str, anchor: np.ndarray | None) -> SeamRule | None:
    """A function (loop points, nozzle position) -> start vertex; None for "nearest"."""
    if mode == "rear":
        return rear_vertex
    if mode == "aligned" and anchor is not None:
        return NearestTo(anchor)
    return None


class NearestTo:
    """The seam rule "the vertex nearest a fixed point" (the aligned seam's anchor): it does
    not depend on the nozzle, so `starts` answers for every loop of a layer at once."""

    def __init__(self, anchor: np.ndarray) -> None:
        self.anchor = anchor

    def __call__(self, points: np.ndarray, pos: np.ndarray) -> int:
        return nearest_vertex(points, self.anchor)

    def starts(self, x: np.ndarray, y: np.ndarray, offset: np.ndarray,
               owner: np.ndarray) -> np.ndarray:
        """The start vertex of each loop (its points x[offset[i]:offset[i + 1]], owner the
        loop of each point): the first nearest, as nearest_vertex picks it."""
        d2 = (x - self.anchor[0]) ** 2 + (y - self.anchor[1]) ** 2
        hits = np.flatnonzero(d2 == np.minimum.reduceat(d2, offset)[owner])
        first = np.ones(len(hits), bool)
        np.not_equal(owner[hits[1:]], owner[hits[:-1]], out=first[1:])
        return hits[first] - offset


def nearest_vertex(points: np.ndarray, pos: np.ndarray) -> int:
    return int(np.argmin(((np.asarray(points, float) - pos) ** 2).sum(axis=1)))


def rear_vertex(points: np.ndarray, pos: np.ndarray) -> int:
    """The rear-most vertex; among equally rear ones the one nearest the loop's middle x."""
    points = np.asarray(points, float)
    y = points[:, 1]
    rear = np.flatnonzero(y >= y.max() - _TIE)
    middle = 0.5 * (points[:, 0].min() + points[:, 0].max())
    return int(rear[np.argmin(np.abs(points[rear, 0] - middle))])
