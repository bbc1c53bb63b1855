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

from slicer.mesh import Mesh

# pairs (facet, plane) handled at once; bounds memory when thousands of planes are asked for
CHUNK_PAIRS = 1 << 20


@dataclass(frozen=True)
class Segments:
    """Crossing segments of a run of planes, ordered by plane.

    plane[i] indexes the sorted heights given; start/end are the (x, y) crossing points on the
    edges start_edge/end_edge, and material lies to the left going from start to end.
    """
    plane: np.ndarray  # (S,) int64
    start_edge: np.ndarray  # (S,) int64 mesh edge ids
    end_edge: np.ndarray  # (S,) int64
    start: np.ndarray  # (S, 2)
    end: np.ndarray  # (S, 2)


class _Spans:
    """Per-facet z range and the run of sorted planes inside it (z_min, z_max]."""

    def __init__(self, mesh: Mesh, zs: np.ndarray):
        z = mesh.vertices[:, 2][mesh.faces]
        self.lo = np.searchsorted(zs, z.min(axis=1), side="right")
        self.hi = np.searchsorted(zs, z.max(axis=1), side="right")
        self.zs = zs

    def plane_counts(self) -> np.ndarray:
        """Segments cut on each plane (facets with z_min < z <= z_max)."""
        n = len(self.zs)
        delta = np.bincount(self.lo, minlength=n + 1) - np.bincount(self.hi, minlength=n + 1)
        return np.cumsum(delta)[:n]

    def chunks(self) -> list[tuple[int, int]]:
        """Runs of planes [p0, p1) each holding about CHUNK_PAIRS segments at most."""
        counts = self.plane_counts()
        total = np.cumsum(counts)
        bounds = [0]
        while bounds[-1] < len(self.zs):
            done = total[bounds[-1] - 1] if bounds[-1] else 0
            nxt = int(np.searchsorted(total, done + CHUNK_PAIRS, side="right"))
            bounds.append(min(max(nxt, bounds[-1] + 1), len(self.zs)))
        return list(zip(bounds[:-1], bounds[1:]))


def sorted_heights(zs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The heights sorted, and the order that sorts them (to put results back in place)."""
    zs = np.asarray(zs, dtype=np.float64).ravel()
    order = np.argsort(zs, kind="stable")
    return zs[order], order


def segments(mesh: Mesh, spans: _Spans, p0: int, p1: int) -> Segments:
    """All crossing segments on planes p0..p1-1, vectorised over (facet, plane) pairs."""
    lo = np.maximum(spans.lo, p0)
    count = np.maximum(np.minimum(spans.hi, p1) - lo, 0)
    facet = np.repeat(np.arange(len(count)), count)
    first = np.cumsum(count) - count
    plane = lo[facet] + (np.arange(len(facet)) - first[facet])
    order = np.argsort(plane, kind="stable")
    facet, plane = facet[order], plane[order]

    corners = mesh.faces[facet]  # (S, 3) vertex ids in winding order
    zp = spans.zs[plane]
    below = mesh.vertices[corners, 2] < zp[:, None]
    below_next = np.roll(below, -1, axis=1)
    # edge k runs from corner k to corner k+1; the segment enters the solid's section where the
    # winding goes down through the plane and leaves where it comes back up
    k_start = np.argmax(~below & below_next, axis=1)
    k_end = np.argmax(below & ~below_next, axis=1)
    rows = np.arange(len(facet))
    edges = mesh.face_edges[facet]
    start = _crossing(mesh.vertices, corners, rows, k_start, zp, start_down=True)
    end = _crossing(mesh.vertices, corners, rows, k_end, zp, start_down=False)
    return Segments(plane, edges[rows, k_start], edges[rows, k_end], start, end)


def _crossing(vertices: np.ndarray, corners: np.ndarray, rows: np.ndarray, k: np.ndarray,
              zp: np.ndarray, start_down: bool) -> np.ndarray:
    """The (x, y) where edge k of each facet meets its plane.

    Computed from the edge's lower end to its upper end whichever facet asks, so the two facets
    sharing an edge get bit-identical points, and a vertex on the plane is hit exactly.
    """
    a = corners[rows, k]
    b = corners[rows, (k + 1) % 3]
    low, high = (b, a) if start_down else (a, b)
    pl, ph = vertices[low], vertices[high]
    t = ((zp - pl[:, 2]) / (ph[:, 2] - pl[:, 2]))[:, None]
    return pl[:, :2] * (1.0 - t) + ph[:, :2] * t


def section_areas(mesh: Mesh, zs: np.ndarray) -> np.ndarray:
    """The paper's S_i at every height: the shoelace sum of the oriented crossing segments.

    No loops or polygons are built, so thousands of heights cost little more than the
    segments themselves. Equals the area of slice_sections' polygons for a closed mesh whose
    shells do not overlap each other.
    """
    zs_sorted, order = sorted_heights(zs)
    spans = _Spans(mesh, zs_sorted)
    # translation does not change a closed loop's area; centring keeps the products small
    centre = 0.5 * (mesh.bounds[0, :2] + mesh.bounds[1, :2])
    areas = np.zeros(len(zs_sorted))
    for p0, p1 in spans.chunks():
        seg = segments(mesh, spans, p0, p1)
        a = seg.start - centre
        b = seg.end - centre
        cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        areas += 0.5 * np.bincount(seg.plane, weights=cross, minlength=len(zs_sorted))
    out = np.empty_like(areas)
    out[order] = areas
    return out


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
