"""The staircase error of a schedule: how much the stack of layer prisms differs from the part.

A layer prints its section at slice_z (mid-layer) as a prism from its bottom to its top. Its
error is the volume between that prism and the part over the layer,

    V = integral from bottom to top of area( S(z) symmetric-difference S(slice_z) ) dz,

material added where the part is not plus material missing where it is. Two estimates:

- "exact" (default): the symmetric difference of the shapely sections, at `samples` heights per
  layer (midpoints of equal sub-intervals, so a layer is never sampled on its own cut), times
  the layer's thickness / samples. One vectorised slice_sections call and one vectorised
  shapely call for all layers.
- "area": |A(z) - A(slice_z)| instead of the symmetric difference, from section_areas alone.
  A lower bound (the two differ where the outline moves sideways without changing its area,
  e.g. a sloped wall of a prism), about 20x cheaper; good for comparing schedules of one part.

The report gives the per-layer volumes, the total, the total per mm of height and relative to
the part's volume, and the worst Z bands (1 mm by default), for `adahost inspect` and the bench.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from slicer.layers import Layer

Method = Literal["exact", "area"]


@dataclass(frozen=True)
class StaircaseReport:
    per_layer: np.ndarray  # mm³, one per layer
    total: float  # mm³
    height: float  # mm
    part_volume: float  # mm³ (from the mean section area, same samples)
    worst: list[tuple[float, float, float]]  # (z_lo, z_hi, mm³) of the worst bands, worst first
    method: str
    samples: int

    @property
    def per_mm(self) -> float:
        """Error volume per mm of height (mm³/mm = mm²): comparable across parts."""
        return self.total / self.height if self.height > 0 else 0.0

    @property
    def relative(self) -> float:
        """Error volume as a fraction of the part's volume."""
        return self.total / self.part_volume if self.part_volume > 0 else 0.0


def sample_heights(layers: list[Layer], samples: int) -> np.ndarray:
    """(L, samples) heights: the midpoints of `samples` equal sub-intervals of each layer."""
    bottom = np.array([layer.bottom for layer in layers])
    thick = np.array([layer.thickness for layer in layers])
    frac = (np.arange(samples) + 0.5) / samples
    return bottom[:, None] + thick[:, None] * frac[None, :]


def staircase_error(mesh, layers: list[Layer], method: Method = "exact", samples: int = 4,
                    band: float = 1.0, worst: int = 5) -> StaircaseReport:
    """The staircase error of `layers` on `mesh` (see the module docstring)."""
    if not layers:
        raise ValueError("staircase_error needs at least one layer")
    if samples < 1:
        raise ValueError("samples must be at least 1")
    if samples % 2 == 1:
        samples += 1  # an odd count would sample the layer's own cut height, where the error is 0
    zs = sample_heights(layers, samples)
    cuts = np.array([layer.slice_z for layer in layers])
    thick = np.array([layer.thickness for layer in layers])
    if method == "area":
        from slicer.contours import section_areas

        areas = section_areas(mesh, np.concatenate([zs.ravel(), cuts]))
        a_z = areas[: zs.size].reshape(zs.shape)
        a_cut = areas[zs.size:]
        diff = np.abs(a_z - a_cut[:, None])
    elif method == "exact":
        import shapely

        from slicer.contours import slice_sections

        sections = np.array(slice_sections(mesh, np.concatenate([zs.ravel(), cuts])), dtype=object)
        at_z = sections[: zs.size].reshape(zs.shape)
        at_cut = np.repeat(sections[zs.size:, None], samples, axis=1)
        diff = shapely.area(shapely.symmetric_difference(at_z, at_cut))
        a_z = shapely.area(at_z)
    else:
        raise ValueError(f"unknown staircase method '{method}' (exact or area)")
    per_layer = diff.mean(axis=1) * thick
    part_volume = float((a_z.mean(axis=1) * thick).sum())
    bottom, top = layers[0].bottom, layers[-1].top
    return StaircaseReport(per_layer, float(per_layer.sum()), top - bottom, part_volume,
                           worst_bands(cuts, per_layer, bottom, band, worst), method, samples)


def worst_bands(z: np.ndarray, volume: np.ndarray, bottom: float, band: float,
                count: int) -> list[tuple[float, float, float]]:
    """The `count` Z bands of width `band` holding the most error volume, worst first."""
    index = np.floor((z - bottom) / band).astype(int)
    totals = np.bincount(index, weights=volume)
    order = np.argsort(totals)[::-1][:count]
    return [(float(bottom + i * band), float(bottom + (i + 1) * band), float(totals[i]))
            for i in order if totals[i] > 0]
