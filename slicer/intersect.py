"""Paper 4.2: the crossing segments of every facet with every slicing plane, in one pass.

Table 2's ten positional cases are handled by one rule, the symbolic perturbation "a vertex
exactly on the plane counts as above it". Every facet is then either crossed (one vertex on one
side, two on the other: two crossing points, each strictly inside an edge in the symbolic
sense) or not touched at all, and a facet lying in the plane (case 10) gives nothing while its
neighbours close the contour. Geometrically the section at z is the limit of the sections just
below z: the top face of a cube belongs to the cube, its bottom face does not.

Each segment is oriented by the winding (outward normal on its right), so outer loops come out
counter-clockwise and holes clockwise, and it names its two end points by mesh edge id.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slicer.mesh import Mesh, per_mesh

# pairs (facet, plane) handled at once; bounds memory when thousands of planes are asked for
CHUNK_PAIRS = 1 << 20
# planes per chunk, so a plane index fits in int16 and sorts by radix
CHUNK_PLANES = (1 << 15) - 1


@dataclass(frozen=True)
class Segments:
    """Crossing segments of a run of planes, ordered by plane.

    plane[i] indexes the sorted heights given; a segment runs from the crossing on mesh edge
    start_edge to the crossing on end_edge with material on its left. Only the start point is
    kept: the end point is the next segment's start.
    """
    plane: np.ndarray  # (S,) int64
    start_edge: np.ndarray  # (S,) int64 mesh edge ids
    end_edge: np.ndarray  # (S,) int64
    start: np.ndarray  # (S, 2) (x, y) of the crossing on start_edge


class FacetTable:
    """Each facet's corners sorted by z (lo, mid, hi), what the crossings need of them.

    A plane at z with lo < z <= hi crosses the long edge lo-hi and one short edge: lo-mid when
    mid is above (z <= z_mid, the lower half) and mid-hi when mid is below (the upper half).
    Built once per mesh and kept while the mesh lives; slicer.area_probe builds on it.
    """

    def __init__(self, mesh: Mesh):
        z = mesh.vertices[:, 2][mesh.faces]
        rank = np.argsort(z, axis=1, kind="stable")  # corner positions of lo, mid, hi
        self.corners = corners = np.take_along_axis(mesh.faces, rank, axis=1)  # vertex ids
        self.z = np.take_along_axis(z, rank, axis=1)  # (F, 3) z of lo, mid, hi
        # centred: shoelace products stay small, and translation leaves closed loops' areas
        self.centre = 0.5 * (mesh.bounds[0, :2] + mesh.bounds[1, :2])
        self.xy = mesh.vertices[corners][:, :, :2] - self.centre  # (F, 3, 2)
        # winding lo -> mid -> hi (an even permutation) runs the segment from the long edge
        # to the short one; the odd permutation runs it back
        self.long_first = (rank[:, 1] - rank[:, 0]) % 3 == 1
        edge_of = mesh.face_edges
        rows = np.arange(len(z))[:, None]
        pos = np.stack([rank[:, [0, 2]], rank[:, [0, 1]], rank[:, [1, 2]]], axis=1)  # (F,3,2)
        # edge k joins corners k and k+1: the pair {a, b} is edge a if b == a+1 (mod 3), else b
        a, b = pos[..., 0], pos[..., 1]
        self.edges = edge_of[rows, np.where((a + 1) % 3 == b, a, b)]  # long, lower, upper


facet_table = per_mesh(FacetTable)


class PlaneSpans:
    """Per-facet run of sorted planes inside its z range (z_lo, z_hi]."""

    def __init__(self, mesh: Mesh, zs: np.ndarray):
        self.table = facet_table(mesh)
        self.lo = np.searchsorted(zs, self.table.z[:, 0], side="right")
        self.hi = np.searchsorted(zs, self.table.z[:, 2], side="right")
        self.zs = zs

    def plane_counts(self) -> np.ndarray:
        """Segments cut on each plane (facets with z_lo < z <= z_hi)."""
        n = len(self.zs)
        delta = np.bincount(self.lo, minlength=n + 1) - np.bincount(self.hi, minlength=n + 1)
        return np.cumsum(delta)[:n]

    def chunks(self, parts: int = 1) -> list[tuple[int, int]]:
        """Runs of planes [p0, p1) each holding about CHUNK_PAIRS segments at most, and at
        least `parts` runs when there are that many planes (one per worker)."""
        total = np.cumsum(self.plane_counts())
        most = min(CHUNK_PAIRS, -(-int(total[-1]) // max(parts, 1))) if len(total) else 1
        bounds = [0]
        while bounds[-1] < len(self.zs):
            done = total[bounds[-1] - 1] if bounds[-1] else 0
            nxt = int(np.searchsorted(total, done + most, side="right"))
            bounds.append(min(max(nxt, bounds[-1] + 1), bounds[-1] + CHUNK_PLANES,
                              len(self.zs)))
        return list(zip(bounds[:-1], bounds[1:]))

    def pairs(self, p0: int, p1: int, by_plane: bool) -> tuple[np.ndarray, np.ndarray]:
        """(facet, plane) of every crossing on planes p0..p1-1, optionally plane-major."""
        lo = np.maximum(self.lo, p0)
        count = np.maximum(np.minimum(self.hi, p1) - lo, 0)
        facet = np.repeat(np.arange(len(count)), count)
        first = np.cumsum(count) - count
        local = (lo - p0)[facet] + (np.arange(len(facet)) - first[facet])
        if by_plane:
            order = np.argsort(local.astype(np.int16), kind="stable")  # a radix sort
            facet, local = facet[order], local[order]
        return facet, local + p0


def sorted_heights(zs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The heights sorted, and the order that sorts them (to put results back in place)."""
    zs = np.asarray(zs, dtype=np.float64).ravel()
    order = np.argsort(zs, kind="stable")
    return zs[order], order


