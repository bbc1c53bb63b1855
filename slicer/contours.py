"""The sections of the part: one shapely MultiPolygon per slicing height (paper 4.2-4.3).

Built once per schedule and reused by perimeters, infill, skins, the adaptive schedule's area
deviation and the accuracy report. Intersection (slicer.intersect) is vectorised over all
planes; this module chains its segments into loops and the loops into polygons.

A segment ends on the mesh edge where the next one starts, so "next" is found by matching
(plane, edge) keys — integers, never float coordinates. Matching the sorted end keys against
the sorted start keys gives a permutation of the segments whose cycles are the loops (an edge
shared by four facets simply pairs its two arrivals with its two departures). The cycles are
found and ordered by pointer jumping: O(S log L) numpy work, no Python loop per segment.

A loop's orientation says what it is: counter-clockwise loops bound material, clockwise loops
are holes. A hole belongs to the smallest counter-clockwise loop around it on its plane, so an
island inside a hole is simply another outer loop, and tubes inside tubes nest to any depth.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon

from slicer import forks, workers
from slicer.area_probe import area_probe
from slicer.errors import SliceError
from slicer.intersect import (PlaneSpans, Segments, horizontal_face_heights,
                              segments, sorted_heights)
from slicer.mesh import Mesh

__all__ = ["slice_sections", "section_areas", "horizontal_face_heights", "section_loops"]


# below this many facet crossings (~1 us of work each) the sections are not worth a fork
FORK_MIN_CROSSINGS = 100_000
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


def section_areas(mesh: Mesh, zs: np.ndarray) -> np.ndarray:
    """The paper's S_i at every height: the shoelace sum of the oriented crossing segments.

    Each facet's share of the sum is piecewise quadratic in z; slicer.area_probe tabulates the
    sums once per mesh, so a height costs a lookup, not a pass over the facets. Equals the area
    of slice_sections' polygons for a closed mesh whose shells do not overlap each other.
    """
    return area_probe(mesh).areas(zs)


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


def slice_sections(mesh: Mesh, zs: np.ndarray) -> list[MultiPolygon]:
    """One valid MultiPolygon per height in `zs` (empty where the plane misses the part),
    holes as interiors, islands inside holes as polygons of their own."""
    zs_sorted, order = sorted_heights(zs)
    spans = PlaneSpans(mesh, zs_sorted)
    n_edges = int(mesh.face_edges.max()) + 1
    by_height = np.empty(len(zs_sorted), dtype=object)

    def run(p0: int, p1: int) -> None:
        # each run of planes is sliced alone and written to its own slots: the sections do
        # not depend on how the planes are cut into runs (tests compare --jobs 1 and 2)
        by_height[p0:p1] = polygons_by_plane(chain(segments(mesh, spans, p0, p1), n_edges),
                                             p0, p1)

    jobs = workers.current_jobs()
    # a few runs per worker, taken in turn: the planes through a part's widest layers cost most
    runs = spans.chunks(jobs * workers.CHUNKS_PER_WORKER if jobs > 1 else 1)
    if jobs > 1 and len(runs) > 1 and forks.can_fork() and \
            spans.plane_counts().sum() >= FORK_MIN_CROSSINGS:
        # the chaining is many numpy calls with the GIL held between them: processes
        groups = np.array_split(np.arange(len(runs)), min(len(runs), forks.MAX_TASKS))

        def task(k: int) -> list:
            return [(runs[i], polygons_by_plane(chain(segments(mesh, spans, *runs[i]), n_edges),
                                                *runs[i])) for i in groups[k]]

        for done in forks.run_tasks(task, len(groups)):
            for (p0, p1), polygons in done:
                by_height[p0:p1] = polygons
    else:
        workers.each(run, runs)
    out = np.empty_like(by_height)
    out[order] = by_height
    return list(out)


def section_loops(mesh: Mesh, zs: np.ndarray) -> Loops:
    """The raw closed loops on each plane of the sorted `zs` (for tests and previews)."""
    zs_sorted, _ = sorted_heights(zs)
    spans = PlaneSpans(mesh, zs_sorted)
    return chain(segments(mesh, spans, 0, len(zs_sorted)), int(mesh.face_edges.max()) + 1)


def polygons_by_plane(loops: Loops, p0: int, p1: int) -> np.ndarray:
    """(p1 - p0,) object array of MultiPolygons from the loops of planes p0..p1-1."""
    out = np.array([MultiPolygon() for _ in range(p1 - p0)], dtype=object)
    if loops.count == 0:
        return out
    rings = shapely.linearrings(loops.points, indices=loops.point_loop())
    parent = _hole_parents(loops, rings)
    kept = parent >= 0
    # rings in polygon order: each outer loop, then its holes
    is_hole = np.arange(loops.count) != parent
    order = np.flatnonzero(kept)[np.lexsort((is_hole[kept], parent[kept]))]
    poly_of_ring = np.cumsum(~is_hole[order]) - 1
    polys = shapely.polygons(rings[order], indices=poly_of_ring)
    poly_plane = loops.plane[order][~is_hole[order]] - p0
    shapely.multipolygons(polys, indices=poly_plane, out=out)
    bad = np.flatnonzero(~shapely.is_valid(out))
    for i in bad:
        out[i] = _repaired(out[i])
    return out


def _hole_parents(loops: Loops, rings: np.ndarray) -> np.ndarray:
    """For each loop, the outer loop whose polygon it is part of: itself for an outer loop,
    the smallest enclosing outer loop on its plane for a hole, -1 for a hole in nothing."""
    parent = np.arange(loops.count)
    holes = np.flatnonzero(loops.area < 0)
    if holes.size == 0:
        return parent
    parent[holes] = -1
    shapes = shapely.polygons(rings)
    outers = np.flatnonzero(loops.area > 0)
    bounds = np.r_[0, np.cumsum(np.bincount(loops.plane - loops.plane.min()))]
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        plane_holes = holes[(holes >= lo) & (holes < hi)]
        if plane_holes.size == 0:
            continue
        plane_outers = outers[(outers >= lo) & (outers < hi)]
        if plane_outers.size == 0:
            continue
        tree = shapely.STRtree(shapes[plane_outers])
        hole_i, outer_j = tree.query(shapes[plane_holes], predicate="within")
        if hole_i.size == 0:
            continue
        candidates = plane_outers[outer_j]
        # smallest enclosing outer first, then the first one per hole
        pick = np.lexsort((loops.area[candidates], hole_i))
        hole_i, candidates = hole_i[pick], candidates[pick]
        first = np.r_[True, hole_i[1:] != hole_i[:-1]]
        parent[plane_holes[hole_i[first]]] = candidates[first]
    return parent


def _repaired(section: MultiPolygon) -> MultiPolygon:
    """A valid MultiPolygon covering what an invalid one meant: loops that touch themselves
    (a plane through a pinch vertex) or shells that overlap (a part made of several bodies)."""
    parts = [shapely.make_valid(p, method="structure", keep_collapsed=False)
             for p in shapely.get_parts(section)]
    merged = shapely.union_all(parts)
    polys = [g for g in shapely.get_parts(merged) if isinstance(g, Polygon) and not g.is_empty]
    return MultiPolygon(polys)
