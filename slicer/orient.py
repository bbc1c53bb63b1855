"""Build orientation: the paper's rotate function (slicer.mesh.orient) searched for the
orientation needing the least support.

Paper 4.1 and 5: the part's X, Y or Z becomes the build axis, with a turn about it; "the
function enables the selection of the building orientation to minimize the support volume".
Every candidate (each of the six directions, +Z up first and the part turned over as -X, -Y,
-Z, each turned 0 and 90 degrees about the build axis) that fits the printer is sliced into its
sections at uniform layers and its buildplate support areas are planned (slicer/supports.py,
areas only: no lines, no toolpath); the support volume is the areas times the layer
thicknesses. The least volume wins; candidates within 1 % (or 1 mm^3) of it are tied, and the
tie goes to the shortest estimated print (each tied candidate sliced in full).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slicer.contours import slice_sections
from slicer.errors import SliceError
from slicer.layers import Layer
from slicer.mesh import Mesh, orient, place_on_bed
from slicer.settings import MachineSpec, SliceSettings
from slicer.supports import plan_overhangs_and_supports

AXES = ("z", "x", "y", "-z", "-x", "-y")  # the first of equal candidates wins: upright first
TURNS = (0.0, 90.0)
TIE_FRACTION = 0.01
TIE_MM3 = 1.0


@dataclass(frozen=True)
class Candidate:
    axis: str
    rotate_deg: float
    support_mm3: float  # planned support volume (areas x layer thickness)
    height_mm: float
    print_s: float | None = None  # estimated print time, for the tied candidates only


@dataclass(frozen=True)
class OrientChoice:
    chosen: Candidate
    candidates: tuple[Candidate, ...]

    def describe(self) -> str:
        c = self.chosen
        others = ", ".join(f"{k.axis}{k.rotate_deg:+g}: {k.support_mm3:.0f}" for k in
                           self.candidates if k is not c)
        return (f"orientation: axis {c.axis}, rotate {c.rotate_deg:g} deg, support "
                f"{c.support_mm3:.0f} mm3, {c.height_mm:.1f} mm high (others, support mm3: "
                f"{others or 'none fits'})")


def support_volume(mesh: Mesh, settings: SliceSettings, machine: MachineSpec,
                   axis: str, rotate_deg: float) -> tuple[float, float]:
    """(support mm^3, height mm) of the part in one orientation, at uniform layers."""
    placed = place_on_bed(orient(mesh, axis, rotate_deg), machine)
    height = float(placed.extents[2])
    t = settings.layer_height
    edges = np.arange(0.0, height + 1e-9, t)
    if edges[-1] < height - 1e-9:
        edges = np.append(edges, height)
    layers = [Layer(float(a), float(b)) for a, b in zip(edges[:-1], edges[1:])]
    sections = slice_sections(placed, np.array([layer.slice_z for layer in layers]))
    mode = settings.support if settings.support != "off" else "buildplate"
    _, plan = plan_overhangs_and_supports(sections, layers, settings.model_copy(
        update={"support": mode}))
    thickness = np.array([layer.thickness for layer in layers])
    return float((plan.area_mm2 * thickness).sum()), height


def choose_orientation(mesh: Mesh, settings: SliceSettings, machine: MachineSpec) -> OrientChoice:
    """The orientation with the least support, ties broken by print time (SliceError when no
    orientation fits the printer)."""
    from slicer.pipeline import slice_mesh

    found: list[Candidate] = []
    for axis in AXES:
        for turn in TURNS:
            try:
                volume, height = support_volume(mesh, settings, machine, axis, turn)
            except SliceError:
                continue  # does not fit this way
            found.append(Candidate(axis, turn, volume, height))
    if not found:
        raise SliceError(f"part {mesh.name}: fits the printer in no orientation")
    least = min(c.support_mm3 for c in found)
    tied = [c for c in found if c.support_mm3 <= least * (1 + TIE_FRACTION) + TIE_MM3]
    if len(tied) > 1:
        timed = []
        for c in tied:
            result = slice_mesh(mesh, settings.model_copy(
                update={"axis": c.axis, "rotate_deg": c.rotate_deg}), machine)
            timed.append(Candidate(c.axis, c.rotate_deg, c.support_mm3, c.height_mm,
                                   result.stats.time_s))
        found = [next((t for t in timed if (t.axis, t.rotate_deg) == (c.axis, c.rotate_deg)),
                      c) for c in found]
        chosen = min(timed, key=lambda c: c.print_s)
        chosen = next(c for c in found if (c.axis, c.rotate_deg) == (chosen.axis,
                                                                    chosen.rotate_deg))
    else:
        chosen = tied[0]
    return OrientChoice(chosen=chosen, candidates=tuple(found))
