"""The sections of the part: one shapely MultiPolygon per slicing height (paper 4.2-4.3).

Built once per schedule and reused by perimeters, infill, skins, the adaptive schedule's area
deviation and the accuracy report. Intersection (slicer.intersect) and chaining
(slicer.loops) are vectorised over all planes; this module turns loops into polygons.

A loop's orientation says what it is: counter-clockwise loops bound material, clockwise loops
are holes. A hole belongs to the smallest counter-clockwise loop around it on its plane, so an
island inside a hole is simply another outer loop, and tubes inside tubes nest to any depth.
"""
from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon

from slicer.intersect import _Spans, horizontal_face_heights, section_areas, segments, sorted_heights
from slicer.loops import Loops, chain
from slicer.mesh import Mesh

__all__ = ["slice_sections", "section_areas", "horizontal_face_heights", "section_loops"]


def slice_sections(mesh: Mesh, zs: np.ndarray) -> list[MultiPolygon]:
    """One valid MultiPolygon per height in `zs` (empty where the plane misses the part),
    holes as interiors, islands inside holes as polygons of their own."""
    zs_sorted, order = sorted_heights(zs)
    spans = _Spans(mesh, zs_sorted)
    n_edges = int(mesh.face_edges.max()) + 1
    by_height = np.empty(len(zs_sorted), dtype=object)
    for p0, p1 in spans.chunks():
        loops = chain(segments(mesh, spans, p0, p1), n_edges)
        by_height[p0:p1] = polygons_by_plane(loops, p0, p1)
    out = np.empty_like(by_height)
    out[order] = by_height
    return list(out)


def section_loops(mesh: Mesh, zs: np.ndarray) -> Loops:
    """The raw closed loops on each plane of the sorted `zs` (for tests and previews)."""
    zs_sorted, _ = sorted_heights(zs)
    spans = _Spans(mesh, zs_sorted)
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
