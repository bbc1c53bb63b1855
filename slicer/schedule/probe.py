"""What the schedule asks of the part: section areas at many heights, and facet slopes.

One `Probe` per evaluation domain: the whole part, or the part inside a tolerance region's XY
box. Whole-part areas come from slicer.contours.section_areas (vectorised over z); a box needs
the section polygons, intersected with the box, so it costs one shapely operation per height and
is only asked for the heights inside its region.

`SlopeProfile` finds the steepest facet that each of many layers crosses, all at once. Both the
paper's cusp check and the cusp strategy need, per layer (lo, hi), the largest |n_z| of the
facets whose z extent overlaps the open interval (the classic cusp height is then thickness x
|n_z|). Facets lying flat are excluded: they sit on layer boundaries (features).

The z axis is cut at every facet's zmin and zmax into elementary intervals; within one, the set
of crossing facets is constant. Each facet's |n_z| is painted onto the intervals it spans with
the sparse-table trick (two overlapping power-of-two blocks per facet, pushed down level by
level), then a sparse table answers any range maximum in O(1): building is O(F log F) numpy,
a query batch is a few vectorised gathers. A PrusaSlicer-style walk over sorted facets per layer
would be a Python loop over 225k facets for 3DBenchy.
"""
from __future__ import annotations

from bisect import bisect_left, bisect_right
from collections.abc import Callable

import numpy as np

from slicer.area_probe import distinct
from slicer.distinct import sorted_distinct
from slicer.intersect import facet_table
from slicer.mesh import per_mesh
from slicer.schedule.features import FLAT_TOL, facet_z_range

Box = tuple[float, float, float, float]
AreaFn = Callable[[object, np.ndarray], np.ndarray]


