"""Raster fill: parallel lines on a global grid, clipped to a region, in zig-zag order.

Used for the sparse infill (spacing = line width / density) and for the solid skins
(spacing = line width). Line k of angle a is the line {p : p . n = (k + 1/2) * spacing} with
n = (-sin a, cos a): the grid hangs from the bed origin, not from the region, so the lines of
every layer printed at the same angle lie on top of one another and the infill stacks into walls.

All layers are filled together: every scan line of every layer goes into one array of
MultiLineStrings (one per layer) and a single vectorised `shapely.intersection` clips them all.
Segments come out in boustrophedon order: scan line by scan line, each line's pieces in turn,
every other line run backwards, so the nozzle zig-zags instead of flying back at each line.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely

from slicer.distinct import sorted_distinct
from slicer.settings import SliceSettings
from slicer.workers import elementwise

# mm: a vertex this near a scan line is taken as on it, where crossings stop being generic
VERTEX_ON_LINE = 1e-9


def layer_angle(index: int, settings: SliceSettings) -> float:
    """The raster angle of layer `index` (degrees): the preset's angles in turn."""
    return float(settings.infill_angles[index % len(settings.infill_angles)])


def infill_spacing(settings: SliceSettings) -> float | None:
    """Distance between sparse infill lines (mm); None when the density is 0 (no infill)."""
    if settings.infill_density <= 0:
        return None
    return settings.extrusion_width / settings.infill_density


def raster(regions: Sequence, angles: Sequence[float], spacing: float,
           min_length: float = 0.0) -> list[np.ndarray]:
    """(M, 2, 2) segments filling each region with lines `spacing` apart at its angle (degrees).

    Pieces shorter than `min_length` are dropped (a blob, not a line, once printed).
    """
    n = len(regions)
    out = [np.zeros((0, 2, 2)) for _ in range(n)]
    geoms = np.empty(n, dtype=object)
    geoms[:] = list(regions)
    rad = np.radians(np.asarray(angles, dtype=float))
    along = np.stack([np.cos(rad), np.sin(rad)], axis=1)  # (n, 2) line direction
    normal = np.stack([-np.sin(rad), np.cos(rad)], axis=1)

    filled = ~shapely.is_empty(geoms)
    if not filled.any():
        return out
    seg, layer, rest = _crossing_spans(geoms, filled, along, normal, spacing)
    if rest.any():
        more, more_layer = _clipped_lines(geoms, rest, along, normal, spacing)
        seg, layer = np.concatenate([seg, more]), np.concatenate([layer, more_layer])
    if len(seg) == 0:
        return out
    keep = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1) >= max(min_length, 1e-9)
    # a grid line that happens to run along the region's edge is clipped to that edge: it is
    # no fill, and its midpoint is the only one not strictly inside
    mid = 0.5 * (seg[:, 0] + seg[:, 1])
    shapely.prepare(geoms)
    keep &= shapely.contains_xy(geoms[layer], mid[:, 0], mid[:, 1])
    seg, layer = seg[keep], layer[keep]
    seg, layer = _zigzag(seg, layer, along, normal, spacing)
    bounds = np.searchsorted(layer, np.arange(n + 1))
    for i in sorted_distinct(layer):
        out[i] = seg[bounds[i]:bounds[i + 1]]
    return out


