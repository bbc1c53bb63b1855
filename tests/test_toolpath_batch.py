"""The toolpath's whole-layer shortcuts give what their one-loop-at-a-time forms give."""
from __future__ import annotations

import numpy as np

from slicer import moves as mv
from slicer.paths import Loop
from slicer.seam import NearestTo, nearest_vertex
from slicer.toolpath import _closed_from, _closed_loops


def _loops(seed: int = 0, count: int = 9) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    # rounded to a 0.5 mm grid so loops hold vertices equally near the anchor (ties)
    return [np.round(rng.uniform(0, 20, size=(int(rng.integers(3, 12)), 2)) * 2) / 2
            for _ in range(count)]


def test_aligned_seam_starts_for_a_layer_are_each_loops_nearest_vertex():
    loops = _loops()
    anchor = np.array([3.0, 17.5])
    points = np.concatenate(loops)
    sizes = np.array([len(p) for p in loops])
    offset = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    owner = np.repeat(np.arange(len(loops)), sizes)
    starts = NearestTo(anchor).starts(points[:, 0], points[:, 1], offset, owner)
    assert starts.tolist() == [nearest_vertex(p, anchor) for p in loops]
    assert NearestTo(anchor)(loops[2], np.zeros(2)) == nearest_vertex(loops[2], anchor)


def test_closed_loops_are_the_loops_closed_from_their_first_vertex_in_turn():
    loops = _loops(1, 5)
    ordered = [(Loop(p, mv.WALL_INNER if i % 2 else mv.WALL_OUTER, 0, i % 2), i % len(p))
               for i, p in enumerate(loops)]
    pts, kinds = _closed_loops(ordered)
    assert np.array_equal(pts, np.concatenate([_closed_from(loop.points, first)
                                               for loop, first in ordered]))
    want = np.concatenate([np.r_[mv.TRAVEL, np.full(len(loop.points), loop.kind)]
                           for loop, _ in ordered]).astype(np.uint8)
    assert np.array_equal(kinds, want)
