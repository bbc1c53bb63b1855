"""The support's extrusion paths from the regions its lines fill (slicer/support_masks.py):
the raster lines of the sparse body and of the dense interface, and the loops round each
island."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely

from slicer.infill import raster
from slicer.layers import Layer
from slicer.settings import SliceSettings


def support_paths(body_path: np.ndarray, face_path: np.ndarray, layers: Sequence[Layer],
                  s: SliceSettings):
    """Per layer: body lines, interface lines, the loops round the body islands and those
    round the interface islands (the dense lines lie on the bed's grid, so the loops take the
    plastic out to the area's edge)."""
    w = s.extrusion_width
    n = len(layers)
    face_angles = np.full(n, s.support_line_angle) + np.where(np.arange(n) % 2 == 0, 90.0, 0.0)
    interface = raster(face_path, face_angles, w / s.support_interface_density, 0.5 * w)
    return (_body_lines(body_path, s), interface, _outlines(body_path),
            _outlines(face_path))


def interface_reach(layers: Sequence[Layer], s: SliceSettings) -> np.ndarray | None:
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