def _crossing_spans(geoms, filled, along, normal, spacing):
    """The scan lines' pieces inside each region from its edges' crossings, all regions at
    once: each edge crossing a line gives one point, and along a line the points pair up,
    in and out (even-odd). That is the overlay's answer when no vertex lies on a scan line
    (then every crossing is inside an edge), and each point is computed the way GEOS computes
    a crossing of two segments (the homogeneous-coordinates formula on coordinates centred on
    the segments' common box), from the same scan line's ends, so the pieces are the overlay's
    to the bit. Regions with a vertex on a line, a crossing outside both segments' boxes (an
    ill-conditioned one, which GEOS moves to an end point) or that are not polygons are left to
    the overlay. Returns (segments, their layer, regions left)."""
    types = shapely.get_type_id(geoms)
    rest = filled & (types != 3) & (types != 6)
    idx = np.flatnonzero(filled & ~rest)
    polygons, polygon_geom = shapely.get_parts(geoms[idx], return_index=True)
    rings, ring_polygon = shapely.get_rings(polygons, return_index=True)
    xy, point_ring = shapely.get_coordinates(rings, return_index=True)
    point_layer = idx[polygon_geom[ring_polygon[point_ring]]]
    v = np.einsum("pj,pj->p", xy, normal[point_layer])
    k_near = np.rint(v / spacing - 0.5)
    rest[point_layer[np.abs(v - (k_near + 0.5) * spacing) <= VERTEX_ON_LINE]] = True
    # edges join consecutive points of a ring (rings repeat their first point at the end)
    e0 = np.flatnonzero((point_ring[1:] == point_ring[:-1]) & ~rest[point_layer[:-1]])
    layer, v0, v1 = point_layer[e0], v[e0], v[e0 + 1]
    k_lo = np.ceil(np.minimum(v0, v1) / spacing - 0.5).astype(np.int64)
    k_hi = np.floor(np.maximum(v0, v1) / spacing - 0.5).astype(np.int64)
    counts = np.maximum(k_hi - k_lo + 1, 0)
    edge = np.repeat(np.arange(len(e0)), counts)
    k = np.repeat(k_lo, counts) + (np.arange(len(edge)) - np.repeat(np.cumsum(counts) - counts,
                                                                     counts))
    layer = layer[edge]
    # the scan line each crossing lies on, its ends as _scan_lines makes them
    lines = _line_ends(geoms, filled & ~rest, along, normal, spacing)
    line_of = lines.index(layer, k)
    outside = line_of < 0
    line_of[outside] = 0
    q1, q2 = lines.start[line_of], lines.end[line_of]
    p1, p2 = xy[e0[edge]], xy[e0[edge] + 1]
    point = _segment_crossings(p1, p2, q1, q2)
    outside |= ~(_in_box(point, p1, p2) & _in_box(point, q1, q2))
    if outside.any():
        rest[sorted_distinct(layer[outside])] = True
        keep = ~rest[layer]
        point, layer, k = point[keep], layer[keep], k[keep]
    u = np.einsum("pj,pj->p", point, along[layer])
    order = np.lexsort((u, k, layer))
    point, layer = point[order], layer[order]
    # every line crosses a closed outline an even number of times: in, out, in, out ...
    seg = np.stack([point[0::2], point[1::2]], axis=1)
    return seg, layer[0::2], rest


def _segment_crossings(p1, p2, q1, q2):
    """Crossing points of segments p and q (arrays of (N, 2) ends), with GEOS's arithmetic
    (algorithm::Intersection): centred on the middle of the boxes' overlap, intersected in
    homogeneous coordinates, moved back. The result does not depend on the segments' order
    or direction."""
    lo = np.maximum(np.minimum(p1, p2), np.minimum(q1, q2))
    hi = np.minimum(np.maximum(p1, p2), np.maximum(q1, q2))
    mid = (lo + hi) / 2.0
    a1, a2, b1, b2 = p1 - mid, p2 - mid, q1 - mid, q2 - mid
    px, py = a1[:, 1] - a2[:, 1], a2[:, 0] - a1[:, 0]
    pw = a1[:, 0] * a2[:, 1] - a2[:, 0] * a1[:, 1]
    qx, qy = b1[:, 1] - b2[:, 1], b2[:, 0] - b1[:, 0]
    qw = b1[:, 0] * b2[:, 1] - b2[:, 0] * b1[:, 1]
    w = px * qy - qx * py
    with np.errstate(divide="ignore", invalid="ignore"):
        x = (py * qw - qy * pw) / w
        y = (qx * pw - px * qw) / w
    return np.stack([x + mid[:, 0], y + mid[:, 1]], axis=1)


def _in_box(point, a, b):
    return ((point >= np.minimum(a, b)) & (point <= np.maximum(a, b))).all(axis=1)


