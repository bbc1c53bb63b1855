"""Paper 4.3, first half: chaining crossing segments into closed loops, all planes at once.

A segment ends on the mesh edge where the next one starts, so "next" is found by matching
(plane, edge) keys — integers, never float coordinates. Matching the sorted end keys against
the sorted start keys gives a permutation of the segments whose cycles are the loops (an edge
shared by four facets simply pairs its two arrivals with its two departures). The cycles are
found and ordered by pointer jumping: O(S log L) numpy work, no Python loop per segment.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slicer.errors import SliceError
from slicer.intersect import Segments

# points of a loop closer than this (mm) to the one before are the same point: the plane went
# through a vertex, and several edges met it there
DUPLICATE_POINT = 1e-9


@dataclass(frozen=True)
class Loops:
    """Closed loops, points in order (first not repeated), grouped by plane in plane order."""
    points: np.ndarray  # (N, 2)
    offsets: np.ndarray  # (L + 1,) loop i is points[offsets[i]:offsets[i + 1]]
    plane: np.ndarray  # (L,) plane index of each loop
    area: np.ndarray  # (L,) signed area: > 0 counter-clockwise (outer), < 0 clockwise (hole)

    @property
    def count(self) -> int:
        return len(self.plane)

    def point_loop(self) -> np.ndarray:
        """(N,) loop index of each point."""
        return np.repeat(np.arange(self.count), np.diff(self.offsets))


def successor(seg: Segments, n_edges: int) -> np.ndarray:
    """next[i]: the segment that starts where segment i ends."""
    start_key = seg.plane * np.int64(n_edges) + seg.start_edge
    end_key = seg.plane * np.int64(n_edges) + seg.end_edge
    by_start = np.argsort(start_key, kind="stable")
    by_end = np.argsort(end_key, kind="stable")
    mismatch = start_key[by_start] != end_key[by_end]
    if mismatch.any():
        plane = int(seg.plane[by_start[np.argmax(mismatch)]])
        raise SliceError(f"the section on plane {plane} does not close: the mesh is open there")
    nxt = np.empty(len(seg.plane), dtype=np.int64)
    nxt[by_end] = by_start
    return nxt


def cycle_order(nxt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The segments in loop order and each loop's length; a loop is headed by its smallest
    index, so loops come out in the order of their first segment.

    Pointer jumping over windows of doubling length finds, for every segment, the smallest
    index on its cycle (the head) and how many steps ahead it lies; that places the segment
    in the output without a sort.
    """
    n = len(nxt)
    label = np.arange(n)
    ahead = np.zeros(n, dtype=np.int64)  # steps from i forward to label[i]
    jump, step = nxt.copy(), 1
    while True:
        further = label[jump]
        better = further < label  # ties keep the nearer occurrence once a window wraps
        if not better.any():
            break
        label = np.where(better, further, label)
        ahead = np.where(better, ahead[jump] + step, ahead)
        jump, step = jump[jump], 2 * step
    lengths = np.bincount(label, minlength=n)
    first = np.cumsum(lengths) - lengths
    rank = (lengths[label] - ahead) % lengths[label]  # steps from the head to i
    order = np.empty(n, dtype=np.int64)
    order[first[label] + rank] = np.arange(n)
    return order, lengths[lengths > 0]


def chain(seg: Segments, n_edges: int) -> Loops:
    """Closed loops from the segments of one or more planes."""
    if len(seg.plane) == 0:
        return Loops(np.zeros((0, 2)), np.zeros(1, dtype=np.int64),
                     np.zeros(0, dtype=np.int64), np.zeros(0))
    order, lengths = cycle_order(successor(seg, n_edges))
    points = seg.start[order]
    loop = np.repeat(np.arange(len(lengths)), lengths)
    first = np.cumsum(lengths) - lengths
    prev = np.arange(len(points)) - 1
    prev[first] = first + lengths - 1
    keep = np.hypot(*(points - points[prev]).T) > DUPLICATE_POINT
    points, loop = points[keep], loop[keep]
    counts = np.bincount(loop, minlength=len(lengths))
    real = counts >= 3
    points, loop = points[real[loop]], loop[real[loop]]
    plane = seg.plane[order[first]][real]
    counts = counts[real]
    offsets = np.r_[0, np.cumsum(counts)]
    return Loops(points, offsets, plane, _signed_areas(points, offsets))


def _signed_areas(points: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    n_loops = len(offsets) - 1
    if n_loops == 0:
        return np.zeros(0)
    loop = np.repeat(np.arange(n_loops), np.diff(offsets))
    nxt = np.arange(len(points)) + 1
    nxt[offsets[1:] - 1] = offsets[:-1]
    centred = points - points.mean(axis=0)
    a, b = centred, centred[nxt]
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return 0.5 * np.bincount(loop, weights=cross, minlength=n_loops)
