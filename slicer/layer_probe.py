"""What the schedule asks of the part: section areas at many heights, and facet slopes.

One `Probe` per evaluation domain: the whole part, or the part inside a tolerance region's XY
box. Whole-part areas come from slicer.contours.section_areas (vectorised over z); a box needs
the section polygons, intersected with the box, so it costs one shapely operation per height and
is only asked for the heights inside its region.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from slicer.slope import SlopeProfile

Box = tuple[float, float, float, float]
AreaFn = Callable[[object, np.ndarray], np.ndarray]


def _default_section_areas() -> AreaFn:
    from slicer.contours import section_areas

    return section_areas


def _box_areas(mesh, zs: np.ndarray, box: Box) -> np.ndarray:
    import shapely
    from shapely.geometry import box as make_box

    from slicer.contours import slice_sections

    clip = make_box(*box)
    sections = slice_sections(mesh, zs)
    return np.array([shapely.intersection(_geometry(s), clip).area for s in sections], dtype=float)


def _geometry(section):
    """A shapely geometry from whatever slice_sections gives per height."""
    if hasattr(section, "geom_type"):
        return section
    for name in ("geometry", "polygons", "shape"):
        value = getattr(section, name, None)
        if value is not None and hasattr(value, "geom_type"):
            return value
    raise TypeError(f"slice_sections returned {type(section).__name__}, not a shapely geometry")


class Probe:
    """Section areas and steepest facets of the part, whole or inside an XY box."""

    def __init__(self, mesh, box: Box | None = None, section_areas: AreaFn | None = None):
        self.mesh = mesh
        self.box = box
        self._section_areas = section_areas
        self.slopes = SlopeProfile(mesh.triangles, mesh.normals, box)

    def areas(self, zs) -> np.ndarray:
        zs = np.asarray(zs, dtype=float)
        if zs.size == 0:
            return np.zeros(0)
        if self.box is not None:
            return _box_areas(self.mesh, zs, self.box)
        fn = self._section_areas or _default_section_areas()
        return np.asarray(fn(self.mesh, zs), dtype=float)

    def max_slope(self, lo, hi) -> np.ndarray:
        return self.slopes.max_slope(lo, hi)


class Probes:
    """One Probe per box, built on first use."""

    def __init__(self, mesh, section_areas: AreaFn | None = None):
        self.mesh = mesh
        self._section_areas = section_areas
        self._by_box: dict[Box | None, Probe] = {}

    def __getitem__(self, box: Box | None) -> Probe:
        if box not in self._by_box:
            self._by_box[box] = Probe(self.mesh, box, self._section_areas)
        return self._by_box[box]
