"""Support: where each layer needs material under the part above, and the lines that fill it.

Per layer i the overhang is the part of the section hanging more than t_i * tan(angle) past
the section below (the angle from vertical, t_i the layer's own thickness, so adaptive layers
get the same slope limit as uniform ones). It is carried down the layers as columns of air,
each column stopping where it meets the part: C_j = (C_{j+1} | O_{j+1}) - S_j. That recursion is
the one sequential step (a column cannot know where it ends before the layer below is known).

Modes: `buildplate` keeps the columns that reach the bed (R_j = C_j & R_{j-1}, bottom up), plus,
with `support_in_holes`, the columns inside the section's convex hull, which stand on the part
in its horizontal holes (the paper's Design B was printed "with a support structure in the
holes"); `everywhere` keeps every column. The support stays `support_z_gap_layers` layers below
the part and above any part it stands on, and `support_xy_distance` mm beside it (after the
columns are grown a line width outwards, so thin slivers of slope still hold a line); the extruded
lines are kept half a line inside the area, so the plastic keeps that clearance too.

The top `support_interface_thickness` mm under the part are dense interface lines (crossing the
body lines) with a loop round each island, the rest is the sparse body (`lines`, stacking
layer on layer like walls, or `grid`) with one loop around each island so narrow columns
still stand (slicer/support_paths.py).

The overhangs are polygons (the bridges and the walls read them); from the columns on,
everything is planned on a raster of all the layers (slicer/support_masks.py): support is a
means, and its columns under a gentle slope, nearly the same outline layer after layer, were
GEOS's worst case.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely

from slicer import moves as mv
from slicer.layers import Layer
from slicer.settings import MachineSpec, SliceSettings
from slicer.support_geometry import difference, empty_regions, intersection, robust_overlay
from slicer.support_masks import support_areas
from slicer.support_paths import interface_reach, support_paths
from slicer.workers import current_jobs, elementwise, in_background

__all__ = ["SupportPlan", "SupportUsage", "empty_regions", "no_support", "overhang_regions",
           "plan_overhangs_and_supports", "plan_supports", "robust_overlay", "support_usage"]

# Section simplification (mm) for the support geometry: far below the xy clearance.
SIMPLIFY_MM = 0.02


@dataclass(frozen=True)
class SupportPlan:
    """Per layer: the support areas and their extrusion paths (bed mm)."""

    overhang: np.ndarray  # object array: the part of each section needing support below it
    # object array: where support material goes (clearances applied), made only on the layers
    # the z gap under an overhang (what the bridges read: slicer/regions.py); empty elsewhere
    area: np.ndarray
    area_mm2: np.ndarray  # the support's area on every layer
    body: list[np.ndarray]  # (M, 2, 2) sparse lines per layer
    interface: list[np.ndarray]  # (K, 2, 2) dense lines per layer
    loops: list[list[np.ndarray]]  # closed (N, 2) outlines around the body islands per layer
    interface_loops: list[list[np.ndarray]]  # and around the interface islands: the dense
    # lines lie on the bed's grid, so this is what takes the plastic out to the area's edge

    def volume_mm3(self, layers: Sequence[Layer], line_width: float) -> float:
        """Plastic in the support: line length x width x layer thickness."""
        total = 0.0
        for i, layer in enumerate(layers):
            length = _segment_length(self.body[i]) + _segment_length(self.interface[i])
            length += sum(_loop_length(p) for p in self.loops[i] + self.interface_loops[i])
            total += length * line_width * layer.thickness
        return total


@dataclass(frozen=True)
class SupportUsage:
    """What the support of a sliced job costs: it is material and machine time like the part's
    (the paper's cost model counts support material in Cr, and its time in Cm)."""

    volume_cm3: float
    grams: float
    seconds: float


def support_usage(moves: np.ndarray, move_times: np.ndarray, machine: MachineSpec,
                  settings: SliceSettings) -> SupportUsage:
    """Filament and time of the support rows of a move array (travel to and within the
    support is counted with the part)."""
    is_support = np.isin(moves["kind"], mv.SUPPORT_KINDS)
    de = np.diff(moves["e"], prepend=moves["e"][:1])
    mm = float(de[is_support].sum())
    cm3 = mm * math.pi * machine.filament_diameter ** 2 / 4 / 1000.0
    return SupportUsage(cm3, cm3 * settings.material_density,
                        float(np.asarray(move_times)[is_support].sum()))


def no_support(n: int) -> SupportPlan:
    empty = empty_regions(n)
    return SupportPlan(overhang=empty, area=empty.copy(), area_mm2=np.zeros(n),
                       body=[np.zeros((0, 2, 2)) for _ in range(n)],
                       interface=[np.zeros((0, 2, 2)) for _ in range(n)],
                       loops=[[] for _ in range(n)], interface_loops=[[] for _ in range(n)])


def overhang_regions(sections: np.ndarray, layers: Sequence[Layer],
                     angle_deg: float) -> np.ndarray:
    """Per layer, its section hanging more than t * tan(angle) past the section below."""
    n = len(layers)
    out = empty_regions(n)
    if n < 2:
        return out
    reach = np.array([layer.thickness for layer in layers[1:]]) * math.tan(math.radians(angle_deg))
    below = elementwise(shapely.buffer, sections[:-1], reach, quad_segs=4, join_style="mitre",
                        mitre_limit=2)
    shapely.prepare(below)
    inside = shapely.covers(below, sections[1:])
    rest = np.flatnonzero(~inside & ~shapely.is_empty(sections[1:]))
    out[rest + 1] = elementwise(difference, sections[1:][rest], below[rest])
    return out


def plan_overhangs_and_supports(sections: Sequence, layers: Sequence[Layer],
                                settings: SliceSettings) -> tuple[np.ndarray, SupportPlan]:
    """Per layer the section over air, and the support plan (empty when support is off).

    With more than one worker the plan is made on a thread of its own (slicer.workers
    .in_background) while the caller goes on: the region stages need it only for the bridges
    and their result, and the columns' recursion, one thread's work, then runs beside theirs.
    Reading any field of the plan waits for it (so a "supports" stage timing shows only the
    overhangs). The thread reads only geometries of its own: the footprints are made first."""
    parts = _simplified(sections)
    overhang = overhang_regions(parts, layers, settings.support_angle)
    if settings.support == "off" or len(layers) < 2:
        return overhang, no_support(len(layers))
    footprints = _footprints(overhang, parts, layers, settings.support_angle)
    if current_jobs() <= 1:
        return overhang, _plan(overhang, footprints, parts, layers, settings)
    return overhang, _PlanInProgress(in_background(_plan, overhang, footprints, parts, layers,
                                                   settings))


def plan_supports(sections: Sequence, layers: Sequence[Layer], settings: SliceSettings,
                  overhang: np.ndarray | None = None,
                  parts: np.ndarray | None = None) -> SupportPlan:
    """The support of every layer (nothing when `settings.support` is "off")."""
    n = len(layers)
    if settings.support == "off" or n < 2:
        return no_support(n)
    if parts is None:
        parts = _simplified(sections)
    if overhang is None:
        overhang = overhang_regions(parts, layers, settings.support_angle)
    return _plan(overhang, _footprints(overhang, parts, layers, settings.support_angle), parts,
                 layers, settings)


def _plan(overhang: np.ndarray, footprints: np.ndarray, parts: np.ndarray,
          layers: Sequence[Layer], s: SliceSettings) -> SupportPlan:
    # the bridges read the area under each overhang, the z gap below it (regions.py)
    outlined = np.zeros(len(layers), dtype=bool)
    above = np.flatnonzero(~shapely.is_empty(overhang)) - (s.support_z_gap_layers + 1)
    outlined[above[above >= 0]] = True
    areas = support_areas(footprints, parts, layers, interface_reach(layers, s), s, outlined)
    body, interface, loops, interface_loops = support_paths(areas.body, areas.interface,
                                                            layers, s)
    return SupportPlan(overhang=overhang, area=areas.area, area_mm2=areas.area_mm2, body=body,
                       interface=interface, loops=loops, interface_loops=interface_loops)


class _PlanInProgress:
    """A SupportPlan still being made on another thread: reading any of its fields (or
    volume_mm3) waits for it, and raises what its making raised."""

    def __init__(self, future) -> None:
        self._future = future

    def __getattr__(self, name: str):
        return getattr(self._future.result(), name)


def _simplified(sections: Sequence) -> np.ndarray:
    parts = np.empty(len(sections), dtype=object)
    parts[:] = list(sections)
    fast = elementwise(shapely.simplify, parts, SIMPLIFY_MM, preserve_topology=False)
    bad = ~shapely.is_valid(fast)
    if bad.any():  # a ring simplified across itself: that layer the careful way
        fast[bad] = shapely.simplify(parts[bad], SIMPLIFY_MM)
    return fast


def _footprints(overhang: np.ndarray, parts: np.ndarray, layers: Sequence[Layer],
                angle_deg: float) -> np.ndarray:
    """The overhangs grown back over the slope allowance they were cut by (and a hair more),
    so the overhangs of consecutive layers of a slope touch: carried down together they are
    one area, not concentric rings with gaps that the clean-up would erase."""
    out = overhang.copy()
    at = np.flatnonzero(~shapely.is_empty(overhang))
    if len(at):
        reach = np.array([layers[i].thickness for i in at]) * math.tan(math.radians(angle_deg))
        out[at] = elementwise(intersection, elementwise(shapely.buffer, overhang[at],
                                                         reach + 0.02, quad_segs=4), parts[at])
    return out


def _segment_length(segments: np.ndarray) -> float:
    return float(np.linalg.norm(segments[:, 1] - segments[:, 0], axis=1).sum()) if len(
        segments) else 0.0


def _loop_length(points: np.ndarray) -> float:
    closed = np.concatenate([points, points[:1]])
    return float(np.linalg.norm(np.diff(closed, axis=0), axis=1).sum())