class SlopeProfile:
    """max |n_z| of the non-flat facets crossing (lo, hi), optionally only those meeting a box."""

    def __init__(self, triangles: np.ndarray, normals: np.ndarray,
                 xy_box: tuple[float, float, float, float] | None = None,
                 z_range: tuple[np.ndarray, np.ndarray] | None = None):
        tri = np.asarray(triangles, dtype=float)
        nz = np.abs(np.asarray(normals, dtype=float)[:, 2])
        zmin, zmax = z_range if z_range is not None else facet_z_range(tri)
        keep = (zmax - zmin) > FLAT_TOL
        if xy_box is not None:
            keep &= _meets_box(tri[:, :, 0], tri[:, :, 1], xy_box)
        zmin, zmax, nz = zmin[keep], zmax[keep], nz[keep]
        edges, where = distinct(np.concatenate([zmin, zmax]))
        self._build(edges, where[: len(zmin)], where[len(zmin):], nz)

    @classmethod
    def of_mesh(cls, mesh, xy_box: Box | None = None) -> "SlopeProfile":
        """The profile of a mesh from its per-mesh tables: |n_z| as mesh.normals has it (the
        same floats) without the (F, 3, 3) triangles, and as elementary intervals the gaps
        between the mesh's distinct vertex heights (slicer.area_probe sorts them once; a finer
        cut than the facets' ends alone, which changes no range maximum)."""
        from slicer.area_probe import vertex_heights

        table = facet_table(mesh)
        ranked = vertex_heights(mesh)
        keep = (table.z[:, 2] - table.z[:, 0]) > FLAT_TOL
        if xy_box is not None:
            corners = mesh.vertices[mesh.faces]
            keep &= _meets_box(corners[:, :, 0], corners[:, :, 1], xy_box)
        self = cls.__new__(cls)
        self._build(ranked.heights, ranked.corner_ranks[0][keep], ranked.corner_ranks[2][keep],
                    facet_slopes(mesh)[keep])
        return self

    def _build(self, edges: np.ndarray, i0: np.ndarray, i1: np.ndarray, nz: np.ndarray
               ) -> None:
        """Facet f spans elementary intervals i0[f] .. i1[f] - 1 (it ends at edges[i1])."""
        self.edges = edges
        self._table: list[np.ndarray] = [self._paint(i0, i1, nz, max(len(edges) - 1, 0))]
        self._edge_list: list[float] | None = None  # for one_max_slope's bisect

    def _paint(self, i0, i1, w, n) -> np.ndarray:
        """Per elementary interval, the largest weight of the facets spanning it."""
        if n == 0 or not len(w):
            return np.zeros(n)
        span = i1 - i0
        k = np.floor(np.log2(span)).astype(np.intp)
        # every level in one (levels, n) table: two maximum.at calls for all of them
        levels = np.zeros((int(k.max()) + 1, n))
        flat = levels.reshape(-1)
        at = k * n
        np.maximum.at(flat, at + i0, w)
        at += i1
        at -= np.left_shift(1, k)
        np.maximum.at(flat, at, w)
        for level in range(len(levels) - 1, 0, -1):
            width, half = 1 << level, 1 << (level - 1)
            block = levels[level][: n - width + 1]
            below = levels[level - 1]
            np.maximum(below[: n - width + 1], block, out=below[: n - width + 1])
            np.maximum(below[half: half + len(block)], block, out=below[half: half + len(block)])
        return levels[0].copy()

    def _grow(self, level: int) -> None:
        while len(self._table) <= level:
            prev, half = self._table[-1], 1 << (len(self._table) - 1)
            self._table.append(np.maximum(prev[:-half], prev[half:]) if len(prev) > half
                               else np.zeros(0))

    def one_max_slope(self, lo: float, hi: float) -> float:
        """max_slope for one interval, in plain Python (the cusp walk asks one layer at a
        time: numpy's per-call overhead was ~60 us of its ~70 us a layer); the same lookups,
        so the same float."""
        n = len(self._table[0])
        if n == 0 or not hi > lo:
            return 0.0
        edges = self._edge_list
        if edges is None:
            edges = self._edge_list = self.edges.tolist()
        j_lo = min(max(bisect_right(edges, lo) - 1, 0), n - 1)
        j_hi = min(bisect_left(edges, hi) - 1, n - 1)
        if j_hi < j_lo or not edges[j_lo + 1] > lo:
            return 0.0
        level = (j_hi - j_lo + 1).bit_length() - 1  # floor(log2(length))
        self._grow(level)
        row = self._table[level]
        return float(max(row[j_lo], row[j_hi - (1 << level) + 1]))

    def max_slope(self, lo, hi) -> np.ndarray:
        """Largest |n_z| over facets whose z extent overlaps (lo, hi); 0 where none does."""
        lo = np.atleast_1d(np.asarray(lo, dtype=float))
        hi = np.atleast_1d(np.asarray(hi, dtype=float))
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
        for level in sorted_distinct(k):
            sel = k == level
            row = self._table[level]
            res[sel] = np.maximum(row[a[sel]], row[b[sel] - (1 << level) + 1])
        out[ok] = res
        return out


def _meets_box(x: np.ndarray, y: np.ndarray, box: Box) -> np.ndarray:
    """Facets (rows of corner x and y) whose XY extent meets the box."""
    x0, y0, x1, y1 = box
    return ((x.min(axis=1) <= x1) & (x.max(axis=1) >= x0)
            & (y.min(axis=1) <= y1) & (y.max(axis=1) >= y0))


def _facet_slopes(mesh) -> np.ndarray:
    """|n_z| of each facet's unit normal, the very floats of abs(mesh.normals[:, 2]) (the same
    products, differences and left-to-right sum of squares) from corner coordinate columns:
    no (F, 3, 3) triangles nor (F, 3) normals are built (3DBenchy: ~38 ms of page faults and
    temporaries)."""
    # one gather per coordinate (a (3, V)[:, faces] gather is ~3x slower)
    x, y, z = (np.ascontiguousarray(column)[mesh.faces]
               for column in np.asarray(mesh.vertices, dtype=float).T)  # each (F, 3)
    ax, ay, az = x[:, 1] - x[:, 0], y[:, 1] - y[:, 0], z[:, 1] - z[:, 0]
    bx, by, bz = x[:, 2] - x[:, 0], y[:, 2] - y[:, 0], z[:, 2] - z[:, 0]
    nx = ay * bz - az * by
    ny = az * bx - ax * bz
    nz = ax * by - ay * bx
    nx *= nx
    ny *= ny
    nx += ny
    np.abs(nz, out=nz)
    ny = nz * nz
    nx += ny
    length = np.sqrt(nx, out=nx)
    return np.divide(nz, length, out=np.zeros_like(nz), where=length > 0)


