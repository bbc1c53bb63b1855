"""Skins: where each layer must be solid because empty space is near above or below.

A point of layer i's inner region is sparse only when every layer whose z range reaches into the
`bottom_thickness` mm below layer i's bottom, and every layer reaching into the `top_thickness`
mm above its top, has inner region there too; everything else is solid skin. The bands are
measured in mm over the layers' actual bottoms and tops, so a schedule of 0.05 mm layers gets
four times as many skin layers as one of 0.2 mm and the skin stays as thick. Below the first
layer is the bed and above the last is air: a band reaching past either end makes the whole layer
solid. Using the neighbours' inner regions (not their outlines) puts skin where a sloped wall
leaves the inside of the layer above exposed, as CuraEngine does.

The bands are runs of consecutive layers, so their intersection is a range query: a sparse table
of intersections (levels of 1, 2, 4, ... layers, each level one vectorised shapely call over all
layers) answers any band with two lookups, instead of intersecting band-length layers per layer.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely

from slicer.distinct import sorted_distinct
from slicer.layers import Layer
from slicer.repeats import same_objects
from slicer.workers import elementwise

# Heights closer than this are the same height: a band ending within it of a layer boundary
# does not reach the next layer.
Z_EPS = 1e-6
# The snap-rounding grid (mm) of the overlay fallback.
OVERLAY_GRID = 1e-6
# mm: in the skin bands, a region within this of covering another covers it. Layers of a
# straight stretch share their outline up to float noise, which defeats `covers` and makes
# the overlay node two copies of every edge; what this leaves out of the intersection is a
# sliver that the skin's opening (MIN_SKIN_WIDTHS) removes anyway.
NEAR_COVER_MM = 1e-4


def skin_bands(layers: Sequence[Layer], bottom_thickness: float, top_thickness: float):
    """Per layer, the inclusive index ranges of the layers below and above it that its skin
    bands reach into, and whether a band runs past the bed or the top of the stack.

    Returns (below_lo, above_hi, solid): the band below layer i is layers below_lo[i] .. i-1,
    the band above is i+1 .. above_hi[i] (either may be empty), and solid[i] is True when a band
    passes the first or the last layer, i.e. meets the bed or the air above the part.
    """
    bottoms = np.array([layer.bottom for layer in layers], dtype=float)
    tops = np.array([layer.top for layer in layers], dtype=float)
    if len(layers) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, np.zeros(0, dtype=bool)
    # the lowest layer whose top rises above (bottom_i - T) reaches into the band below ...
    below_lo = np.searchsorted(tops, bottoms - bottom_thickness + Z_EPS, side="right")
    # ... and the highest layer whose bottom lies under (top_i + T) reaches into the band above
    above_hi = np.searchsorted(bottoms, tops + top_thickness - Z_EPS, side="left") - 1
    solid = np.zeros(len(layers), dtype=bool)
    if bottom_thickness > 0:
        solid |= bottoms - bottom_thickness < bottoms[0] - Z_EPS
    if top_thickness > 0:
        solid |= tops + top_thickness > tops[-1] + Z_EPS
    index = np.arange(len(layers))
    return np.minimum(below_lo, index), np.maximum(above_hi, index), solid


def solid_regions(inner: Sequence, layers: Sequence[Layer], bottom_thickness: float,
                  top_thickness: float, min_width: float = 0.0,
                  wanted: np.ndarray | None = None) -> np.ndarray:
    """The solid (skin) part of each layer's inner region, as an object array of geometries.

    Skin narrower than `min_width` is dropped (a morphological opening): a hairline of skin
    along a nearly vertical wall is noise of the sections, not a surface to close. Only the
    `wanted` layers (a mask) get theirs when it is given; the others are there for the bands.
    """
    n = len(layers)
    if len(inner) != n:
        raise ValueError(f"{len(inner)} inner regions for {n} layers")
    regions = np.empty(n, dtype=object)
    regions[:] = list(inner)
    lo, hi, solid = skin_bands(layers, bottom_thickness, top_thickness)
    skin = np.empty(n, dtype=object)
    skin[:] = shapely.MultiPolygon()
    if wanted is not None:
        solid &= wanted
    skin[solid] = regions[solid]
    # the band below, the layer itself and the band above are one run of layers: what has
    # material all through them is the intersection over the run
    banded = ~solid & (hi > lo) & (True if wanted is None else wanted)
    if banded.any():
        table = _IntersectionTable(regions, int((hi - lo + 1)[banded].max()))
        covered = table.query(lo[banded], hi[banded])
        skin[banded] = subtract_regions(regions[banded], covered)
        if min_width > 0:
            skin[banded] = drop_narrow(skin[banded], min_width)
    return skin


def drop_narrow(regions: np.ndarray, min_width: float, grow: float = 0.0) -> np.ndarray:
    """The regions without their parts narrower than `min_width` (a morphological opening),
    then grown by `grow`. The opening rounds corners inward only and is clipped back inside."""
    r = 0.5 * min_width
    opened = elementwise(shapely.buffer,
                         elementwise(shapely.buffer, regions, -r, join_style="mitre",
                                     mitre_limit=2.0),
                         r + grow, join_style="mitre", mitre_limit=2.0)
    if grow > 0:
        return opened
    return intersect_regions(opened, regions, near=NEAR_COVER_MM)


def intersect_regions(a: np.ndarray, b: np.ndarray, near: float = 0.0) -> np.ndarray:
    """a & b elementwise; where one covers the other (prismatic parts: neighbouring layers
    alike) the answer is the smaller one, found without an overlay. With `near` > 0, one
    within `near` mm of covering the other counts as covering it (see _IntersectionTable)."""
    out = np.empty(len(a), dtype=object)
    b_inside = same_objects(a, b)  # a repeated layer's region (slicer/repeats.py)
    shapely.prepare(a[~b_inside])
    b_inside[~b_inside] = shapely.covers(a[~b_inside], b[~b_inside])
    out[b_inside] = b[b_inside]
    rest = ~b_inside
    shapely.prepare(b[rest])
    a_inside = np.zeros(len(a), dtype=bool)
    a_inside[rest] = shapely.covers(b[rest], a[rest])
    out[a_inside] = a[a_inside]
    rest &= ~a_inside
    if near > 0 and rest.any():
        box_a, box_b = shapely.bounds(a), shapely.bounds(b)
        for x, y, bx, by in ((a, b, box_a, box_b), (b, a, box_b, box_a)):  # y near inside x
            # only a box inside the other's grown box can be within `near` of covering
            at = np.flatnonzero(rest & (by[:, :2] >= bx[:, :2] - near).all(axis=1)
                                & (by[:, 2:] <= bx[:, 2:] + near).all(axis=1))
            grown = elementwise(shapely.buffer, x[at], near, join_style="mitre",
                                mitre_limit=2.0)
            shapely.prepare(grown)
            inside = at[shapely.covers(grown, y[at])]
            out[inside] = y[inside]
            rest[inside] = False
    out[rest] = _overlay(shapely.intersection, a[rest], b[rest])
    return out


def subtract_regions(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a - b elementwise, with nothing left where b covers a (no overlay for those)."""
    out = np.empty(len(a), dtype=object)
    out[:] = shapely.MultiPolygon()
    rest = ~same_objects(a, b)
    shapely.prepare(b[rest])
    rest[rest] = ~shapely.covers(b[rest], a[rest])
    out[rest] = _overlay(shapely.difference, a[rest], b[rest])
    return out


