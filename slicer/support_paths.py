"""The support's extrusion paths from its areas (slicer/supports.py): which part of each
layer's support is dense interface and which the sparse body, each area opened so the plastic
keeps the clearance and narrow bits print nothing, the raster lines and the loops round each
island."""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import shapely

from slicer.infill import raster
from slicer.layers import Layer
from slicer.settings import SliceSettings
from slicer.support_geometry import AREA_SIMPLIFY_MM, difference, drop_specks, empty_regions
from slicer.workers import elementwise


def support_paths(area: np.ndarray, columns: np.ndarray, widened: np.ndarray,
                  layers: Sequence[Layer], s: SliceSettings):
    """Per layer: body lines, interface lines, the loops round the body islands and those
    round the interface islands (the dense lines lie on the bed's grid, so the loops take the
    plastic out to the area's edge)."""
    w = s.extrusion_width
    body_path, face_path = _split_paths(area, columns, widened, _interface_reach(layers, s), w)
    n = len(layers)
    face_angles = np.full(n, s.support_line_angle) + np.where(np.arange(n) % 2 == 0, 90.0, 0.0)
    interface = raster(face_path, face_angles, w / s.support_interface_density, 0.5 * w)
    return (_body_lines(body_path, s), interface, _outlines(body_path),
            _outlines(face_path))


def _interface_reach(layers: Sequence[Layer], s: SliceSettings) -> np.ndarray | None:
    """Per layer j, the layer m_j that lies the z gap and the interface thickness above it
    (None: no interface). A point of layer j's support is interface unless its column of air
    still rises, under the overhang it holds, past m_j: the interface is area_j - C_(m_j)."""
    if s.support_interface_thickness <= 0:
        return None
    n = len(layers)
    tops = np.array([layer.top for layer in layers])
    bottoms = np.array([layer.bottom for layer in layers])
    gap_top = tops[np.minimum(np.arange(n) + s.support_z_gap_layers, n - 1)]
    return np.minimum(np.searchsorted(bottoms, gap_top + s.support_interface_thickness - 1e-6),
                      n - 1)


def _split_paths(area: np.ndarray, columns: np.ndarray, widened: np.ndarray,
                 reach: np.ndarray | None, width: float) -> tuple[np.ndarray, np.ndarray]:
    """Where the body and the interface lines go: body area_j & C_(m_j), interface
    area_j - C_(m_j) (see _interface_reach), each opened (_open) with the plastic kept half a
    line inside.

    The interface is not cut out and then eroded: most of area_j - C_(m_j) is the ring that
    _clearances grew by a line width round each column, narrower than the erosion, so it
    would be built only to vanish. Erosion by d turns a difference into
    (A eroded by d) - (B grown by d): the interface is eroded area minus C_(m_j) grown by d,
    which is the grown column grown by what d exceeds the line width (d = a line width plus
    AREA_SIMPLIFY_MM). The body is eroded polygon by polygon (_eroded): GEOS offsets the
    polygons of a MultiPolygon together, and the thin ones (the columns under a gentle
    slope) cost it most while leaving nothing."""
    r = 0.5 * width
    depth = r + 0.5 * width + AREA_SIMPLIFY_MM  # the opening's radius plus the plastic's inset
    n = len(area)
    body, face = empty_regions(n), empty_regions(n)
    at = np.flatnonzero(~shapely.is_empty(area))
    if len(at) == 0:
        return body, face
    if reach is None:
        return _dilated(_eroded(area, depth), r, width), face
    above = reach[at]
    # the interface's specks stay in the body, as when the two were cut apart before opening
    face_cut = [drop_specks(g, width) for g in elementwise(difference, area[at],
                                                           columns[above])]
    body[at] = elementwise(difference, area[at], np.array(face_cut + [None],
                                                           dtype=object)[:-1])
    body = _eroded(body, depth)
    eroded = elementwise(shapely.buffer, area[at], -depth, join_style="mitre", mitre_limit=2)
    has = np.flatnonzero(~shapely.is_empty(eroded))
    rising = elementwise(shapely.buffer, widened[above[has]], depth - width, join_style="mitre",
                         mitre_limit=2)
    face[at[has]] = elementwise(difference, eroded[has], rising)
    return _dilated(body, r, width), _dilated(face, r, width)