facet_slopes = per_mesh(_facet_slopes)


def _default_section_areas() -> AreaFn:
    from slicer.contours import section_areas

    return section_areas


def _box_areas(mesh, zs: np.ndarray, box: Box) -> np.ndarray:
    import shapely
    from shapely.geometry import box as make_box

    from slicer.contours import slice_sections

    clip = make_box(*box)
    sections = slice_sections(mesh, zs)
    return np.array([shapely.intersection(_geometry(s), clip).area for s in sections], dtype=float)


def _geometry(section):
    """A shapely geometry from whatever slice_sections gives per height."""
    if hasattr(section, "geom_type"):
        return section
    for name in ("geometry", "polygons", "shape"):
        value = getattr(section, name, None)
        if value is not None and hasattr(value, "geom_type"):
            return value
    raise TypeError(f"slice_sections returned {type(section).__name__}, not a shapely geometry")


class Probe:
    """Section areas and steepest facets of the part, whole or inside an XY box."""

    def __init__(self, mesh, box: Box | None = None, section_areas: AreaFn | None = None,
                 z_range: tuple[np.ndarray, np.ndarray] | None = None):
        self.mesh = mesh
        self.box = box
        self._section_areas = section_areas
        self._z_range = z_range
        self._slopes: SlopeProfile | None = None
        self._known: dict[float, float] = {}

    @property
    def slopes(self) -> SlopeProfile:
        """Built on first use: the paper's default cusp range never asks for it."""
        if self._slopes is None:
            self._slopes = SlopeProfile.of_mesh(self.mesh, self.box)
        return self._slopes

    def areas(self, zs) -> np.ndarray:
        """Section areas at `zs`. A box or a given area function: heights asked before are
        not cut again (a halved layer's outer sections are its parent's, bit for bit)."""
        zs = np.asarray(zs, dtype=float)
        if self.box is None and self._section_areas is None:
            # slicer.area_probe answers each height alone (the same float however it is
            # asked): asking again costs less than the bookkeeping of what was asked
            from slicer.area_probe import area_probe

            return area_probe(self.mesh).areas(zs)
        known = self._known
        # sorted distinct new heights, as np.unique gives them (without its overhead)
        new = np.array(sorted({z for z in zs.tolist() if z not in known}), dtype=float)
        if len(new):
            if self.box is not None:
                values = _box_areas(self.mesh, new, self.box)
            else:
                fn = self._section_areas or _default_section_areas()
                values = np.asarray(fn(self.mesh, new), dtype=float)
            known.update(zip(new.tolist(), values.tolist()))
        return np.array([known[z] for z in zs.tolist()], dtype=float)

    def max_slope(self, lo, hi) -> np.ndarray:
        return self.slopes.max_slope(lo, hi)

    def one_max_slope(self, lo: float, hi: float) -> float:
        return self.slopes.one_max_slope(lo, hi)


class Probes:
    """One Probe per box, built on first use."""

    def __init__(self, mesh, section_areas: AreaFn | None = None):
        self.mesh = mesh
        self._section_areas = section_areas
        self._by_box: dict[Box | None, Probe] = {}
        self._z_range = None

    @property
    def z_range(self) -> tuple[np.ndarray, np.ndarray]:
        """Each facet's lowest and highest z, computed once for every user."""
        if self._z_range is None:
            # the facet table has each facet's corners sorted by z (the same floats min and max
            # would pick), and every slicing builds it: the sections, the paper's area probe
            z = facet_table(self.mesh).z
            self._z_range = z[:, 0], z[:, 2]
        return self._z_range

    def __getitem__(self, box: Box | None) -> Probe:
        if box not in self._by_box:
            self._by_box[box] = Probe(self.mesh, box, self._section_areas, self.z_range)
        return self._by_box[box]
