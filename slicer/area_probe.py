"""The section area S(z) of a mesh at any height, from tables built once per mesh.

Each facet adds to twice the signed section area a function of z that is quadratic on each of
its two halves, the lower (lo, mid] and the upper (mid, hi] (slicer.intersect: the crossing
points move linearly along the long and the short edge). From the half's end vertex z0 (lo for
the lower half, hi for the upper), with u = z - z0, w the short edge's and W the long edge's
signed z extent from z0, and k the cross products of slicer.intersect's area terms:

    f(z) = alpha u + beta u^2,   alpha = k_short / w + k_long / W,   beta = k_both / (w W).

S(z) is half the sum over the halves active at z: a piecewise quadratic whose pieces change
only at vertex heights. `AreaProbe` sorts the distinct vertex heights once and keeps, for every
gap between two consecutive ones, the summed coefficients of the halves active there (prefix
sums of start and end events), so an area costs one searchsorted and a few multiplications
however many facets the mesh has. The halving schedule asks a few hundred heights per level;
before, each call gathered the (facet, height) pairs of 3DBenchy's 225k facets again.

Precision (slice_sections' polygons are the reference, to 1e-9 relative; ~1e-11 measured on
the shared models). The sums are taken about a local origin, the bottom of the BAND mm band the
gap lies in, so |z - origin| stays small and the terms do not cancel: a half spanning several
bands enters each band's sums in that band's frame. A half thinner than NARROW mm has alpha and
beta of order 1 / w, which would leave rounding residue in the running sums long after it ends;
those halves are kept apart, sorted by their bottom, and evaluated directly for the heights that
fall inside them (each height meets the few starting less than NARROW below it). A height
exactly on a vertex height sums its broad halves directly too: there the sums' rounding noise
(~1e-15 of the coordinates squared) would make a section shrinking to a point not quite 0.
"""
from __future__ import annotations


import numpy as np

from slicer.intersect import facet_table
from slicer.mesh import Mesh, per_mesh

NARROW = 1e-2  # mm: halves thinner than this are evaluated directly (1e-3 loses 1e-10 relative)
BAND = 1.0  # mm: height of the bands whose bottoms are the sums' origins
GROUP = 256  # heights summed directly at once: bounds the (height, half) pairs in memory


