"""What the region stages (perimeters, infill, skins) hand to the toolpath stage, per layer.

Geometry only, in bed coordinates (mm). Ordering, travel, retraction and extrusion amounts are
the toolpath stage's business; thickness comes from `layer`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from slicer.layers import Layer


def _no_segments() -> np.ndarray:
    return np.zeros((0, 2, 2))


@dataclass(frozen=True)
class Loop:
    points: np.ndarray  # (N, 2) closed polygon, first point not repeated at the end
    kind: int  # slicer.moves.WALL_OUTER or WALL_INNER
    island: int  # which island of the section it belongs to (for ordering)
    depth: int  # 0 = outermost wall of its boundary, 1 = next one in, ...


@dataclass(frozen=True)
class LayerPaths:
    index: int
    layer: Layer
    walls: list[Loop] = field(default_factory=list)
    infill: np.ndarray = field(default_factory=_no_segments)  # (M, 2, 2) sparse raster lines
    skin: np.ndarray = field(default_factory=_no_segments)  # (K, 2, 2) solid top/bottom lines
    infill_angle: float = 0.0  # degrees, for previews and tests
    bridges: np.ndarray = field(default_factory=_no_segments)  # (B, 2, 2) skin over air
    bridge_area: object = None  # shapely geometry of the bridged air, or None
    overhang: object = None  # shapely geometry of the section over air, or None
    support: np.ndarray = field(default_factory=_no_segments)  # (S, 2, 2) sparse support body
    support_loops: list = field(default_factory=list)  # closed (N, 2) support outlines
    support_interface: np.ndarray = field(default_factory=_no_segments)  # (I, 2, 2) dense
    support_interface_loops: list = field(default_factory=list)  # closed (N, 2) outlines
    thin_walls: list = field(default_factory=list)  # open (N, 2) centre lines of thin walls
    thin_widths: np.ndarray = field(default_factory=lambda: np.zeros(0))  # mm, one per line
    too_thin: object = None  # shapely geometry of walls too thin to print, or None
