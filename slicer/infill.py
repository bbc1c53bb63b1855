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

from slicer.settings import SliceSettings
from slicer.workers import elementwise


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
    lines, line_layer = _scan_lines(geoms, filled, along, normal, spacing)
    if len(lines) == 0:
        return out
    present = np.unique(line_layer)
    grids = shapely.multilinestrings(lines, indices=np.searchsorted(present, line_layer))
    clipped = elementwise(shapely.intersection, grids, geoms[present])

    parts, part_grid = shapely.get_parts(clipped, return_index=True)
    is_line = (shapely.get_type_id(parts) == 1) & ~shapely.is_empty(parts)  # not touch points
    parts, part_grid = parts[is_line], part_grid[is_line]
    if len(parts) == 0:
        return out
    # a clipped straight line may carry extra collinear vertices where it crossed a polygon
    # vertex; its ends are the segment
    coords, coord_part = shapely.get_coordinates(parts, return_index=True)
    last = np.flatnonzero(np.r_[coord_part[1:] != coord_part[:-1], True])
    first = np.r_[0, last[:-1] + 1]
    seg = np.stack([coords[first], coords[last]], axis=1)
    layer = present[part_grid]
    keep = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1) >= max(min_length, 1e-9)
    # a grid line that happens to run along the region's edge is clipped to that edge: it is
    # no fill, and its midpoint is the only one not strictly inside
    mid = 0.5 * (seg[:, 0] + seg[:, 1])
    shapely.prepare(geoms)
    keep &= shapely.contains_xy(geoms[layer], mid[:, 0], mid[:, 1])
    seg, layer = seg[keep], layer[keep]
    seg, layer = _zigzag(seg, layer, along, normal, spacing)
    bounds = np.searchsorted(layer, np.arange(n + 1))
    for i in np.unique(layer):
        out[i] = seg[bounds[i]:bounds[i + 1]]
    return out


def _scan_lines(geoms, filled, along, normal, spacing):
    """Every grid line crossing each region's box, as LineStrings tagged with their layer."""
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
    if len(layer) == 0:
        return np.empty(0, dtype=object), layer
    first = np.repeat(np.cumsum(counts) - counts, counts)
    k = np.repeat(k_lo, counts) + (np.arange(len(layer)) - first)
    row = np.repeat(np.arange(len(idx)), counts)
    # a margin past the box so no line ends exactly on the region's edge
    u_lo, u_hi = u.min(1)[row] - 1.0, u.max(1)[row] + 1.0
    offset = ((k + 0.5) * spacing)[:, None] * normal[layer]
    start = offset + u_lo[:, None] * along[layer]
    end = offset + u_hi[:, None] * along[layer]
    return shapely.linestrings(np.stack([start, end], axis=1)), layer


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
