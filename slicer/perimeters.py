"""Perimeters: the wall loops of every layer and the inner region they leave for infill and skins.

Walls are inward offsets of each island of a section: the first loop's centre line lies half a
line width inside the outline, each next one a line width further in. Offsetting a polygon with
holes grows its holes by the same amount, so holes get their walls from the same call. The inner
region is what is left inside the inner edge of the last wall (`wall_count` line widths in).

All layers are offset together: one vectorised shapely call per wall depth over every island of
every layer, never a Python loop per layer.

Thin regions: the outer loop goes only where the part is at least 1.5 line widths wide (an
opening of its centre region by a quarter line); what it leaves (walls from the nozzle's width
up, and anything thinner) is handed on as `thin`, for slicer/thinwalls.py to print as single
centre lines or report. Deeper loops that would only retrace themselves (specks under a quarter
line width squared, hairlines whose mean width 2 * area / perimeter is under a quarter line) are
dropped, and the strip such a loop would have covered is handed on as a gap, for the region
stage to fill with solid lines, so a wall 2.5 lines thick is not left hollow in the middle.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely

from slicer.distinct import sorted_distinct
from slicer.moves import WALL_INNER, WALL_OUTER
from slicer.paths import Loop
from slicer.repeats import repeated_layers
from slicer.settings import SliceSettings
from slicer.thinwalls import THIN_OPENING, thin_regions
from slicer.workers import elementwise

# Loops are simplified to this (mm): far below what a 0.4 mm line can show, and it drops the
# collinear points of finely tessellated curves that would only bloat the G-code.
SIMPLIFY_TOLERANCE = 0.01
# Mitred corners keep square holes square; the limit bevels the offset at needle-sharp reflex
# corners so it never shoots a spike far into the material.
MITRE_LIMIT = 2.0
GAP_MIN_AREA = 1e-6  # mm²


@dataclass(frozen=True)
class LayerWalls:
    loops: list[Loop]  # outer-to-inner per island; exteriors counter-clockwise, holes clockwise
    inner: shapely.MultiPolygon  # the region inside the last wall (empty if nothing fits)
    gaps: shapely.Geometry = shapely.MultiPolygon()  # between walls, too narrow for a loop
    thin: shapely.Geometry = shapely.MultiPolygon()  # too narrow for the outer loop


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
               tolerance: float = SIMPLIFY_TOLERANCE,
               wanted: np.ndarray | None = None) -> list[LayerWalls]:
    """Wall loops and inner region of each layer's section (a (Multi)Polygon per layer).

    A layer whose simplified islands repeat those of a layer below (slicer/repeats.py) gets
    that layer's walls: the same loops and regions, computed once. Layers not `wanted` (a
    mask; None: all) get their inner region only (no loops, thin walls or gaps)."""
    n_layers = len(sections)
    islands, island_layer = _islands(sections)
    region = simplify_regions(islands, tolerance)
    source = repeated_layers(region, island_layer, n_layers)
    own = source[island_layer] == island_layer
    full = None
    if wanted is not None:  # a layer not wanted may still be the source of one that is
        needed = np.zeros(n_layers, dtype=bool)
        needed[source[wanted]] = True
        full = needed[island_layer[own]]
    walls = _walls_of(region[own], island_layer[own], n_layers, settings, tolerance, full)
    return [walls[i] if s == i else LayerWalls(loops=list(walls[s].loops), inner=walls[s].inner,
                                               gaps=walls[s].gaps, thin=walls[s].thin)
            for i, s in enumerate(source)]


def _walls_of(region: np.ndarray, island_layer: np.ndarray, n_layers: int,
              settings: SliceSettings, tolerance: float,
              full: np.ndarray | None = None) -> list[LayerWalls]:
    """plan_walls for the simplified islands `region` (layer index ascending); islands not
    `full` (a mask; None: all) get their inner region only."""
    full_ids = np.arange(len(region)) if full is None else np.flatnonzero(full)
    w = settings.extrusion_width
    count = wall_count(settings)
    island_no = _index_within_group(island_layer)

    loops: list[list[Loop]] = [[] for _ in range(n_layers)]
    gap_parts: list[tuple[np.ndarray, np.ndarray]] = []
    thin = np.empty(0, dtype=object)
    for depth in range(count):
        # each wall offsets the last one: short offsets of simplified rings are several times
        # cheaper than one long offset of the finely tessellated outline, and equal up to the
        # tolerance (mitre joins)
        if depth == 0:
            # the outer loop leaves out what is narrower than 1.5 lines: a loop there would lay
            # two lines into one line's room; those parts print as thin walls
            edge = region  # the simplified islands: the overlay below costs per vertex
            eroded = offset_regions(region, -(0.5 + THIN_OPENING) * w)
            # a mitred growth reaches past the half-line offset at sharp corners, which would
            # put the outer loop's centre line nearer the edge than half a line: clipped to it
            opened = elementwise(shapely.intersection, offset_regions(eroded, THIN_OPENING * w),
                                 offset_regions(region, -0.5 * w))
            region = simplify_regions(opened, tolerance)
        else:
            edge = offset_regions(region, -0.5 * w)  # the inner edge of the loop before
            region = simplify_regions(offset_regions(edge, -0.5 * w), tolerance)
        pieces, piece_island = shapely.get_parts(region, return_index=True)
        keep = _printable(pieces, w)
        pieces, piece_island = pieces[keep], piece_island[keep]
        # what this loop and everything inside it leaves of the room inside the loop before:
        # thin walls (depth 0) or the gaps between loops, each printed as a centre line
        if full is None:
            shown, shown_island = pieces, piece_island
            left = thin_regions(edge, pieces, piece_island, w)
        else:
            on = full[piece_island]
            shown, shown_island = pieces[on], piece_island[on]
            left = thin_regions(edge[full_ids], shown,
                                np.searchsorted(full_ids, shown_island), w)
        if depth == 0:
            thin = left
        else:
            gap_parts.append((left, full_ids))
        kind = WALL_OUTER if depth == 0 else WALL_INNER
        for points, island in _ring_points(shown, shown_island):
            loops[island_layer[island]].append(
                Loop(points=points, kind=kind, island=int(island_no[island]), depth=depth))

    inner_parts = offset_regions(region, -0.5 * w) if count else region
    inner = _group_multipolygons(inner_parts, island_layer, n_layers)
    for layer_loops in loops:
        # outer walls first within an island, the order the toolpath stage starts from
        layer_loops.sort(key=lambda loop: (loop.island, loop.depth))
    gaps = [shapely.MultiPolygon()] * n_layers
    if gap_parts:
        parts, part = shapely.get_parts(np.concatenate([p for p, _ in gap_parts]),
                                        return_index=True)
        owner = np.concatenate([i for _, i in gap_parts])[part]
        real = shapely.area(parts) > GAP_MIN_AREA  # not the overlay's zero-area slivers
        parts, owner = parts[real], owner[real]
        gaps = _group_multipolygons(parts, island_layer[owner], n_layers)
    thin_by_layer = _group_multipolygons(thin, island_layer[full_ids], n_layers) if len(thin) else \
        [shapely.MultiPolygon()] * n_layers
    return [LayerWalls(loops=lp, inner=inr, gaps=gap, thin=th)
            for lp, inr, gap, th in zip(loops, inner, gaps, thin_by_layer)]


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
    order = np.argsort(poly_group, kind="stable")  # shapely wants the indices ascending
    polys, poly_group = polys[order], poly_group[order]
    out = [shapely.MultiPolygon()] * n
    if len(polys):
        present = sorted_distinct(poly_group)
        multis = shapely.multipolygons(polys, indices=np.searchsorted(present, poly_group))
        for g, multi in zip(present, multis):
            out[g] = multi
    return out