def _clipped_lines(geoms, which, along, normal, spacing):
    """The scan lines clipped to the regions `which` by shapely's overlay (segments, layer)."""
    lines, line_layer = _scan_lines(geoms, which, along, normal, spacing)
    if len(lines) == 0:
        return np.zeros((0, 2, 2)), np.zeros(0, dtype=np.int64)
    present = sorted_distinct(line_layer)
    grids = shapely.multilinestrings(lines, indices=np.searchsorted(present, line_layer))
    clipped = elementwise(shapely.intersection, grids, geoms[present])
    parts, part_grid = shapely.get_parts(clipped, return_index=True)
    is_line = (shapely.get_type_id(parts) == 1) & ~shapely.is_empty(parts)  # not touch points
    parts, part_grid = parts[is_line], part_grid[is_line]
    if len(parts) == 0:
        return np.zeros((0, 2, 2)), np.zeros(0, dtype=np.int64)
    # a clipped straight line may carry extra collinear vertices where it crossed a polygon
    # vertex; its ends are the segment
    coords, coord_part = shapely.get_coordinates(parts, return_index=True)
    last = np.flatnonzero(np.r_[coord_part[1:] != coord_part[:-1], True])
    first = np.r_[0, last[:-1] + 1]
    return np.stack([coords[first], coords[last]], axis=1), present[part_grid]


class _LineEnds:
    """The scan lines crossing each region's box: ends, layer and number k, by layer then k."""

    def __init__(self, start, end, layer, k, first, k_lo, n_lines):
        self.start, self.end, self.layer, self.k = start, end, layer, k
        self._first, self._k_lo, self._n = first, k_lo, n_lines  # per layer

    def index(self, layer: np.ndarray, k: np.ndarray) -> np.ndarray:
        """Row of line k of each layer, -1 where the layer has no such line."""
        at = k - self._k_lo[layer]
        ok = (at >= 0) & (at < self._n[layer])
        return np.where(ok, self._first[layer] + at, -1)


def _line_ends(geoms, filled, along, normal, spacing) -> _LineEnds:
    idx = np.flatnonzero(filled)
    x0, y0, x1, y1 = shapely.bounds(geoms[idx]).T
    corners = np.stack([np.stack([x0, y0], 1), np.stack([x1, y0], 1),
                        np.stack([x0, y1], 1), np.stack([x1, y1], 1)], axis=1)  # (m, 4, 2)
    u = np.einsum("mcj,mj->mc", corners, along[idx])
    v = np.einsum("mcj,mj->mc", corners, normal[idx])
    k_lo = np.ceil(v.min(1) / spacing - 0.5).astype(np.int64)
    k_hi = np.floor(v.max(1) / spacing - 0.5).astype(np.int64)
    counts = np.maximum(k_hi - k_lo + 1, 0)
    layer = np.repeat(idx, counts)
    first = np.repeat(np.cumsum(counts) - counts, counts)
    k = np.repeat(k_lo, counts) + (np.arange(len(layer)) - first)
    row = np.repeat(np.arange(len(idx)), counts)
    # a margin past the box so no line ends exactly on the region's edge
    u_lo, u_hi = u.min(1)[row] - 1.0, u.max(1)[row] + 1.0
    offset = ((k + 0.5) * spacing)[:, None] * normal[layer]
    start = offset + u_lo[:, None] * along[layer]
    end = offset + u_hi[:, None] * along[layer]
    n = len(geoms)
    per_first, per_k_lo, per_n = (np.zeros(n, np.int64) for _ in range(3))
    per_first[idx], per_k_lo[idx], per_n[idx] = np.cumsum(counts) - counts, k_lo, counts
    return _LineEnds(start, end, layer, k, per_first, per_k_lo, per_n)


def _scan_lines(geoms, filled, along, normal, spacing):
    """Every grid line crossing each region's box, as LineStrings tagged with their layer."""
    lines = _line_ends(geoms, filled, along, normal, spacing)
    if len(lines.layer) == 0:
        return np.empty(0, dtype=object), lines.layer
    return shapely.linestrings(np.stack([lines.start, lines.end], axis=1)), lines.layer


def _zigzag(seg, layer, along, normal, spacing):
    """Sort segments per layer into boustrophedon order and turn every other line around."""
    d, nrm = along[layer], normal[layer]
    k = np.rint(np.einsum("sj,sj->s", seg[:, 0], nrm) / spacing - 0.5).astype(np.int64)
    u0 = np.einsum("sj,sj->s", seg[:, 0], d)
    u1 = np.einsum("sj,sj->s", seg[:, 1], d)
    backwards = (k % 2).astype(bool)
    # forward lines run with increasing u, backward lines with decreasing u
    flip = (u1 < u0) != backwards
    seg = np.where(flip[:, None, None], seg[:, ::-1], seg)
    lo = np.minimum(u0, u1)
    key = np.where(backwards, -lo, lo)
    order = np.lexsort((key, k, layer))
    return seg[order], layer[order]
