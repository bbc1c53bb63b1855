"""First-layer adhesion: `adhesion = skirt | brim | none`, the loops printed before the part's
first layer.

- skirt: `skirt_loops` loops around the convex hull of everything on the bed (walls and any
  support), the first line's centre `skirt_distance` mm off the outline; it primes the nozzle and shows the bed's level. A loop
  that would leave the bed is left out (it is only a primer).
- brim: lines touching the part's outline, outward for `brim_width` mm (round(brim_width / line
  width) lines, at least one), around the outside only (not in holes), so a part with a small
  footprint or sharp corners stays down. A brim is part of the print: one that leaves the bed
  is refused by the build-volume check (slicer/limits.py), not dropped.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely

from slicer.limits import bed_bounds
from slicer.paths import LayerPaths
from slicer.settings import MachineSpec, SliceSettings


def adhesion_loops(paths: LayerPaths, settings: SliceSettings,
                   machine: MachineSpec) -> list[np.ndarray]:
    """The first layer's skirt or brim loops, outermost first, as open (N, 2) rings."""
    if settings.adhesion == "brim":
        return brim_loops(paths, settings)
    if settings.adhesion == "skirt" and settings.skirt_loops:
        return skirt_loops(first_layer_outline(paths), settings, machine)
    return []


def first_layer_outline(paths: LayerPaths) -> list[np.ndarray]:
    """The points the skirt goes around: the walls and any support on the bed."""
    pts = [np.asarray(w.points, float) for w in paths.walls]
    pts += [np.asarray(p, float) for p in paths.support_loops + paths.support_interface_loops]
    pts += [s.reshape(-1, 2) for s in (paths.support, paths.support_interface) if len(s)]
    return pts


def skirt_loops(outline: Sequence[np.ndarray], settings: SliceSettings,
                machine: MachineSpec) -> list[np.ndarray]:
    """Skirt loops around the first layer's convex hull, outermost first, those on the bed."""
    if not outline:
        return []
    hull = shapely.MultiPoint(np.concatenate(outline)).convex_hull
    width = settings.extrusion_width
    x0, y0, x1, y1 = bed_bounds(machine)
    loops = []
    for k in reversed(range(settings.skirt_loops)):
        # the walls' points are half a line inside the outline
        ring = hull.buffer(settings.skirt_distance + (k + 0.5) * width, quad_segs=4)
        if ring.geom_type != "Polygon" or ring.is_empty:
            continue
        coords = np.asarray(ring.exterior.coords)[:-1]
        if (coords[:, 0].min() >= x0 and coords[:, 1].min() >= y0
                and coords[:, 0].max() <= x1 and coords[:, 1].max() <= y1):
            loops.append(coords)
    return loops


def brim_loops(paths: LayerPaths, settings: SliceSettings) -> list[np.ndarray]:
    """Brim lines around the outside of the first layer's outer walls, outermost first."""
    w = settings.extrusion_width
    outer = [shapely.Polygon(loop.points) for loop in paths.walls
             if loop.depth == 0 and len(loop.points) >= 3]
    outer += [shapely.Polygon(p) for p in paths.support_loops if len(p) >= 3]
    if not outer or settings.brim_width <= 0:
        return []
    # an outer wall's centre line is half a line inside the outline: the first brim line's
    # centre is half a line outside it, a line width further out
    shape = shapely.union_all(shapely.make_valid(np.array(outer, dtype=object)))
    filled = shapely.union_all([shapely.Polygon(p.exterior) for p in shapely.get_parts(shape)
                                if p.geom_type == "Polygon"])
    count = max(1, round(settings.brim_width / w))
    rings = shapely.buffer(filled, w * np.arange(1, count + 1), join_style="mitre",
                           mitre_limit=2.0)  # square corners stay square, held down too
    loops = []
    for ring in rings[::-1]:
        for part in shapely.get_parts(ring):
            if part.geom_type == "Polygon" and not part.is_empty:
                loops.append(np.asarray(part.exterior.coords)[:-1])
    return loops
