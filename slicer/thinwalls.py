"""Thin walls: parts of a section too narrow for the outer loop, printed as single centre lines.

The outer loop runs only where the part is at least 1.5 line widths wide (slicer/perimeters.py
opens its centre region by THIN_OPENING line widths). What the loops do not cover, the island
minus the outer centre region grown by half a line, is the thin part: fins, ribs, the tip of a
tab. Each thin piece is measured as a strip (width and length from its area and perimeter, exact
for a rectangle) and then

- printed as its centre line (the medial axis: Voronoi ridges of its densified outline between
  points on opposite sides, the dual of shapely's Delaunay triangulation of each piece, all
  pieces of all layers in one vectorised call),
  extruded at the piece's own width, when it is at least `settings.narrowest_wall` wide (the
  nozzle by default);
- reported when it is a wall (at least MIN_LENGTH_WIDTHS lines long) but thinner than that:
  `thin_wall_warnings` gives one line per feature (footprint over the layers) with its Z range,
  for the slice summary, the JSON and stderr. Nothing narrower than NOISE_WIDTH is either: that
  is the offsets' and the simplification's float noise along ordinary walls.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely

from slicer.distinct import sorted_distinct
from slicer.workers import elementwise

THIN_OPENING = 0.25  # line widths: the outer centre region loses what is narrower than twice it
NOISE_WIDTH = 0.05  # mm: slivers this thin are offset noise (simplification is 0.01 mm)
MIN_LENGTH_WIDTHS = 2.0  # a thin piece shorter than this (line widths) is a corner, not a wall
MAX_WIDTH_WIDTHS = 1.5  # the widest single line (line widths); wider pieces have their loop
# a Voronoi ridge is medial (not a branch into a corner) when its two outline points are nearly
# a diameter apart: at a right-angled corner the ratio is 0.71, across a strip about 1
MEDIAL_RATIO = 0.9
SAMPLE_WIDTHS = 0.25  # outline sample spacing, line widths
LINE_SIMPLIFY = 0.02  # mm
# a gap is eroded by this share of its width to the sliver around its middle (0.5: nothing left)
GAP_CORE_SHARE = 0.45
CENTRE_DECIMALS = 7  # mm: Voronoi vertices are snapped to a 1e-7 mm grid


def thin_regions(islands: np.ndarray, outer_pieces: np.ndarray, piece_island: np.ndarray,
                 line_width: float) -> np.ndarray:
    """Per island, what the outer loop (around `outer_pieces`, its centre region) leaves."""
    cover = np.empty(len(islands), dtype=object)
    cover[:] = shapely.MultiPolygon()
    if len(outer_pieces):
        present, group = np.unique(piece_island, return_inverse=True)
        grouped = shapely.multipolygons(outer_pieces, indices=group)
        cover[present] = elementwise(shapely.buffer, grouped, 0.5 * line_width,
                                     join_style="mitre", mitre_limit=2.0)
    # the cover lies inside the island (up to the simplification), so where it has nearly the
    # island's area nothing wall-like is left: the overlay, the costly part, is skipped there
    room = NOISE_WIDTH * MIN_LENGTH_WIDTHS * line_width
    left = np.empty(len(islands), dtype=object)
    left[:] = shapely.MultiPolygon()
    some = shapely.area(islands) - shapely.area(cover) >= room
    try:
        left[some] = elementwise(shapely.difference, islands[some], cover[some])
    except shapely.errors.GEOSException:  # a nearly coincident pair: redo on a 1 nm grid
        left[some] = shapely.difference(islands[some], cover[some], grid_size=1e-6)
    return left


def strip_size(pieces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(width, length) of the rectangle with each piece's area and perimeter."""
    area, perimeter = shapely.area(pieces), shapely.length(pieces)
    disc = np.sqrt(np.maximum(perimeter ** 2 - 16 * area, 0.0))
    width = (perimeter - disc) / 4
    length = np.divide(area, width, out=np.zeros_like(area), where=width > 0)
    return width, length


def _strips(per_layer: Sequence):
    """Every layer's non-empty polygons: (pieces, their layer, their strip width and length)."""
    geoms = np.empty(len(per_layer), dtype=object)
    geoms[:] = list(per_layer)
    pieces, layer = shapely.get_parts(geoms, return_index=True)
    keep = (shapely.get_type_id(pieces) == 3) & ~shapely.is_empty(pieces)
    pieces, layer = pieces[keep], layer[keep]
    return (pieces, layer, *strip_size(pieces))


def split_thin(thin_per_layer: Sequence, narrowest: float, line_width: float):
    """The thin pieces of every layer, sorted: (printable, their layer, their width) and
    (too thin, their layer, their width)."""
    pieces, layer, width, length = _strips(thin_per_layer)
    wall = (width >= NOISE_WIDTH) & (length >= MIN_LENGTH_WIDTHS * line_width)
    printable = wall & (width >= narrowest * (1 - 1e-3))
    too_thin = wall & ~printable
    return ((pieces[printable], layer[printable], width[printable]),
            (pieces[too_thin], layer[too_thin], width[too_thin]))


