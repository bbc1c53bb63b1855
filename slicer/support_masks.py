"""The support's areas on a raster (slicer/support_raster.py): the columns of air carried down
under each overhang, those standing on the bed, the clearances to the part, the interface and
body split and their opening, each a bitwise operation over all the layers (only the columns'
recursions go layer by layer, on one layer's pixels at a time)."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely

from slicer.layers import Layer
from slicer.settings import SliceSettings
from slicer.support_geometry import AREA_SIMPLIFY_MM, MIN_AREA_WIDTHS2, empty_regions
from slicer.support_raster import (Grid, grid_around, grown, layer_bits, layer_counts, layers_shifted,
                                   rasterize, shrunk)
from slicer.support_trace import traced


@dataclass(frozen=True)
class SupportAreas:
    """Per layer: where support goes (as polygons only on the layers asked for), its area in
    mm2, and the regions its body and interface lines fill (the plastic kept half a line
    inside the area, narrow bits opened away)."""

    area: np.ndarray
    area_mm2: np.ndarray
    body: np.ndarray
    interface: np.ndarray


def support_areas(footprints: np.ndarray, parts: np.ndarray, layers: Sequence[Layer],
                  reach: np.ndarray | None, s: SliceSettings,
                  outlined: np.ndarray) -> SupportAreas:
    """The support of every layer under the `footprints` (slicer/supports.py), with `reach`
    (slicer/support_paths.interface_reach) splitting interface from body; the area's polygons
    are made on the layers `outlined` (bool per layer) only: tracing the area of every layer
    would cost more than the rest, and only the bridges read it, under their overhangs."""
    n = len(layers)
    has = ~shapely.is_empty(footprints)
    if not has.any():
        return SupportAreas(empty_regions(n), np.zeros(n), empty_regions(n), empty_regions(n))
    w = s.extrusion_width
    # the columns lie under the footprints; the area is at most a line width wider; the part
    # beside it matters up to the xy gap away
    margin = w + s.support_xy_distance + 1.0
    grid = grid_around(shapely.bounds(footprints[has]), margin, n)
    p = grid.pixel
    box = shapely.box(grid.x0 - margin, grid.y0 - margin, grid.x0 + grid.cols * p + margin,
                      grid.y0 + grid.rows * p + margin)
    near = shapely.clip_by_rect(parts, *shapely.bounds(box))
    part_bits = rasterize(near, grid)
    columns = _columns(rasterize(footprints, grid), part_bits, grid)
    if s.support == "buildplate":
        hulls = None
        if s.support_in_holes:
            hulls = rasterize(shapely.convex_hull(near), grid)
        columns = _standing_on_bed(columns, hulls, grid)
    area = grown(columns, w / p)
    for k in range(1, s.support_z_gap_layers + 1):
        area &= ~layers_shifted(part_bits, k, grid) & ~layers_shifted(part_bits, -k, grid)
    # the xy gap, and a pixel more: a pixel centre next to the part's edge may lie that far
    # inside it (walls too thin to hold a pixel centre print nothing either)
    area &= ~grown(part_bits, s.support_xy_distance / p + 1.0)
    r = 0.5 * w
    # the opening's radius plus the plastic's inset, and half a pixel: a digital disc of radius
    # d keeps a strip floor(d) pixels either side of a centre, 2 floor(d) + 1 pixels wide
    depth = r + 0.5 * w + AREA_SIMPLIFY_MM + 0.5 * p
    if reach is None:
        body, face = area, None
    else:
        offset = reach - np.arange(n)
        if (offset[:-8] == offset[0]).all() and 0 < offset[0] < 8:  # uniform layers
            rising = layers_shifted(columns, int(offset[0]), grid)
            rising[-2:] = _rising(columns, reach, grid, since=8 * (len(rising) - 2))[-2:]
        else:
            rising = _rising(columns, reach, grid)
        body, face = area & rising, area & ~rising
    body = grown(shrunk(body, depth / p, grid), r / p)
    # the area handed on (the bridges take the air over it as held) a pixel wider: its pixel
    # centres keep the xy gap and half a pixel more, its edge the xy gap less half a pixel
    masks = [grown(area, 1.0) & layer_bits(outlined, grid), body]
    if face is not None:
        masks.append(grown(shrunk(face, depth / p, grid), r / p))
    polys = [_without_specks(traced(m, grid), MIN_AREA_WIDTHS2 * w * w) for m in masks]
    return SupportAreas(polys[0], layer_counts(area, grid) * p * p, polys[1],
                        polys[2] if face is not None else empty_regions(n))


def _without_specks(regions: np.ndarray, least: float) -> np.ndarray:
    """`regions` without their polygons smaller than `least` (mm2): they would print as
    blobs, not support."""
    polys, layer = shapely.get_parts(regions, return_index=True)
    keep = shapely.area(polys) >= least
    if not keep.any():  # (shapely makes an empty array of no polygons, whatever `out` is)
        return empty_regions(len(regions))
    return shapely.multipolygons(polys[keep], indices=layer[keep],
                                 out=empty_regions(len(regions)))


def _bit(stack: np.ndarray, j: int) -> np.ndarray:
    """Layer j of a Stack as a 0/1 uint8 image."""
    return (stack[j >> 3] >> (j & 7)) & 1


def _columns(footprints: np.ndarray, solid: np.ndarray, grid: Grid) -> np.ndarray:
    """C_j = (C_(j+1) | O_(j+1)) - S_j, top down (slicer/supports.py), as a Stack."""
    out = grid.empty()
    carried = np.zeros((grid.rows, grid.cols), dtype=np.uint8)
    for j in range(grid.layers - 2, -1, -1):
        carried |= _bit(footprints, j + 1)
        carried &= _bit(solid, j) ^ 1
        out[j >> 3] |= carried << (j & 7)
    return out


def _standing_on_bed(columns: np.ndarray, hulls: np.ndarray | None, grid: Grid) -> np.ndarray:
    """The columns standing on what is kept of the layer below (a pixel's slack either way),
    or inside the section's convex hull (its horizontal holes), bottom up, as a Stack."""
    out = grid.empty()
    below = _bit(columns, 0)
    out[0] |= below
    for j in range(1, grid.layers):
        slack = below.copy()
        slack[1:] |= below[:-1]
        slack[:-1] |= below[1:]
        slack[:, 1:] |= below[:, :-1]
        slack[:, :-1] |= below[:, 1:]
        if hulls is not None:
            slack |= _bit(hulls, j)
        below = _bit(columns, j) & slack
        out[j >> 3] |= below << (j & 7)
    return out


def _rising(columns: np.ndarray, reach: np.ndarray, grid: Grid, since: int = 0) -> np.ndarray:
    """Layer j (from `since` on) of the result is layer reach[j] of `columns`."""
    out = grid.empty()
    for j in range(since, grid.layers):
        out[j >> 3] |= _bit(columns, int(reach[j])) << (j & 7)
    return out
