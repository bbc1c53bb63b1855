"""Bridges: skin over air that is anchored on two sides, printed as lines across the span.

A piece of a layer's overhang (slicer/supports.py: its section hanging past the section below,
less what support stands under) is a bridge when the layer below holds it on two sides: two
separate anchors (the section below, or support, within a line width of the piece), or one
anchor all round it (the ceiling of a hole). A strip of air left between the part and its
support (the xy clearance, where a hole's ceiling narrows to its apex) is held by both. The lines run from anchor to anchor: along the line between the two
largest anchors' centres, or, for a ceiling, across the shortest side of its smallest enclosing
rectangle. Anything else over air is an overhang (a cantilever): its outer wall slows down
(slicer/toolpath.py) and it needs support to stand.

The skin of each bridge, reaching a line width past the air onto its anchors, is rastered solid
at the bridge's own angle and taken out of the layer's ordinary skin.
"""
from __future__ import annotations

import math
from functools import partial
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely

from slicer import moves as mv
from slicer.distinct import sorted_distinct
from slicer.infill import raster
from slicer.paths import LayerPaths
from slicer.supports import empty_regions, robust_overlay
from slicer.workers import elementwise

# pieces of air smaller than this many line widths squared are section noise, not bridges
MIN_AREA_WIDTHS2 = 4.0


@dataclass(frozen=True)
class Bridges:
    air: np.ndarray  # object array per layer: the bridged air (walls over it are bridge lines)
    skin: np.ndarray  # per layer: the skin printed as bridge lines
    lines: list[np.ndarray]  # (B, 2, 2) bridge lines per layer


_difference = partial(robust_overlay, shapely.difference)
_intersection = partial(robust_overlay, shapely.intersection)
_union = partial(robust_overlay, shapely.union)


def no_bridges(n: int) -> Bridges:
    return Bridges(air=empty_regions(n), skin=empty_regions(n), lines=[np.zeros((0, 2, 2))
                                                             for _ in range(n)])


def plan_bridges(overhang: np.ndarray, sections: np.ndarray, skin_area: np.ndarray,
                 line_width: float, supported: np.ndarray | None = None) -> Bridges:
    """The bridges of every layer: `overhang` and `sections` are per-layer geometry arrays,
    `skin_area` where each layer's solid lines go, `supported` (optional) the air support
    stands under."""
    n = len(overhang)
    out = no_bridges(n)
    w = line_width
    air = overhang
    holding = np.empty(n, dtype=object)
    holding[1:] = np.asarray(sections, dtype=object)[:-1]
    holding[0] = shapely.MultiPolygon()
    if supported is not None:
        at = np.flatnonzero(~shapely.is_empty(air) & ~shapely.is_empty(supported))
        air = air.copy()
        air[at] = elementwise(_difference, air[at], supported[at])
        # a strip of air between the part and the support is held by both
        at = np.flatnonzero(~shapely.is_empty(supported))
        holding[at] = elementwise(_union, holding[at], supported[at])
    pieces, layer = shapely.get_parts(air, return_index=True)
    keep = ((shapely.get_type_id(pieces) == 3) & (layer > 0)
            & (shapely.area(pieces) >= MIN_AREA_WIDTHS2 * w * w))
    pieces, layer = pieces[keep], layer[keep]
    if len(pieces) == 0:
        return out
    reach = elementwise(shapely.buffer, pieces, w, quad_segs=4)
    below = holding[layer]
    anchors = elementwise(_intersection, reach, below)
    angles = np.full(len(pieces), np.nan)
    for k in range(len(pieces)):
        angles[k] = _bridge_angle(pieces[k], anchors[k], w)
    bridged = ~np.isnan(angles)
    if not bridged.any():
        return out
    pieces, layer, angles, reach = pieces[bridged], layer[bridged], angles[bridged], reach[bridged]
    skin = elementwise(_intersection, reach, np.asarray(skin_area, dtype=object)[layer])
    lines = raster(skin, angles, w, 0.5 * w)
    air_out, skin_out = empty_regions(n), empty_regions(n)
    for i in sorted_distinct(layer):
        at = layer == i
        air_out[i] = shapely.union_all(pieces[at])
        skin_out[i] = shapely.union_all(skin[at])
    per_layer = [np.zeros((0, 2, 2)) for _ in range(n)]
    for k, segs in enumerate(lines):
        if len(segs):
            per_layer[layer[k]] = np.concatenate([per_layer[layer[k]], segs])
    return Bridges(air=air_out, skin=skin_out, lines=per_layer)


def _bridge_angle(piece, anchor, w: float) -> float:
    """The raster angle (degrees) of a bridge over `piece`, or NaN when it is not one."""
    if anchor.is_empty:
        return math.nan
    parts = shapely.get_parts(anchor)
    parts = parts[(shapely.get_type_id(parts) == 3) & (shapely.area(parts) >= w * w)]
    if len(parts) >= 2:
        two = parts[np.argsort(shapely.area(parts))[-2:]]
        (x0, y0), (x1, y1) = shapely.get_coordinates(shapely.centroid(two))
        return math.degrees(math.atan2(y1 - y0, x1 - x0))
    if len(parts) == 1:
        filled = shapely.polygons(shapely.get_exterior_ring(parts[0]))
        if shapely.covers(shapely.buffer(filled, 1e-6), piece):  # a ceiling held all round
            return _short_side_angle(piece)
    return math.nan


def _short_side_angle(piece) -> float:
    """Direction of the shortest side of the piece's smallest enclosing rectangle."""
    rect = np.asarray(shapely.get_coordinates(shapely.oriented_envelope(piece)))
    if len(rect) < 4:
        return 0.0
    sides = np.diff(rect[:3], axis=0)
    short = sides[int(np.argmin(np.hypot(sides[:, 0], sides[:, 1])))]
    return math.degrees(math.atan2(short[1], short[0]))





_WALLS = np.zeros(256, bool)
_WALLS[[mv.WALL_OUTER, mv.WALL_INNER]] = True


def mark_hanging(pts: np.ndarray, kinds: np.ndarray, layer_of: np.ndarray,
                 layer_paths: Sequence[LayerPaths]) -> np.ndarray:
    """`kinds` with hanging wall moves turned into BRIDGE or OVERHANG (a new array)."""
    over = np.array([p.overhang for p in layer_paths] + [None], dtype=object)[:-1]
    has = np.array([g is not None for g in over])
    if not has.any():
        return kinds
    prev = np.concatenate([pts[:1], pts[:-1]])
    at = np.flatnonzero(_WALLS[kinds] & has[layer_of])
    at = at[at > 0]
    if len(at) == 0:
        return kinds
    mid = 0.5 * (pts[at] + prev[at])
    out = kinds.copy()
    shapely.prepare(over[has])
    hang = shapely.contains_xy(over[layer_of[at]], mid[:, 0], mid[:, 1])
    at, mid = at[hang], mid[hang]
    bridge_air = np.array([p.bridge_area for p in layer_paths] + [None], dtype=object)[:-1]
    on_bridge = np.zeros(len(at), bool)
    with_bridge = np.array([g is not None for g in bridge_air])
    if with_bridge.any():
        shapely.prepare(bridge_air[with_bridge])
        sel = with_bridge[layer_of[at]]
        on_bridge[sel] = shapely.contains_xy(bridge_air[layer_of[at[sel]]], mid[sel, 0],
                                             mid[sel, 1])
    out[at[on_bridge]] = mv.BRIDGE
    outer = ~on_bridge & (kinds[at] == mv.WALL_OUTER)
    out[at[outer]] = mv.OVERHANG
    return out
