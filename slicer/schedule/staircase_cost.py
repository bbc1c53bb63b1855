"""The staircase error of any candidate layer, from one cumulative function of the facets.

slicer.report.staircase ("facets", the project's one staircase measure) gives a layer [a, b]
the volume (b - a) / 4 x sum over sloped facets of |n_z| x (the facet's area inside [a, b]).
With G(z) = sum over sloped facets of |n_z| area_f x (fraction of the facet below z), the
horizontal projection of the sloped surface below z, that is

    cost(a, b) = (b - a) (G(b) - G(a)) / 4

so G at the candidate boundaries prices every candidate layer at once. A flat face adds its
area times its distance to the nearest boundary: features on boundaries add nothing, and a
feature merged away (slicer.schedule.features) adds area x min(z - a, b - z) to the layer
holding it, as the measure counts it.

G is exact, per facet the piecewise quadratic area fraction the measure uses (area_below):
(z - z0)^2 / (S w1) on the lower half (z0, z1], 1 - (z2 - z)^2 / (S w2) on the upper half
(z1, z2], with S = z2 - z0. Tall facets (S >= SHORT, no half thinner than NARROW but flat) are
summed once per mesh as prefix sums of the halves' polynomial coefficients over the distinct
vertex heights that slicer.area_probe sorts anyway (the paper's schedule builds it), about the
part's mid-height (coefficients up to ~w / (SHORT NARROW), so the sums' rounding stays
~1e-5 mm² on 3DBenchy): G at a height is then one search among the vertex heights. Short
facets, whose coefficients are ~1/S^2, are summed directly on the few (facet, query) pairs
inside their span. A search over many layer counts then prices each candidate layer from two
lookups.

This cost is Monge: for a <= a' <= b <= b', cost(a, b) + cost(a', b') <= cost(a, b') +
cost(a', b) (the difference is (b'-b)(G(a')-G(a)) + (a'-a)(G(b')-G(b)) >= 0, G increasing), so
the best error for N layers is convex in N and a Lagrangian price per layer reaches every
count on the lower hull exactly (slicer.schedule.optimal).
"""
from __future__ import annotations

import numpy as np

from slicer.intersect import facet_table
from slicer.mesh import per_mesh
from slicer.schedule.features import FLAT_TOL

SHORT = 0.02  # mm: facets shorter than this are summed directly, per (facet, query) pair
NARROW = 1e-3  # mm: so are facets with a half this thin (its coefficients are ~1 / width)
_MAX_PAIRS = 2_000_000


