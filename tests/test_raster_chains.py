"""The raster chains of many sets found in one pass equal those of each set found alone, and
those of the one-set-at-a-time code they replaced (kept here as the reference)."""
from __future__ import annotations

import numpy as np
import pytest
import shapely

from slicer.infill import raster
from slicer.raster_chains import SAME_LINE, raster_chains


def _reference_chains(segs):
    """The per-set chain search as slicer/toolpath.py did it before the batching."""
    d = segs[:, 1] - segs[:, 0]
    length = np.hypot(d[:, 0], d[:, 1])
    u = d[int(np.argmax(length))] / max(float(length.max()), 1e-12)
    normal = np.array([-u[1], u[0]])
    along = segs @ u
    backwards = along[:, 0] > along[:, 1]
    segs = np.where(backwards[:, None, None], segs[:, ::-1], segs)
    along = np.sort(along, axis=1)
    offset = segs.mean(axis=1) @ normal
    by_line = np.lexsort((along[:, 0], offset))
    new_line = np.diff(offset[by_line]) > SAME_LINE
    line = np.concatenate([[0], np.cumsum(new_line)])
    line_first = np.concatenate([[0], np.flatnonzero(new_line) + 1])
    column = np.arange(len(segs)) - line_first[line]
    gaps = np.diff(offset[by_line][line_first]) if len(line_first) > 1 else np.zeros(0)
    spacing = float(np.sort(gaps)[len(gaps) // 2]) if len(gaps) else 0.0
    by_chain = np.lexsort((line, column))
    seq = by_line[by_chain]
    ln, col, lo, hi, off = (line[by_chain], column[by_chain], along[seq, 0], along[seq, 1],
                            offset[seq])
    cut = ((col[1:] != col[:-1]) | (ln[1:] != ln[:-1] + 1) | (lo[1:] > hi[:-1])
           | (hi[1:] < lo[:-1]) | (off[1:] - off[:-1] > 2 * spacing + SAME_LINE))
    return segs, np.split(seq, np.flatnonzero(cut) + 1)


def _sets():
    """Raster lines of a few shapes with holes and islands, at several angles, a single
    segment, an empty set and a random jumble."""
    ring = shapely.Point(0, 0).buffer(20).difference(shapely.Point(3, 2).buffer(6))
    two = shapely.union(shapely.box(-30, -5, -10, 15), shapely.box(5, -20, 25, 0))
    comb = shapely.union_all([shapely.box(x, 0, x + 2, 30) for x in range(0, 30, 5)]
                             + [shapely.box(0, 0, 30, 3)])
    sets = [raster([shape], [angle], spacing)[0] for shape in (ring, two, comb)
            for spacing, angle in ((0.8, 0.0), (2.0, 45.0), (1.1, 90.0), (0.45, 30.0))]
    rng = np.random.default_rng(0)
    return sets + [np.array([[[0.0, 0.0], [5.0, 0.0]]]), np.zeros((0, 2, 2)),
                   rng.uniform(-10, 10, size=(40, 2, 2))]


def test_chains_in_one_pass_equal_the_one_set_code():
    sets = _sets()
    assert sum(len(s) > 1 for s in sets) >= 12
    for s, found in zip(sets, raster_chains(sets)):
        if len(s) == 0:
            assert found is None
            continue
        segs, chains = _reference_chains(np.asarray(s, float).reshape(-1, 2, 2))
        assert np.array_equal(found.segs, segs)
        got = np.split(found.seq, found.bounds[1:-1])
        assert len(got) == len(chains) and all(np.array_equal(a, b)
                                               for a, b in zip(got, chains))
        first, last = [c[0] for c in chains], [c[-1] for c in chains]
        assert np.array_equal(found.entries[:, 0], segs[first, 0])
        assert np.array_equal(found.entries[:, 3], segs[last, 1])


@pytest.mark.parametrize("order", [slice(None), slice(None, None, -1)])
def test_a_sets_chains_do_not_depend_on_the_sets_beside_it(order):
    sets = _sets()[order]
    alone = [raster_chains([s])[0] for s in sets]
    for found, single in zip(raster_chains(sets), alone):
        assert (found is None) == (single is None)
        if found is not None:
            for name in ("segs", "seq", "bounds", "entries", "exits"):
                assert np.array_equal(getattr(found, name), getattr(single, name)), name
