"""Perimeters: the wall loops of every layer and the inner region they leave for infill and skins.

Walls are inward offsets of each island of a section: the first loop's centre line lies half a
line width inside the outline, each next one a line width further in. Offsetting a polygon with
holes grows its holes by the same amount, so holes get their walls from the same call. The inner
region is what is left inside the inner edge of the last wall (`wall_count` line widths in).

All layers are offset together: one vectorised shapely call per wall depth over every island of
every layer, never a Python loop per layer.

Thin regions: an island (or a part of one) narrower than a line width has no room for a loop
centred half a line inside it, so it gets nothing; the offset simply comes out empty there. What
the offset leaves behind and would only retrace itself is dropped as well: specks of less than a
quarter line width squared, and hairlines whose mean width (2 * area / perimeter) is under a
quarter line width, for a loop around those would put twice the plastic in the same place.
Where such a loop is dropped, the strip it would have covered (up to a line wide) is handed on
as a gap, for the region stage to fill with solid lines, so a wall 2.5 lines thick is not left
hollow in the middle.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely

from slicer.moves import WALL_INNER, WALL_OUTER
from slicer.paths import Loop
from slicer.settings import SliceSettings
from slicer.workers import elementwise

# Loops are simplified to this (mm): far below what a 0.4 mm line can show, and it drops the
# collinear points of finely tessellated curves that would only bloat the G-code.
SIMPLIFY_TOLERANCE = 0.01
# Mitred corners keep square holes square; the limit bevels the offset at needle-sharp reflex
# corners so it never shoots a spike far into the material.
MITRE_LIMIT = 2.0


@dataclass(frozen=True)
class LayerWalls:
    loops: list[Loop]  # outer-to-inner per island; exteriors counter-clockwise, holes clockwise
    inner: shapely.MultiPolygon  # the region inside the last wall (empty if nothing fits)
    gaps: shapely.Geometry = shapely.MultiPolygon()  # between walls, too narrow for a loop


def wall_count(settings: SliceSettings) -> int:
    """Walls for the shell thickness: Cura's rule max(1, round((t - w) / w) + 1), 0 for t = 0.

    Halves round up (1.0 mm of 0.4 mm lines gives 3 walls, 1.2 mm): when the shell thickness
    lies exactly between two counts, the thicker shell wins. The small epsilon keeps float noise
    ((1.0 - 0.4) / 0.4 = 1.4999999999999998) from deciding that tie.
    """
    if settings.wall_thickness <= 0:
        return 0
    w = settings.extrusion_width
    return max(1, math.floor((settings.wall_thickness - w) / w + 0.5 + 1e-9) + 1)


def offset_regions(geoms: np.ndarray, distance: float) -> np.ndarray:
    """Offset an array of (multi)polygons; negative distances shrink, vectorised over the array."""
    return elementwise(shapely.buffer, geoms, distance, join_style="mitre",
                       mitre_limit=MITRE_LIMIT)


def simplify_regions(geoms: np.ndarray, tolerance: float) -> np.ndarray:
    """Douglas-Peucker simplification of an array of (multi)polygons.

    The plain algorithm (GEOS repairs its polygon output) is over ten times faster than the
    topology-preserving one; the few results that still come out invalid are redone with it.
    """
    fast = elementwise(shapely.simplify, geoms, tolerance, preserve_topology=False)
    bad = ~elementwise(shapely.is_valid, fast)
    if bad.any():
        fast[bad] = shapely.simplify(geoms[bad], tolerance, preserve_topology=True)
    return fast


def plan_walls(sections: Sequence, settings: SliceSettings,
               tolerance: float = SIMPLIFY_TOLERANCE) -> list[LayerWalls]:
    """Wall loops and inner region of each layer's section (a (Multi)Polygon per layer)."""
    n_layers = len(sections)
    w = settings.extrusion_width
    count = wall_count(settings)
    islands, island_layer = _islands(sections)
    island_no = _index_within_group(island_layer)

    loops: list[list[Loop]] = [[] for _ in range(n_layers)]
    dropped: list[tuple[np.ndarray, np.ndarray]] = []
    region = simplify_regions(islands, tolerance)
    for depth in range(count):
        # each wall offsets the last one: short offsets of simplified rings are several times
        # cheaper than one long offset of the finely tessellated outline, and equal up to the
        # tolerance (mitre joins)
        step = 0.5 * w if depth == 0 else w
        region = simplify_regions(offset_regions(region, -step), tolerance)
        pieces, piece_island = shapely.get_parts(region, return_index=True)
        keep = _printable(pieces, w)
        dropped.append((pieces[~keep], piece_island[~keep]))
        pieces, piece_island = pieces[keep], piece_island[keep]
        kind = WALL_OUTER if depth == 0 else WALL_INNER
        for points, island in _ring_points(pieces, piece_island):
            loops[island_layer[island]].append(
                Loop(points=points, kind=kind, island=int(island_no[island]), depth=depth))

    inner_parts = offset_regions(region, -0.5 * w) if count else region
    inner = _group_multipolygons(inner_parts, island_layer, n_layers)
    for layer_loops in loops:
        # outer walls first within an island, the order the toolpath stage starts from
        layer_loops.sort(key=lambda loop: (loop.island, loop.depth))
    gaps = _gaps(dropped, islands, island_layer, n_layers, w)
    return [LayerWalls(loops=lp, inner=inr, gaps=gap) for lp, inr, gap in zip(loops, inner, gaps)]