def segments(mesh: Mesh, spans: PlaneSpans, p0: int, p1: int) -> Segments:
    """All crossing segments on planes p0..p1-1, vectorised over (facet, plane) pairs."""
    table = spans.table
    facet, plane = spans.pairs(p0, p1, by_plane=True)
    zp = spans.zs[plane]
    z = table.z[facet]
    xy = table.xy[facet]
    upper = z[:, 1] < zp  # mid is below: the short edge is mid-hi
    p_long = _crossing(xy[:, 0], xy[:, 2], z[:, 0], z[:, 2], zp)
    up = upper[:, None]
    p_short = _crossing(np.where(up, xy[:, 1], xy[:, 0]), np.where(up, xy[:, 2], xy[:, 1]),
                        np.where(upper, z[:, 1], z[:, 0]), np.where(upper, z[:, 2], z[:, 1]), zp)
    edges = table.edges[facet]
    e_short = np.where(upper, edges[:, 2], edges[:, 1])
    long_first = table.long_first[facet]
    start = np.where(long_first[:, None], p_long, p_short) + table.centre
    return Segments(plane, np.where(long_first, edges[:, 0], e_short),
                    np.where(long_first, e_short, edges[:, 0]), start)


def _crossing(below: np.ndarray, above: np.ndarray, z_below: np.ndarray, z_above: np.ndarray,
              zp: np.ndarray) -> np.ndarray:
    """Where the edge from its lower to its upper end meets the plane.

    Every facet sharing the edge computes it the same way round, so the points are
    bit-identical, and a vertex on the plane (t = 1) is hit exactly.
    """
    t = ((zp - z_below) / (z_above - z_below))[:, None]
    return below * (1.0 - t) + above * t


def horizontal_face_heights(mesh: Mesh, tol: float = 1e-6) -> np.ndarray:
    """Sorted heights of facets lying in a horizontal plane (Table 2, case 10), one per plane;
    heights closer than `tol` count as one."""
    z = mesh.vertices[:, 2][mesh.faces]
    flat = np.ptp(z, axis=1) <= tol
    heights = np.sort(z[flat].mean(axis=1))
    if heights.size == 0:
        return heights
    new_group = np.r_[True, np.diff(heights) > tol]
    group = np.cumsum(new_group) - 1
    return np.bincount(group, weights=heights) / np.bincount(group)