class SlopeArea:
    """G(z): the horizontal projection of the part's sloped surface below z (mm^2)."""

    def __init__(self, mesh):
        # |n_z| x area is the facet's area projected on XY: half the z of its edges' cross
        # product, which slicer.area_probe (the paper's schedule builds it) keeps, from the
        # facet table slicing shares (corners already sorted by z)
        from slicer.area_probe import area_probe

        z = facet_table(mesh).z
        projected = 0.5 * np.abs(area_probe(mesh).cross)
        lo, mid, hi = z[:, 0], z[:, 1], z[:, 2]
        w1, w2 = mid - lo, hi - mid
        sloped = (hi - lo > FLAT_TOL) & (projected > 0)
        short = sloped & ((hi - lo < SHORT) | ((w1 > 0) & (w1 < NARROW))
                          | ((w2 > 0) & (w2 < NARROW)))
        self.total = float(projected[sloped].sum())
        self._short_z, self._short_w = z[short], projected[short]
        self._origin = 0.5 * float(mid[sloped].min() + mid[sloped].max()) if sloped.any() else 0.0
        self._tall_sums(mesh, sloped & ~short, projected, w1, w2)

    def _tall_sums(self, mesh, tall: np.ndarray, projected: np.ndarray, w1: np.ndarray,
                   w2: np.ndarray) -> None:
        """Prefix sums, over the mesh's distinct vertex heights (slicer.area_probe keeps them
        and each corner's rank), of the tall facets' three events: at z0 the lower piece
        k1 (u - z0)^2 starts, at z1 it gives way to w + k2 (z2 - u)^2, which leaves w above
        z2; each adds coefficients of c0 + c1 u + c2 u^2 (u = z - origin) to the heights
        above it."""
        from slicer.area_probe import area_probe

        probe = area_probe(mesh)
        self._heights = probe.heights
        # every facet, the others with weight 0: cheaper than gathering the tall ones
        ranks = probe.corner_ranks
        z = facet_table(mesh).z
        w, a, b = np.where(tall, projected, 0.0), w1, w2
        z0, z2 = z[:, 0] - self._origin, z[:, 2] - self._origin
        with np.errstate(divide="ignore", invalid="ignore"):
            k1 = np.where(tall & (a > 0), w / ((a + b) * a), 0.0)
            k2 = np.where(tall & (b > 0), -w / ((a + b) * b), 0.0)
        lower = (k1 * z0 * z0, -2 * k1 * z0, k1)
        upper = (k2 * z2 * z2, -2 * k2 * z2, k2)
        slots = len(self._heights)
        sums = np.zeros((3, slots + 1))
        for c in range(3):
            rise = upper[c] - lower[c] + (w if c == 0 else 0.0)
            sums[c, 1:] = (np.bincount(ranks[0], weights=lower[c], minlength=slots)
                           + np.bincount(ranks[1], weights=rise, minlength=slots)
                           - np.bincount(ranks[2], weights=upper[c], minlength=slots))
        # slot g: every event at a height of rank < g, i.e. below a query between heights
        # g-1 and g (at a vertex height itself the pieces meet, so either side is exact)
        self._sums = np.cumsum(sums, axis=1)

    def at(self, zs) -> np.ndarray:
        """G at each height of `zs` (any order)."""
        zs = np.asarray(zs, dtype=float)
        ordered = bool(np.all(zs[1:] >= zs[:-1]))  # the candidates come sorted
        order = None if ordered else np.argsort(zs)
        q = zs if ordered else zs[order]
        u = q - self._origin
        c0, c1, c2 = self._sums[:, np.searchsorted(self._heights, q, side="left")]
        out = c0 + u * (c1 + u * c2) + self._short_part(q)
        if ordered:
            return out
        result = np.empty_like(out)
        result[order] = out
        return result

    def _short_part(self, q: np.ndarray) -> np.ndarray:
        """The short facets' share of G at the sorted heights q."""
        z, w = self._short_z, self._short_w
        n = len(q) + 1
        below = np.searchsorted(q, z[:, 2], side="left")  # queries at or above the top: all
        out = np.cumsum(np.bincount(below, weights=w, minlength=n))[:-1]
        # queries strictly inside a facet's span get its fraction
        first = np.searchsorted(q, z[:, 0], side="right")
        counts = np.maximum(below - first, 0)
        facets = np.flatnonzero(counts)
        total = np.cumsum(counts[facets])
        lo = 0
        while lo < len(facets):
            base = total[lo - 1] if lo else 0
            hi = max(int(np.searchsorted(total, base + _MAX_PAIRS, side="right")), lo + 1)
            f = facets[lo:hi]
            c = counts[f]
            facet = np.repeat(f, c)
            query = np.repeat(first[f], c) + np.arange(len(facet)) - np.repeat(np.cumsum(c) - c, c)
            out += np.bincount(query, weights=w[facet] * _fraction_below(z[facet], q[query]),
                               minlength=len(q))
            lo = hi
        return out


slope_area = per_mesh(SlopeArea)


def _fraction_below(zs: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Fraction of each triangle's area below z, for z inside its span (zs sorted corners)."""
    z0, z1, z2 = zs[:, 0], zs[:, 1], zs[:, 2]
    span = z2 - z0
    with np.errstate(divide="ignore", invalid="ignore"):
        lower = (z - z0) ** 2 / (span * (z1 - z0))
        upper = 1.0 - (z2 - z) ** 2 / (span * (z2 - z1))
    return np.clip(np.where(z <= z1, lower, upper), 0.0, 1.0)


def layer_costs(g: np.ndarray, z: np.ndarray, i: np.ndarray, j: np.ndarray,
                merged: list[tuple[float, float]] = ()) -> np.ndarray:
    """Staircase volume (mm³) of the layers [z[i], z[j]], given g = G(z)."""
    a, b = z[i], z[j]
    cost = 0.25 * (b - a) * (g[j] - g[i])
    for height, area in merged:
        inside = (a < height) & (height < b)
        cost += np.where(inside, area * np.minimum(height - a, b - height), 0.0)
    return np.maximum(cost, 0.0)