def _gaps(dropped, islands: np.ndarray, island_layer: np.ndarray, n_layers: int,
          line_width: float) -> list:
    """Per layer, the strips the dropped loops would have covered: each dropped centre-line
    region grown by half a line width. It lies a line inside the wall before it, so a round
    growth (unlike a mitred one, whose corners reach further) stays clear of that wall; the
    clip to the island takes care of the simplification's hundredths."""
    gaps = [shapely.MultiPolygon()] * n_layers
    pieces = np.concatenate([p for p, _ in dropped]) if dropped else np.empty(0, dtype=object)
    if len(pieces) == 0:
        return gaps
    island = np.concatenate([i for _, i in dropped])
    layer = island_layer[island]
    strips = elementwise(shapely.intersection,
                         elementwise(shapely.buffer, pieces, 0.5 * line_width, quad_segs=4),
                         islands[island])
    order = np.argsort(layer, kind="stable")
    layer, strips = layer[order], strips[order]
    bounds = np.flatnonzero(np.r_[True, layer[1:] != layer[:-1], True])
    for s, e in zip(bounds[:-1], bounds[1:]):
        # strips of different depths may touch; a union keeps the layer's gaps one valid shape
        gaps[layer[s]] = shapely.union_all(strips[s:e])
    return gaps


def _islands(sections: Sequence) -> tuple[np.ndarray, np.ndarray]:
    """Every non-empty polygon of every section, and the layer each belongs to."""
    geoms = np.empty(len(sections), dtype=object)
    geoms[:] = list(sections)
    bad = ~shapely.is_valid(geoms)
    if bad.any():
        # an offset of a self-intersecting ring keeps only part of it; repair such input first
        geoms[bad] = shapely.make_valid(geoms[bad])
    parts, layer = shapely.get_parts(geoms, return_index=True)
    if bad.any():  # repairs may nest collections
        parts, sub = shapely.get_parts(parts, return_index=True)
        layer = layer[sub]
    keep = (shapely.get_type_id(parts) == 3) & ~shapely.is_empty(parts)
    return parts[keep], layer[keep]


def _index_within_group(group: np.ndarray) -> np.ndarray:
    """0, 1, 2, ... within each run of equal values of a sorted group array."""
    if len(group) == 0:
        return group.copy()
    starts = np.flatnonzero(np.r_[True, group[1:] != group[:-1]])
    run_start = np.repeat(starts, np.diff(np.r_[starts, len(group)]))
    return np.arange(len(group)) - run_start


def _printable(pieces: np.ndarray, line_width: float) -> np.ndarray:
    """Mask of offset pieces a loop can be printed around (see the module docstring)."""
    area = shapely.area(pieces)
    perimeter = shapely.length(pieces)
    mean_width = np.divide(2 * area, perimeter, out=np.zeros_like(area), where=perimeter > 0)
    return (area >= 0.25 * line_width ** 2) & (mean_width >= 0.25 * line_width)


def _ring_points(pieces: np.ndarray, piece_island: np.ndarray):
    """(points, island) for every ring of the pieces: exteriors CCW, holes CW, open ends."""
    oriented = shapely.orient_polygons(pieces, exterior_cw=False)
    rings, ring_piece = shapely.get_rings(oriented, return_index=True)
    coords, coord_ring = shapely.get_coordinates(rings, return_index=True)
    if len(coords) == 0:
        return
    ends = np.flatnonzero(np.r_[coord_ring[1:] != coord_ring[:-1], True]) + 1
    starts = np.r_[0, ends[:-1]]
    for s, e in zip(starts, ends):
        # a closed ring repeats its first point; the Loop contract leaves it off
        yield coords[s:e - 1], piece_island[ring_piece[coord_ring[s]]]


def _group_multipolygons(parts: np.ndarray, group: np.ndarray, n: int) -> list:
    """One MultiPolygon per group index 0..n-1 from polygons tagged with their group."""
    polys, poly_part = shapely.get_parts(parts, return_index=True)
    keep = (shapely.get_type_id(polys) == 3) & ~shapely.is_empty(polys)
    polys, poly_group = polys[keep], group[poly_part[keep]]
    out = [shapely.MultiPolygon()] * n
    if len(polys):
        present = np.unique(poly_group)
        multis = shapely.multipolygons(polys, indices=np.searchsorted(present, poly_group))
        for g, multi in zip(present, multis):
            out[g] = multi
    return out