def voronoi_ridges(points: np.ndarray):
    """The finite Voronoi ridges of each MultiPoint in `points`, from shapely's (GEOS's)
    Delaunay triangulation, whose dual the diagram is: a ridge joins the circumcentres of the
    two triangles that share an edge, and that edge's ends are the ridge's two generators.
    Returns (generator a (R, 2), generator b (R, 2), ridge ends (R, 2, 2), owner index (R,))."""
    parts, owner = shapely.get_parts(elementwise(shapely.delaunay_triangles, points),
                                     return_index=True)
    xy = shapely.get_coordinates(shapely.get_exterior_ring(parts)).reshape(-1, 4, 2)[:, :3]
    ab, ac = xy[:, 1] - xy[:, 0], xy[:, 2] - xy[:, 0]
    det = 2 * (ab[:, 0] * ac[:, 1] - ab[:, 1] * ac[:, 0])
    real = det != 0
    det[~real] = 1.0
    ab2, ac2 = (ab ** 2).sum(axis=1), (ac ** 2).sum(axis=1)
    centre = xy[:, 0] + np.stack([ac[:, 1] * ab2 - ab[:, 1] * ac2,
                                  ab[:, 0] * ac2 - ac[:, 0] * ab2], axis=1) / det[:, None]
    # cocircular points (a densified straight outline has many) give triangles that share one
    # Voronoi vertex, computed with different rounding: snapped, the ridges meeting there
    # join (line_merge needs equal ends) and the ones between those triangles have no length
    centre = np.round(centre, CENTRE_DECIMALS)
    edges = np.stack([xy, np.roll(xy, -1, axis=1)], axis=2).reshape(-1, 2, 2)
    tri = np.repeat(np.arange(len(xy)), 3)
    flip = ((edges[:, 0, 0] > edges[:, 1, 0])
            | ((edges[:, 0, 0] == edges[:, 1, 0]) & (edges[:, 0, 1] > edges[:, 1, 1])))
    edges[flip] = edges[flip][:, ::-1]
    key = np.column_stack([owner[tri], edges.reshape(-1, 4)])
    order = np.lexsort(key.T[::-1])
    shared = (key[order[1:]] == key[order[:-1]]).all(axis=1)  # an edge of two triangles
    first, t0, t1 = order[:-1][shared], tri[order[:-1][shared]], tri[order[1:][shared]]
    ends = np.stack([centre[t0], centre[t1]], axis=1)
    keep = real[t0] & real[t1] & (ends[:, 1] != ends[:, 0]).any(axis=1)
    first = first[keep]
    return edges[first, 0], edges[first, 1], ends[keep], owner[t0[keep]]


def centre_lines(pieces: np.ndarray, line_width: float) -> tuple[list[np.ndarray], np.ndarray]:
    """The medial axis of each piece as open polylines ((N, 2) arrays) and the piece of each."""
    if len(pieces) == 0:
        return [], np.zeros(0, np.int64)
    dense = elementwise(shapely.segmentize, pieces, SAMPLE_WIDTHS * line_width)
    rings, ring_piece = shapely.get_rings(dense, return_index=True)
    coords, coord_ring = shapely.get_coordinates(rings, return_index=True)
    closing = np.r_[coord_ring[1:] != coord_ring[:-1], True]  # each ring repeats its start
    coords, owner = coords[~closing], ring_piece[coord_ring[~closing]]
    # one MultiPoint per piece (every piece is a non-empty polygon, so each has points)
    p0, p1, ends, piece = voronoi_ridges(shapely.multipoints(coords, indices=owner))
    spread = np.linalg.norm(p1 - p0, axis=1)
    radius = np.maximum(np.linalg.norm(ends[:, 0] - p0, axis=1),
                        np.linalg.norm(ends[:, 1] - p0, axis=1))
    medial = spread >= MEDIAL_RATIO * 2 * radius
    shapely.prepare(pieces)
    for k in (0, 1):
        medial &= shapely.contains_xy(pieces[piece], ends[:, k, 0], ends[:, k, 1])
    ends, piece = ends[medial], piece[medial]
    if len(piece) == 0:
        return [], np.zeros(0, np.int64)
    present, group = np.unique(piece, return_inverse=True)
    order = np.argsort(group, kind="stable")
    segments = shapely.linestrings(ends[order])
    merged = elementwise(shapely.line_merge,
                         shapely.multilinestrings(segments, indices=group[order]))
    merged = elementwise(shapely.simplify, merged, LINE_SIMPLIFY)
    parts, part_group = shapely.get_parts(merged, return_index=True)
    lines, line_piece = [], []
    for line, g in zip(parts, part_group):
        xy = shapely.get_coordinates(line)
        if len(xy) >= 2 and np.hypot(*(xy[-1] - xy[0])) + shapely.length(line) > 0:
            lines.append(xy)
            line_piece.append(present[g])
    return lines, np.asarray(line_piece, dtype=np.int64)