class AreaProbe:
    """S(z) of one mesh (see the module docstring); get it with `area_probe(mesh)`."""

    def __init__(self, mesh: Mesh):
        table = facet_table(mesh)
        ranked = vertex_heights(mesh)
        self.heights = ranked.heights
        n = len(table.z)
        ranks = ranked.corner_ranks  # (3, F) height ranks of lo, mid, hi
        self.corner_ranks = ranks  # slicer.schedule.staircase_cost sums its events by them
        x0, x1, x2 = (table.xy[:, i, 0] for i in range(3))
        y0, y1, y2 = (table.xy[:, i, 1] for i in range(3))
        z0, z1, z2 = (table.z[:, i] for i in range(3))
        # row 0: the lower half, from lo: k_short = lo x mid, k_long = hi x lo, W = span;
        # row 1: the upper half, from hi: k_short = hi x mid, k_long = lo x hi, W = -span.
        # k_both changes sign with W, so k_long / W and k_both / W are alike for both halves
        start_z = np.stack([z0, z2])
        w = z1 - start_z
        sign = np.where(table.long_first, 1.0, -1.0)
        k_short = np.stack([x0 * y1 - y0 * x1, x2 * y1 - y2 * x1]) * sign
        k_long = x2 * y0 - y2 * x0
        k_both = (x2 - x0) * (y1 - y0) - (y2 - y0) * (x1 - x0)
        self.cross = k_both  # twice each facet's XY area, signed: staircase_cost weighs by it
        span = (z2 - z0) * sign
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            alpha = k_short / w + k_long / span
            beta = k_both / span / w
        width = np.abs(w).ravel()
        start_z, alpha, beta = start_z.ravel(), alpha.ravel(), beta.ravel()
        is_wide = width >= NARROW
        wide = np.flatnonzero(is_wide)
        thin = np.flatnonzero(~is_wide & (width > 0))
        facet = thin % n
        self._narrow = _Narrow(start_z[thin], z1[facet], w.ravel()[thin], span[facet],
                               k_short.ravel()[thin], k_long[facet], k_both[facet])
        # half i of row h runs from rank ranks[h, f] to ranks[h + 1, f]
        self._broad_halves = (ranks[:2].ravel()[wide], ranks[1:].ravel()[wide], start_z[wide],
                              alpha[wide], beta[wide])
        self._broad: _Halves | None = None  # for heights on a vertex, built when first asked
        self._sum_broad(*self._broad_halves)

    def _sum_broad(self, rank_lo, rank_hi, z0, alpha, beta) -> None:
        """Prefix sums of the broad halves' coefficients, about each band's origin.

        Gap g (0..K for K heights) holds the z with heights[g-1] < z <= heights[g]; a half
        between the heights of ranks a < b is active in gaps a+1 .. b. About origin r its
        coefficients are (c0, c1, c2) = (alpha d + beta d^2, alpha + 2 beta d, beta), d = r - z0.
        """
        heights = self.heights
        n_gaps = len(heights) + 1
        if not len(heights):
            self.band_of_gap, self.origin = np.zeros(1, dtype=np.int64), np.zeros(1)
            self.sums = np.zeros((3, 1))
            return
        band_of_gap = ((np.append(heights, heights[-1]) - heights[0]) // BAND).astype(np.int64)
        n_bands = int(band_of_gap[-1]) + 1
        self.band_of_gap = band_of_gap
        self.origin = heights[0] + BAND * np.arange(n_bands)
        enter, leave = rank_lo + 1, rank_hi + 1
        band = band_of_gap[enter]
        parts = [(enter, leave, band, z0, alpha, beta)]
        # a half spanning several bands is entered again at each later band's first gap, so
        # each band's sums hold only terms in its own frame
        crossing = np.flatnonzero(band_of_gap[rank_hi] > band)
        if len(crossing):
            band_start = np.searchsorted(band_of_gap, np.arange(n_bands + 1), side="left")
            first, last = band[crossing], band_of_gap[rank_hi[crossing]]
            count = last - first
            which = np.repeat(np.arange(len(crossing)), count)
            later = first[which] + 1 + (np.arange(len(which))
                                         - np.repeat(np.cumsum(count) - count, count))
            piece = crossing[which]
            # each part ends where the next band starts, the last where the half ends
            later_leave = np.where(later == last[which], leave[piece], band_start[later + 1])
            leave[crossing] = band_start[first + 1]
            parts.append((band_start[later], later_leave, later, z0[piece], alpha[piece],
                          beta[piece]))
        steps = np.zeros((3, n_gaps))
        for enter, leave, band, z0, alpha, beta in parts:
            d = self.origin[band] - z0
            beta_d = beta * d
            for row, c in enumerate((d * (alpha + beta_d), alpha + 2 * beta_d, beta)):
                steps[row] += (np.bincount(enter, weights=c, minlength=n_gaps)
                               - np.bincount(leave, weights=c, minlength=n_gaps))
        self.sums = np.cumsum(steps, axis=1)

    def areas(self, zs) -> np.ndarray:
        """S(z) at every height of `zs` (any order), as slice_sections' polygons measure it."""
        zs = np.asarray(zs, dtype=np.float64).ravel()
        if not len(self.heights):
            return np.zeros(len(zs))
        gap = np.searchsorted(self.heights, zs, side="left")
        dz = zs - self.origin[self.band_of_gap[gap]]
        s0, s1, s2 = self.sums[:, gap]
        twice = s0 + dz * (s1 + dz * s2)
        # on a vertex height the halves starting or ending there are exactly 0, where the sums
        # leave rounding noise (~1e-15 of the coordinates squared): a section shrinking to a
        # point (an apex) must come out 0, so such heights sum their broad halves directly
        on_vertex = np.flatnonzero(self.heights[np.minimum(gap, len(self.heights) - 1)] == zs)
        if len(on_vertex):
            if self._broad is None:
                rank_lo, rank_hi, z0, alpha, beta = self._broad_halves
                self._broad = _Halves(self.heights[rank_lo], self.heights[rank_hi], z0, alpha,
                                      beta)
            twice[on_vertex] = self._broad.at(zs[on_vertex])
        return 0.5 * (twice + self._narrow.at(zs))


class _Halves:
    """Halves active on (bottom, top], each adding u (alpha + u beta), u = z - z0, to twice
    the area; `at` finds them per height by searchsorted, for the few heights asked."""

    def __init__(self, bottom, top, z0, alpha, beta):
        self.bottom, self.top, self.z0, self.alpha, self.beta = bottom, top, z0, alpha, beta

    def at(self, zs: np.ndarray) -> np.ndarray:
        """Twice their signed area at each of `zs`, GROUP heights at a time (a height meets
        thousands of halves on a big mesh)."""
        order = np.argsort(zs, kind="stable")
        out = np.zeros(len(zs))
        for g in range(0, len(zs), GROUP):
            rows = order[g: g + GROUP]
            z = zs[rows]
            first = np.searchsorted(z, self.bottom, side="right")
            count = np.searchsorted(z, self.top, side="right") - first
            half = np.repeat(np.arange(len(count)), count)
            query = first[half] + np.arange(len(half)) - np.repeat(np.cumsum(count) - count, count)
            out[rows] = self._sum(z, query, half)
        return out

    def _sum(self, zs: np.ndarray, query: np.ndarray, half: np.ndarray) -> np.ndarray:
        u = zs[query] - self.z0[half]
        return np.bincount(query, weights=u * (self.alpha[half] + u * self.beta[half]),
                           minlength=len(zs))


class _Narrow(_Halves):
    """The thin halves, sorted by bottom: a height meets only those starting less than
    NARROW below it, found by two searchsorted over the heights asked.

    They are evaluated through the fractions t = u / w and s = u / W of their short and long
    edge, both in [0, 1], as t k_short + s k_long + t s k_both: alpha and beta, of order 1 / w,
    overflow for a half a few ulps thin (a part turned by 1e-308 rad), and inf * 0 is NaN."""

    def __init__(self, z0, z_mid, w, span, k_short, k_long, k_both):
        bottom = np.minimum(z0, z_mid)
        order = np.argsort(bottom)
        super().__init__(bottom[order], np.maximum(z0, z_mid)[order], z0[order], None, None)
        self.w, self.span = w[order], span[order]
        self.k_short, self.k_long, self.k_both = k_short[order], k_long[order], k_both[order]

    def _sum(self, zs: np.ndarray, query: np.ndarray, half: np.ndarray) -> np.ndarray:
        u = zs[query] - self.z0[half]
        t, s = u / self.w[half], u / self.span[half]
        return np.bincount(query, weights=t * self.k_short[half]
                           + s * (self.k_long[half] + t * self.k_both[half]),
                           minlength=len(zs))

    def at(self, zs: np.ndarray) -> np.ndarray:
        if not len(self.bottom):
            return np.zeros(len(zs))
        # active: bottom < z <= top, and top - bottom < NARROW, so bottom > z - NARROW
        first = np.searchsorted(self.bottom, zs - NARROW, side="left")
        count = np.searchsorted(self.bottom, zs, side="left") - first
        query = np.repeat(np.arange(len(zs)), count)
        half = first[query] + np.arange(len(query)) - np.repeat(np.cumsum(count) - count, count)
        keep = zs[query] <= self.top[half]
        return self._sum(zs, query[keep], half[keep])


def distinct(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """np.unique(values, return_inverse=True) by an unstable sort (its stable one is ~5x
    slower on 100k floats, and ties need no order)."""
    order = np.argsort(values)
    ordered = values[order]
    new = np.empty(len(values), dtype=bool)
    new[:1] = True
    np.not_equal(ordered[1:], ordered[:-1], out=new[1:])
    rank = np.empty(len(values), dtype=np.int64)
    rank[order] = np.cumsum(new) - 1
    return ordered[new], rank


class VertexHeights:
    """The mesh's distinct vertex heights, sorted, and the rank among them of each facet's
    lo, mid and hi corner (the facet table's order): the area probe's gaps, and the slope
    profile's elementary intervals (slicer.schedule.probe), sorted once for both."""

    def __init__(self, mesh: Mesh):
        self.heights, rank = distinct(np.ascontiguousarray(mesh.vertices[:, 2]))
        self.corner_ranks = rank[facet_table(mesh).corners.T]  # (3, F)


vertex_heights = per_mesh(VertexHeights)
area_probe = per_mesh(AreaProbe)  # the mesh's AreaProbe, built on first use