def _overlay(op, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """op(a, b) vectorised; should GEOS's floating overlay give up on a nearly coincident pair
    (it very rarely does), that pair is redone on a 1 nm grid, which always succeeds."""
    try:
        return elementwise(op, a, b)
    except shapely.errors.GEOSException:
        out = np.empty(len(a), dtype=object)
        for i, (x, y) in enumerate(zip(a, b)):
            try:
                out[i] = op(x, y)
            except shapely.errors.GEOSException:
                out[i] = op(x, y, grid_size=OVERLAY_GRID)
        return out


class _IntersectionTable:
    """Sparse table: level j, entry i is the intersection of regions i .. i + 2**j - 1."""

    def __init__(self, regions: np.ndarray, max_run: int):
        self.levels = [regions]
        span = 1
        while 2 * span <= max_run:
            prev = self.levels[-1]
            self.levels.append(intersect_regions(prev[:len(prev) - span], prev[span:],
                                                 near=NEAR_COVER_MM))
            span *= 2

    def query(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Intersection of regions lo .. hi (inclusive, hi >= lo) for each pair, vectorised."""
        out = np.empty(len(lo), dtype=object)
        level = np.floor(np.log2(hi - lo + 1)).astype(np.int64)
        for j in sorted_distinct(level):
            at = level == j
            table = self.levels[j]
            # two overlapping runs of 2**j cover lo .. hi; intersection does not mind the overlap
            out[at] = intersect_regions(table[lo[at]], table[hi[at] - 2 ** j + 1],
                                        near=NEAR_COVER_MM)
        return out