def gap_fill(gaps_per_layer: Sequence, min_width: float, line_width: float):
    """Per layer, lines filling the gaps between loops, and their widths (mm).

    A gap is a band between two loops, so no Voronoi diagram is needed (Benchy has hundreds):
    each band eroded to a sliver around its middle gives a closed ring, there and back along
    the centre line, printed at half the band's width each way.
    """
    n = len(gaps_per_layer)
    lines: list[list[np.ndarray]] = [[] for _ in range(n)]
    widths: list[list[float]] = [[] for _ in range(n)]
    pieces, layer, width, length = _strips(gaps_per_layer)
    keep = (width >= min_width) & (length >= MIN_LENGTH_WIDTHS * line_width)
    pieces, layer = pieces[keep], layer[keep]
    width = np.minimum(width[keep], MAX_WIDTH_WIDTHS * line_width)
    if len(pieces) == 0:
        return lines, [np.zeros(0) for _ in range(n)]
    cores = elementwise(shapely.buffer, pieces, -GAP_CORE_SHARE * width, join_style="mitre",
                        mitre_limit=2.0)
    parts, part_piece = shapely.get_parts(cores, return_index=True)
    real = (shapely.get_type_id(parts) == 3) & ~shapely.is_empty(parts)
    parts, part_piece = parts[real], part_piece[real]
    rings = elementwise(shapely.simplify, shapely.get_exterior_ring(parts), LINE_SIMPLIFY)
    coords, ring = shapely.get_coordinates(rings, return_index=True)
    bounds = np.searchsorted(ring, np.arange(len(parts) + 1))
    for k in range(len(parts)):
        xy = coords[bounds[k]:bounds[k + 1]]
        if len(xy) >= 3:
            lines[layer[part_piece[k]]].append(xy)
            widths[layer[part_piece[k]]].append(0.5 * float(width[part_piece[k]]))
    return lines, [np.asarray(w, float) for w in widths]


def plan_thin_walls(thin_per_layer: Sequence, narrowest: float, line_width: float):
    """Per layer, the thin walls' centre lines and widths (mm), and the too-thin pieces.

    Returns (lines, widths, too_thin): lists over the layers of [(N, 2) arrays], arrays of
    widths and a geometry (empty when nothing is too thin).
    """
    n = len(thin_per_layer)
    (ok, ok_layer, ok_width), (bad, bad_layer, _) = split_thin(thin_per_layer, narrowest,
                                                               line_width)
    lines: list[list[np.ndarray]] = [[] for _ in range(n)]
    widths: list[list[float]] = [[] for _ in range(n)]
    polylines, piece = centre_lines(ok, line_width)
    width = np.clip(ok_width, narrowest, MAX_WIDTH_WIDTHS * line_width)
    for xy, k in zip(polylines, piece):
        lines[ok_layer[k]].append(xy)
        widths[ok_layer[k]].append(float(width[k]))
    too_thin = [shapely.MultiPolygon()] * n
    for k in sorted_distinct(bad_layer):
        too_thin[k] = shapely.MultiPolygon(list(bad[bad_layer == k]))
    return lines, [np.asarray(w, float) for w in widths], too_thin


def thin_wall_warnings(too_thin: Sequence, layers: Sequence, narrowest: float) -> list[str]:
    """One line per too-thin feature: its footprint across the layers, its width and Z range."""
    geoms = np.empty(len(too_thin), dtype=object)
    geoms[:] = list(too_thin)
    pieces, layer = shapely.get_parts(geoms, return_index=True)
    keep = ~shapely.is_empty(pieces)
    pieces, layer = pieces[keep], layer[keep]
    if len(pieces) == 0:
        return []
    width, _ = strip_size(pieces)
    footprints = shapely.get_parts(shapely.union_all(shapely.buffer(pieces, 1e-3)))
    tree = shapely.STRtree(pieces)
    where, which = tree.query(footprints, predicate="intersects")
    bottoms = np.array([lay.bottom for lay in layers])
    tops = np.array([lay.top for lay in layers])
    out = []
    for f, foot in enumerate(footprints):
        members = which[where == f]
        if not len(members):
            continue
        x0, y0, x1, y1 = shapely.bounds(foot)
        out.append(f"a wall {width[members].max():.2f} mm wide at x {x0:.1f}-{x1:.1f}, "
                   f"y {y0:.1f}-{y1:.1f}, z {bottoms[layer[members]].min():.2f}-"
                   f"{tops[layer[members]].max():.2f} mm is thinner than the {narrowest:g} mm "
                   "narrowest wall and is not printed")
    return out
