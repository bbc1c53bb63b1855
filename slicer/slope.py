"""The steepest facet a layer crosses, for many layers at once.

Both the paper's cusp check and the cusp strategy need, per layer (lo, hi), the largest |n_z| of
the facets whose z extent overlaps the open interval (the classic cusp height is then
thickness x |n_z|). Facets lying flat are excluded: they sit on layer boundaries (features).

The z axis is cut at every facet's zmin and zmax into elementary intervals; within one, the set
of crossing facets is constant. Each facet's |n_z| is painted onto the intervals it spans with
the sparse-table trick (two overlapping power-of-two blocks per facet, pushed down level by
level), then a sparse table answers any range maximum in O(1): building is O(F log F) numpy,
a query batch is a few vectorised gathers. A PrusaSlicer-style walk over sorted facets per layer
would be a Python loop over 225k facets for 3DBenchy.
"""
from __future__ import annotations

import numpy as np

from slicer.features import FLAT_TOL


def _levels(n: int) -> int:
    return max(1, int(n).bit_length())


class SlopeProfile:
    """max |n_z| of the non-flat facets crossing (lo, hi), optionally only those meeting a box."""

    def __init__(self, triangles: np.ndarray, normals: np.ndarray,
                 xy_box: tuple[float, float, float, float] | None = None):
        tri = np.asarray(triangles, dtype=float)
        nz = np.abs(np.asarray(normals, dtype=float)[:, 2])
        zmin, zmax = tri[:, :, 2].min(axis=1), tri[:, :, 2].max(axis=1)
        keep = (zmax - zmin) > FLAT_TOL
        if xy_box is not None:
            x0, y0, x1, y1 = xy_box
            xy_lo, xy_hi = tri[:, :, :2].min(axis=1), tri[:, :, :2].max(axis=1)
            keep &= (xy_lo[:, 0] <= x1) & (xy_hi[:, 0] >= x0) & (xy_lo[:, 1] <= y1) & (xy_hi[:, 1] >= y0)
        zmin, zmax, nz = zmin[keep], zmax[keep], nz[keep]
        self.edges = np.unique(np.concatenate([zmin, zmax]))
        n = max(len(self.edges) - 1, 0)
        self._table: list[np.ndarray] = [self._paint(zmin, zmax, nz, n)]

    def _paint(self, zmin, zmax, w, n) -> np.ndarray:
        """Per elementary interval, the largest weight of the facets spanning it."""
        if n == 0:
            return np.zeros(0)
        i0 = np.searchsorted(self.edges, zmin)
        i1 = np.searchsorted(self.edges, zmax)  # exclusive: the facet ends at edges[i1]
        span = i1 - i0
        k = np.floor(np.log2(span)).astype(int)
        levels = [np.zeros(n) for _ in range(int(k.max()) + 1)]
        for level in np.unique(k):
            sel = k == level
            np.maximum.at(levels[level], i0[sel], w[sel])
            np.maximum.at(levels[level], i1[sel] - (1 << level), w[sel])
        for level in range(len(levels) - 1, 0, -1):
            width, half = 1 << level, 1 << (level - 1)
            block = levels[level][: n - width + 1]
            below = levels[level - 1]
            np.maximum(below[: n - width + 1], block, out=below[: n - width + 1])
            np.maximum(below[half: half + len(block)], block, out=below[half: half + len(block)])
        return levels[0]

    def _grow(self, level: int) -> None:
        while len(self._table) <= level:
            prev, half = self._table[-1], 1 << (len(self._table) - 1)
            self._table.append(np.maximum(prev[:-half], prev[half:]) if len(prev) > half
                               else np.zeros(0))

    def max_slope(self, lo, hi) -> np.ndarray:
        """Largest |n_z| over facets whose z extent overlaps (lo, hi); 0 where none does."""
        lo, hi = np.atleast_1d(np.asarray(lo, dtype=float)), np.atleast_1d(np.asarray(hi, dtype=float))
        out = np.zeros(np.broadcast(lo, hi).shape)
        n = len(self._table[0])
        if n == 0:
            return out
        # elementary interval j is (edges[j], edges[j+1]); it overlaps (lo, hi) iff
        # edges[j] < hi and edges[j+1] > lo
        j_lo = np.clip(np.searchsorted(self.edges, lo, side="right") - 1, 0, n - 1)
        j_hi = np.minimum(np.searchsorted(self.edges, hi, side="left") - 1, n - 1)
        ok = (j_hi >= j_lo) & (hi > lo) & (self.edges[j_lo + 1] > lo)
        if not ok.any():
            return out
        a, b = j_lo[ok], j_hi[ok]
        length = b - a + 1
        k = np.floor(np.log2(length)).astype(int)
        self._grow(int(k.max()))
        res = np.zeros(len(a))
        for level in np.unique(k):
            sel = k == level
            row = self._table[level]
            res[sel] = np.maximum(row[a[sel]], row[b[sel] - (1 << level) + 1])
        out[ok] = res
        return out
