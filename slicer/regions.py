"""The region stages end to end: sections and the layer schedule in, LayerPaths out.

walls (slicer/perimeters.py) -> inner regions -> solid skin regions (slicer/skins.py) ->
raster lines for the skin and the sparse infill (slicer/infill.py). Each stage runs over all
layers at once; `plan_regions` only wires them together, and `RegionStages` keeps the steps apart
so the benchmark can time each one.

Infill and skin are clipped to the inner region grown by `infill_overlap` line widths into the
last wall, so they bond with it. The skin area grows by the same overlap into the sparse infill
next to it. Thin walls (too narrow for the outer loop) and the gaps between loops too narrow
for another loop get centre lines at their own width (slicer/thinwalls.py). Thin layers are not combined for sparse infill: every layer gets its
own lines, at its own thickness (the toolpath stage extrudes for each layer's thickness).
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely

from slicer.bridges import Bridges, no_bridges, plan_bridges
from slicer.errors import SliceError
from slicer.infill import infill_spacing, layer_angle, raster
from slicer.layers import Layer
from slicer.paths import LayerPaths
from slicer.perimeters import LayerWalls, offset_regions, plan_walls
from slicer.repeats import unique_calls
from slicer.settings import SliceSettings
from slicer.skins import drop_narrow, intersect_regions, solid_regions, subtract_regions
from slicer.supports import SupportPlan, empty_regions, no_support
from slicer.thinwalls import gap_fill, plan_thin_walls

# Raster pieces shorter than this fraction of a line width are dropped: printed, they are blobs.
MIN_SEGMENT_WIDTHS = 0.5
# Gaps between loops narrower than this (line widths) are left: the lines around them close them
GAP_FILL_WIDTHS = 0.25
# Skin narrower than this fraction of a line width is section noise along steep walls.
MIN_SKIN_WIDTHS = 0.5


@dataclass
class RegionStages:
    """The intermediate results of the region stages, for tests and the benchmark."""

    sections: Sequence
    layers: Sequence[Layer]
    settings: SliceSettings
    walls: list[LayerWalls] | None = None
    skin_area: np.ndarray | None = None  # where solid lines go, per layer
    sparse_area: np.ndarray | None = None  # where sparse infill goes, per layer
    skin: list[np.ndarray] | None = None
    infill: list[np.ndarray] | None = None
    overhang: np.ndarray | None = None  # per layer, the section over air (slicer/supports.py)
    supports: SupportPlan | None = None
    bridges: Bridges | None = None
    thin: tuple | None = None  # (lines, widths, too thin) per layer (slicer/thinwalls.py)
    first: int = 0  # the job's index of layers[0] (a run of a job's layers: slicer/chunks.py)
    solid: np.ndarray | None = None  # per layer, the skin before it grows into the infill
    supported: np.ndarray | None = None  # per layer, the support area under it (or None)

    def plan_walls(self, wanted: np.ndarray | None = None) -> None:
        self.walls = plan_walls(self.sections, self.settings, wanted=wanted)

    def plan_thin_walls(self) -> None:
        w = self.settings.extrusion_width
        lines, widths, too_thin = plan_thin_walls([lw.thin for lw in self.walls],
                                                  self.settings.narrowest_wall, w)
        # gaps between loops get a centre line down to GAP_FILL_WIDTHS wide, never a report
        gap_lines, gap_widths = gap_fill([lw.gaps for lw in self.walls], GAP_FILL_WIDTHS * w, w)
        self.thin = ([a + b for a, b in zip(lines, gap_lines)],
                     [np.r_[a, b] for a, b in zip(widths, gap_widths)], too_thin)

    def plan_solid(self, wanted: np.ndarray | None = None) -> None:
        """The skin of each (`wanted`) layer: it needs the inner regions of the layers near it."""
        s = self.settings
        inner = np.empty(len(self.walls), dtype=object)
        inner[:] = [lw.inner for lw in self.walls]
        self.solid = solid_regions(inner, self.layers, s.bottom_thickness, s.top_thickness,
                                   min_width=MIN_SKIN_WIDTHS * s.extrusion_width,
                                   wanted=wanted)

    def keep(self, lo: int, hi: int) -> None:
        """Keep layers lo .. hi - 1 only (the others were there for the skin bands)."""
        self.sections, self.layers = self.sections[lo:hi], self.layers[lo:hi]
        self.walls, self.solid = self.walls[lo:hi], self.solid[lo:hi]
        if self.overhang is not None:
            self.overhang = self.overhang[lo:hi]
        if self.supports is not None:
            if self.settings.support != "off":
                self.supported = _support_under(self.supports, self.settings)[lo:hi]
            self.supports = support_run(self.supports, lo, hi)
        self.first += lo

    def plan_skin_areas(self) -> None:
        s = self.settings
        w = s.extrusion_width
        inner = np.empty(len(self.walls), dtype=object)
        inner[:] = [lw.inner for lw in self.walls]
        if self.solid is None:
            self.plan_solid()
        solid = self.solid
        overlap = s.infill_overlap * w
        grown = unique_calls(offset_regions, inner, distance=overlap)
        has_skin = ~shapely.is_empty(solid)
        self.skin_area = solid.copy()
        self.skin_area[has_skin] = intersect_regions(offset_regions(solid[has_skin], overlap),
                                                     grown[has_skin])
        sparse = inner.copy()
        sparse[has_skin] = subtract_regions(inner[has_skin], solid[has_skin])
        # what is left between skin and walls may be a hairline; a raster line falling along it
        # would be a long line of nothing, so sparse areas lose their narrow parts too
        sparse = unique_calls(drop_narrow, sparse, min_width=MIN_SKIN_WIDTHS * w, grow=overlap)
        self.sparse_area = unique_calls(intersect_regions, sparse, grown)

    def plan_bridges(self) -> None:
        """Skin over air held on two sides becomes bridge lines (slicer/bridges.py)."""
        n = len(self.layers)
        if not self.settings.bridges or self.overhang is None:
            self.bridges = no_bridges(n)
            return
        sections = np.empty(n, dtype=object)
        sections[:] = list(self.sections)
        supported = self.supported
        if supported is None and self.supports is not None and self.settings.support != "off":
            supported = _support_under(self.supports, self.settings)
        self.bridges = plan_bridges(self.overhang, sections, self.skin_area,
                                    self.settings.extrusion_width, supported)
        has = ~shapely.is_empty(self.bridges.skin)
        if has.any():
            self.skin_area = self.skin_area.copy()
            self.skin_area[has] = subtract_regions(self.skin_area[has], self.bridges.skin[has])

    def plan_lines(self) -> None:
        s = self.settings
        w = s.extrusion_width
        angles = [layer_angle(self.first + i, s) for i in range(len(self.layers))]
        min_length = MIN_SEGMENT_WIDTHS * w
        self.skin = unique_calls(raster, self.skin_area, np.asarray(angles), spacing=w,
                                 min_length=min_length)
        spacing = infill_spacing(s)
        if spacing is None:
            self.infill = [np.zeros((0, 2, 2)) for _ in self.layers]
        else:
            self.infill = unique_calls(raster, self.sparse_area, np.asarray(angles),
                                       spacing=spacing, min_length=min_length)

    def result(self) -> list[LayerPaths]:
        n = len(self.layers)
        sup = self.supports or no_support(n)
        br = self.bridges or no_bridges(n)
        over = self.overhang
        lines, widths, too_thin = self.thin or ([[]] * n, [np.zeros(0)] * n,
                                                [shapely.MultiPolygon()] * n)
        return [LayerPaths(index=self.first + i, layer=layer, walls=self.walls[i].loops,
                           thin_walls=lines[i], thin_widths=widths[i],
                           too_thin=None if too_thin[i].is_empty else too_thin[i],
                           infill=self.infill[i], skin=self.skin[i],
                           infill_angle=layer_angle(self.first + i, self.settings),
                           bridges=br.lines[i],
                           bridge_area=None if br.air[i].is_empty else br.air[i],
                           overhang=None if over is None or over[i].is_empty else over[i],
                           support=sup.body[i], support_loops=sup.loops[i],
                           support_interface=sup.interface[i],
                           support_interface_loops=sup.interface_loops[i])
                for i, layer in enumerate(self.layers)]


def support_run(plan: SupportPlan, lo: int, hi: int) -> SupportPlan:
    """The plan of layers lo .. hi - 1 (every field of a plan holds one entry per layer)."""
    return SupportPlan(**{f.name: getattr(plan, f.name)[lo:hi]
                          for f in dataclasses.fields(SupportPlan)})


def _support_under(plan: SupportPlan, settings: SliceSettings) -> np.ndarray:
    """Per layer, the air that support stands under: the support area of the layer below
    the z gap (its lines' plastic reaches the area's edge)."""
    n = len(plan.area)
    drop = settings.support_z_gap_layers + 1
    out = empty_regions(n)
    if n > drop:
        src = plan.area[:n - drop]
        has = np.flatnonzero(~shapely.is_empty(src))
        out[has + drop] = src[has]
    return out


def plan_regions(sections: Sequence, layers: Sequence[Layer], settings: SliceSettings,
                 overhang: np.ndarray | None = None,
                 supports: SupportPlan | None = None, keep: tuple[int, int] | None = None,
                 first: int = 0) -> list[LayerPaths]:
    """Walls, skin and infill of every layer from its section ((Multi)Polygon, bed mm), with
    bridges over the `overhang` air and the `supports` lines handed on to the toolpath.

    `keep` (lo, hi): only layers lo .. hi - 1 are wanted, the others are there for their skin
    bands; `first` is the job's index of layers[0]."""
    if len(sections) != len(layers):
        raise SliceError(f"region stages got {len(sections)} sections for {len(layers)} layers")
    stages = RegionStages(sections, layers, settings, overhang=overhang, supports=supports,
                          first=first)
    if keep is None:
        stages.plan_walls()
    else:
        # the layers outside `keep` need only their inner regions, for the kept ones' skins
        wanted = np.zeros(len(layers), dtype=bool)
        wanted[keep[0]:keep[1]] = True
        stages.plan_walls(wanted)
        stages.plan_solid(wanted)
        stages.keep(*keep)
    stages.plan_thin_walls()
    stages.plan_skin_areas()
    stages.plan_bridges()
    stages.plan_lines()
    return stages.result()
