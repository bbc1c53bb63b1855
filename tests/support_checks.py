"""Overhang checks made from the G-code alone (slicer/gcode_reader.py), for the support tests.

From the text: each layer's extrusion as segments with their `;TYPE:`, the layer's footprint
(the region its outer wall loops enclose, even-odd, grown by half a line to the outline), and
the support material (support and interface lines, grown by half a line and closed over the
interface spacing). A part line hangs where it lies more than h * tan(angle) past the
footprint of the layer below; it must then be a bridge line or lie within h * tan(angle) of
support material at most `max_gap_layers` + 1 layers below.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import reduce
from pathlib import Path

import numpy as np
import shapely

from slicer import moves as mv
from slicer.gcode_reader import read_moves

PART_KINDS = (mv.WALL_OUTER, mv.WALL_INNER, mv.INFILL, mv.SKIN, mv.BRIDGE, mv.OVERHANG)
OUTER_KINDS = (mv.WALL_OUTER, mv.OVERHANG, mv.BRIDGE)


@dataclass
class GcodeLayer:
    z: float
    height: float
    segments: np.ndarray  # (N, 2, 2)
    kinds: np.ndarray  # (N,)
    footprint: object  # shapely geometry
    support: object  # shapely geometry of the support material on this layer


def read_layers(path: str | Path, line_width: float = 0.4) -> list[GcodeLayer]:
    moves, _meta = read_moves(path)
    d = np.diff(moves["e"])
    xy = np.stack([moves["x"], moves["y"]], axis=1)
    seg = np.stack([xy[:-1], xy[1:]], axis=1)
    moved = np.hypot(*(seg[:, 1] - seg[:, 0]).T) > 1e-9
    extruding = (d > 0) & moved
    kinds = moves["kind"][1:]
    layers = moves["layer"][1:]
    out: list[GcodeLayer] = []
    prev_z = 0.0
    for n in np.unique(layers[extruding & (layers >= 0)]):
        at = np.flatnonzero(extruding & (layers == n))
        z = float(np.median(moves["z"][1:][at]))
        sup = at[np.isin(kinds[at], mv.SUPPORT_KINDS)]
        part = at[np.isin(kinds[at], PART_KINDS)]
        out.append(GcodeLayer(z=z, height=z - prev_z, segments=seg[part], kinds=kinds[part],
                              footprint=_footprint(seg, kinds, extruding, at, line_width),
                              support=_support_material(seg[sup], line_width)))
        prev_z = z
    return out


def _footprint(seg, kinds, extruding, at, w):
    """The region enclosed by the layer's closed outer wall strokes, grown by half a line."""
    loops = []
    # strokes: runs of consecutive extruding moves
    breaks = np.flatnonzero(np.diff(at) != 1) + 1
    for run in np.split(at, breaks):
        if not np.isin(kinds[run], OUTER_KINDS).any() or not np.isin(
                kinds[run], (mv.WALL_OUTER, mv.OVERHANG)).any():
            continue
        pts = np.concatenate([seg[run, 0], seg[run[-1:], 1]])
        if len(pts) >= 4 and np.hypot(*(pts[0] - pts[-1])) < 1e-3:
            poly = shapely.make_valid(shapely.Polygon(pts))
            loops.append(poly)
    if not loops:
        return shapely.Polygon()
    region = reduce(shapely.symmetric_difference, loops)
    return shapely.buffer(region, 0.5 * w, quad_segs=4)


def _support_material(segments, w):
    if len(segments) == 0:
        return shapely.Polygon()
    lines = shapely.multilinestrings(list(segments))
    grown = shapely.buffer(lines, 0.5 * w, quad_segs=2)
    # the interface's lines lie a bit more than a line apart: the plastic closes that gap
    return shapely.buffer(shapely.buffer(grown, 0.3 * w), -0.3 * w)


@dataclass
class Hang:
    layer: int
    z: float
    length: float  # mm of part line hanging without support or bridge


def unsupported_hangs(layers: list[GcodeLayer], angle_deg: float = 55.0,
                      max_gap_layers: int = 1, tolerance: float = 0.0) -> list[Hang]:
    """Per layer, the length of part lines hanging past the layer below with neither support
    under them nor bridge type."""
    t = math.tan(math.radians(angle_deg))
    out = []
    for i in range(1, len(layers)):
        lay = layers[i]
        if len(lay.segments) == 0:
            continue
        reach = lay.height * t + tolerance
        held = shapely.buffer(layers[i - 1].footprint, reach, quad_segs=4)
        below = [layers[k].support for k in range(max(0, i - 1 - max_gap_layers), i)]
        sup = shapely.union_all(below)
        if not sup.is_empty:
            held = shapely.union(held, shapely.buffer(sup, reach, quad_segs=4))
        keep = lay.kinds != mv.BRIDGE
        if not keep.any():
            continue
        lines = shapely.multilinestrings(list(lay.segments[keep]))
        hanging = shapely.difference(lines, held)
        length = float(shapely.length(hanging))
        if length > 0:
            out.append(Hang(i, lay.z, length))
    return out


def min_support_gap(layers: list[GcodeLayer], line_width: float = 0.4) -> float:
    """The smallest distance between support material and part material on any layer."""
    gap = math.inf
    for lay in layers:
        if lay.support.is_empty or len(lay.segments) == 0:
            continue
        part = shapely.buffer(shapely.multilinestrings(list(lay.segments)), 0.5 * line_width,
                              quad_segs=2)
        gap = min(gap, float(shapely.distance(part, lay.support)))
    return gap
