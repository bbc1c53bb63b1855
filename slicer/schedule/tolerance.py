"""Tolerance regions: Z ranges (optionally an XY box) with their own adaptive limits.

The paper names per-feature tolerances as the next step; here a region says "between these
heights, hold this tighter delta / cusp / thickness range". The rules:

- A region only ever tightens: inside it the thickness range is the intersection of the global
  range and the region's, and a layer must pass the global criteria *and* the region's.
- A region's z_min and z_max become (soft) portion boundaries, so every portion has one set of
  limits; a layer straddling a region limit is not possible unless the limit had to be merged
  into a nearby feature, in which case the portion takes the strictest limits it overlaps.
- Without an xy_box a region's criteria are evaluated on the whole section; with one, on the
  section intersected with the box, and on the facets whose XY extent meets the box. Its
  thickness limits still apply to the whole layer (a layer is one plane across the bed).
- A layer's reason is "region" where a region's criteria or limits changed the outcome.
- Regions shape the adaptive strategies only; a uniform schedule ignores them. Feature heights
  are merged using the largest th_min in force anywhere, so no portion is too short for the
  thickest minimum that may apply to it.
"""
from __future__ import annotations

from typing import NamedTuple

from slicer.errors import SliceError
from slicer.settings import SliceSettings, ToleranceRegion

Box = tuple[float, float, float, float]


class Criteria(NamedTuple):
    """One set of limits a layer is checked against, on the whole section or inside a box.

    (Immutable value types here are NamedTuples: a frozen dataclass costs ~1 ms to create
    at import, a tenth of a first paper schedule.)"""

    delta: float  # paper: max relative area deviation
    cusp_max: float  # paper: C_max, the largest accepted cusp height
    max_cusp: float  # cusp strategy: allowed cusp height
    box: Box | None = None
    region: int | None = None  # index in settings.regions; None for the global criteria


class Limits(NamedTuple):
    """What holds in one portion: the thickness range and the criteria to pass."""

    th_min: float
    th_max: float
    criteria: tuple[Criteria, ...]
    narrowed_min: bool = False  # a region raised th_min here
    narrowed_max: bool = False  # a region lowered th_max here


def global_criteria(settings: SliceSettings) -> Criteria:
    c_min, c_max = settings.cusp_range
    if settings.cusp_min is not None and c_min > c_max:
        raise SliceError(f"cusp range [{c_min:g}, {c_max:g}] is empty (cusp_min above cusp_max)")
    return Criteria(settings.delta, c_max, settings.max_cusp)


def _overlaps(region: ToleranceRegion, lo: float, hi: float) -> bool:
    return region.z_min < hi and region.z_max > lo


def limits_for(settings: SliceSettings, lo: float, hi: float) -> Limits:
    """The limits of the portion [lo, hi]: the global ones tightened by every region it meets."""
    base = global_criteria(settings)
    th_min, th_max = settings.th_min, settings.th_max
    criteria = [base]
    for index, region in enumerate(settings.regions):
        if not _overlaps(region, lo, hi):
            continue
        th_min = max(th_min, region.th_min if region.th_min is not None else th_min)
        th_max = min(th_max, region.th_max if region.th_max is not None else th_max)
        criteria.append(Criteria(
            delta=min(base.delta, region.delta) if region.delta is not None else base.delta,
            cusp_max=min(base.cusp_max, region.max_cusp) if region.max_cusp is not None
            else base.cusp_max,
            max_cusp=min(base.max_cusp, region.max_cusp) if region.max_cusp is not None
            else base.max_cusp,
            box=region.xy_box, region=index))
    if th_min > th_max * (1 + 1e-9):
        raise SliceError(f"tolerance regions at z {lo:g}-{hi:g} mm leave no thickness: "
                         f"th_min {th_min:g} is above th_max {th_max:g}")
    return Limits(th_min, th_max, tuple(criteria), th_min > settings.th_min,
                  th_max < settings.th_max)


def region_heights(settings: SliceSettings) -> list[float]:
    """Heights where a region starts or ends: boundaries, so a portion has one set of limits."""
    heights: list[float] = []
    for region in settings.regions:
        if region.xy_box is not None:
            x0, y0, x1, y1 = region.xy_box
            if not (x1 > x0 and y1 > y0):
                raise SliceError(f"region z={region.z_min:g}:{region.z_max:g}: box "
                                 f"{x0:g}:{y0:g}:{x1:g}:{y1:g} is empty (want x0:y0:x1:y1)")
        heights += [region.z_min, region.z_max]
    return heights


def strictest_th_min(settings: SliceSettings) -> float:
    """The largest th_min in force anywhere: portions must be at least this long."""
    return max([settings.th_min] + [r.th_min for r in settings.regions if r.th_min is not None])