def _eroded(regions: np.ndarray, depth: float) -> np.ndarray:
    """`regions` eroded by `depth` (mitred), each polygon on its own. The polygons too small
    to hold a disc of that radius are dropped unbuffered (the mitred erosion lies inside the
    round one, which leaves them nothing), and the thin ones (the columns under a gentle
    slope, long and a fraction of a line wide) only if two short offsets leave nothing of
    them (_may_hold): one deep offset of such a polygon costs GEOS most of its time, for
    nothing left."""
    polys, layer = shapely.get_parts(regions, return_index=True)
    area = shapely.area(polys)
    keep = (shapely.get_type_id(polys) == 3) & (area >= math.pi * depth ** 2)
    thin = keep & (2 * area < depth * shapely.length(polys))  # mean width 2A/L under depth
    if thin.any():
        keep[thin] = _may_hold(polys[thin], depth)
    out = empty_regions(len(regions))
    if not keep.any():
        return out
    eroded = elementwise(shapely.buffer, polys[keep], -depth, join_style="mitre",
                         mitre_limit=2)
    pieces, of = shapely.get_parts(eroded, return_index=True)
    # the pieces of disjoint polygons are disjoint: regrouped as they are, nothing to merge
    return shapely.multipolygons(pieces, indices=layer[keep][of], out=out)


def _may_hold(polys: np.ndarray, depth: float) -> np.ndarray:
    """False where `polys` eroded by depth/4 and then by the rest leave nothing, so the one
    erosion by `depth` would leave nothing either: mitred offsets compose along edges and
    obtuse corners, and at the corners sharper than the mitre limit each offset's cut stops
    at twice its own distance, so the two short ones cut less than the one long one."""
    first = 0.25 * depth
    once = elementwise(shapely.buffer, polys, -first, join_style="mitre", mitre_limit=2)
    pieces, of = shapely.get_parts(once, return_index=True)
    big = shapely.area(pieces) >= math.pi * (depth - first) ** 2
    twice = elementwise(shapely.buffer, pieces[big], first - depth, join_style="mitre",
                        mitre_limit=2)
    holds = np.zeros(len(polys), dtype=bool)
    holds[of[big][~shapely.is_empty(twice)]] = True
    return holds


def _dilated(eroded: np.ndarray, r: float, width: float) -> np.ndarray:
    """The second half of the opening: the eroded regions simplified and grown back by r,
    without the specks."""
    out = empty_regions(len(eroded))
    at = np.flatnonzero(~shapely.is_empty(eroded))
    if len(at):
        opened = elementwise(shapely.buffer, elementwise(shapely.simplify, eroded[at],
                                                         AREA_SIMPLIFY_MM), r, quad_segs=2)
        out[at] = [drop_specks(g, width) for g in opened]
    return out


def _body_lines(body_path: np.ndarray, s: SliceSettings) -> list[np.ndarray]:
    w = s.extrusion_width
    spacing = w / s.support_density
    n = len(body_path)
    angles = [np.full(n, s.support_line_angle)]
    if s.support_pattern == "grid":
        angles.append(angles[0] + 90.0)
    sets = [raster(body_path, a, spacing, 0.5 * w) for a in angles]
    return [np.concatenate([lines[i] for lines in sets]) for i in range(n)]


def _outlines(regions: np.ndarray) -> list[list[np.ndarray]]:
    """Closed exterior rings (first point not repeated) of every polygon, per layer."""
    out: list[list[np.ndarray]] = [[] for _ in range(len(regions))]
    polys, layer = shapely.get_parts(regions, return_index=True)
    keep = (shapely.get_type_id(polys) == 3) & ~shapely.is_empty(polys)
    polys, layer = polys[keep], layer[keep]
    if len(polys) == 0:
        return out
    rings = shapely.get_exterior_ring(polys)
    coords, ring = shapely.get_coordinates(rings, return_index=True)
    ends = np.flatnonzero(np.r_[ring[1:] != ring[:-1], True]) + 1
    for s, e, at in zip(np.r_[0, ends[:-1]], ends, layer):
        out[at].append(coords[s:e - 1])
    return out
