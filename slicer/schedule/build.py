"""The layer schedule: where each layer's bottom and top lie, and why.

`build_schedule` is the entry point the pipeline calls. With `settings.adaptive` False it gives
the conventional uniform schedule; otherwise the strategy named by `settings.strategy`:

- "paper": the area-deviation + cusp-range method of the paper (slicer/schedule/adaptive.py);
- "cusp": thickness from the allowed cusp height and the local facet slope (slicer/schedule/cusp.py);
- "combined": the thinner of both at every height.

Every adaptive strategy fills the same portions: the part's Z range cut at its feature heights
(horizontal faces, slicer.schedule.features) and at tolerance-region limits (slicer.schedule.tolerance), so flat
faces come out at their true height and the last layer ends exactly at the top of the part.

First layer, adaptive: the first layer is exactly `first_layer_height` thick (unset: 0.2 mm;
any value up to 75 % of the nozzle is allowed, above th_max too, for no bed is level to a
0.05 mm first layer), reason "first"; its top is a boundary that outranks features and the
criteria start above it. A flat face inside the first layer still gets its boundary (the first
layer is then thinner, as the criteria cut it).

Uniform schedule: layers of `layer_height` from the bed. When `first_layer_height` is set the
first layer has that thickness (reason "first"). The last layer ends exactly at the top of the
part: a remainder of at least half a layer becomes one thinner top layer; a smaller remainder is
shared by the last two layers, so no layer is thicker than `layer_height` nor thinner than half
of it (reason "top" for the layers so adjusted).
For a part (`plan_schedule`), flat faces are boundaries of the uniform schedule too: the same
feature heights cut Z into portions (the first layer's top, `first_layer_height` or one
`layer_height`, outranking them, and features closer than min(th_min, layer_height / 2) to a
kept boundary merged and reported, as for adaptive schedules), and each portion is filled as
above, so the grid restarts at each flat face and the layer ending on one is reason "feature".
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from slicer.errors import SliceError
from slicer.schedule.features import Merge
from slicer.layers import Layer
from slicer.settings import SliceSettings

# Heights closer than this are the same height (1 nm): float noise in boundaries, never a layer.
Z_EPS = 1e-6


def part_z_range(mesh) -> tuple[float, float]:
    """The bottom and top z of an oriented, placed mesh."""
    bounds = np.asarray(mesh.bounds, dtype=float)
    z0, z1 = float(bounds[0, 2]), float(bounds[1, 2])
    if not math.isfinite(z0) or not math.isfinite(z1) or z1 - z0 <= Z_EPS:
        raise SliceError(f"the part has no height to slice (z from {z0:g} to {z1:g} mm)")
    return z0, z1


def uniform_schedule(height: float, settings: SliceSettings, bottom: float = 0.0) -> list[Layer]:
    """Constant-thickness layers from `bottom` to `bottom + height` (see the module docstring)."""
    if not height > Z_EPS:
        raise SliceError(f"the part has no height to slice ({height:g} mm)")
    top = bottom + height
    layers: list[Layer] = []
    z = bottom
    first = settings.first_layer_height
    if first is not None:
        z = min(bottom + first, top)
        layers.append(Layer(bottom, z, "first"))
    layers += _uniform_fill(z, top, settings.layer_height, "top")
    return _end_at(layers, top)


def _uniform_fill(z: float, top: float, h: float, end_reason: str,
                  origin: float | None = None) -> list[Layer]:
    """Layers of `h` from z to top, the remainder taken up by the last one or two layers (reason
    `end_reason`); the last top is `top` exactly. The tops are `origin + k h` (z lies on that
    grid), so a portion continuing the one below gets the very floats one fill would."""
    rest = top - z
    if rest <= Z_EPS:
        return []
    full = int(math.floor(rest / h + 1e-9))
    remainder = rest - full * h
    k0 = 0 if origin is None else int(round((z - origin) / h))
    tops = (z if origin is None else origin) + h * np.arange(k0 + 1, k0 + full + 1)
    layers = [Layer(float(b), float(t), "uniform")
              for b, t in zip(np.concatenate(([z], tops[:-1])), tops)]
    if remainder > Z_EPS:
        if remainder >= 0.5 * h or full == 0:
            layers.append(Layer(layers[-1].top if layers else z, top, end_reason))
        else:
            last = layers.pop()
            mid = 0.5 * (last.bottom + top)
            layers += [Layer(last.bottom, mid, end_reason), Layer(mid, top, end_reason)]
    return _end_at(layers, top)


def uniform_plan(mesh, settings: SliceSettings) -> "SchedulePlan":
    """The uniform schedule of a part with a boundary on each of its flat faces (see the module
    docstring)."""
    from slicer.schedule.features import feature_heights, portion_boundaries

    z0, z1 = part_z_range(mesh)
    h = settings.layer_height
    first = settings.first_layer_height
    first_top = min(z0 + (first if first is not None else h), z1)
    boundaries, merges = portion_boundaries(z0, z1, min(settings.th_min, 0.5 * h),
                                            first_top=first_top, features=feature_heights(mesh))
    layers: list[Layer] = []
    origin = z0  # where the current grid of layer_height started
    for lo, hi in zip(boundaries[:-1].tolist(), boundaries[1:].tolist()):
        if first is not None and lo == z0 and hi == first_top:
            layers.append(Layer(lo, hi, "first"))
            origin = hi
            continue
        steps = (lo - origin) / h
        if abs(steps - round(steps)) > 1e-9:
            origin = lo  # a flat face ends the grid below: a new one starts on it
        layers += _uniform_fill(lo, hi, h, "top" if hi == z1 else "feature", origin)
    return SchedulePlan(_end_at(layers, z1), "uniform", boundaries, merges)


def _end_at(layers: list[Layer], top: float) -> list[Layer]:
    """Snap the last top to the part's top exactly (no float drift from repeated sums)."""
    if layers and layers[-1].top != top:
        last = layers[-1]
        layers[-1] = Layer(last.bottom, top, last.reason)
    return layers


@dataclass(frozen=True)
class SchedulePlan:
    """A schedule and what was decided on the way (for `adahost layers` and the inspector)."""

    layers: list[Layer]
    strategy: str
    boundaries: np.ndarray  # feature / region / first-layer heights every strategy honours
    merges: list[Merge] = field(default_factory=list)  # feature heights that could not be kept


def build_schedule(mesh, settings: SliceSettings, layer_time=None) -> list[Layer]:
    """The layer schedule for an oriented, placed mesh (z from 0 to its height)."""
    return plan_schedule(mesh, settings, layer_time=layer_time).layers


def plan_schedule(mesh, settings: SliceSettings, section_areas=None,
                  layer_time=None) -> SchedulePlan:
    """The schedule with its boundaries and merges; `section_areas` overrides slicer.contours';
    `layer_time(mid_heights)` is the per-layer time model of the optimal strategy's time
    budget (slicer.time_budget)."""
    z0, z1 = part_z_range(mesh)
    if not settings.adaptive or settings.strategy == "uniform":
        return uniform_plan(mesh, settings)
    from slicer.schedule.adaptive import paper_layers

    portions, probes, boundaries, merges, features = schedule_portions(mesh, settings,
                                                                       section_areas)
    if settings.strategy == "paper":
        layers = paper_layers(portions, probes)
    elif settings.strategy in ("cusp", "combined"):
        # imported here: paper and optimal schedules (the default and the common choice)
        # need not load it on their first slicing
        from slicer.schedule.cusp import cusp_layers

        cap = paper_layers(portions, probes) if settings.strategy == "combined" else None
        layers = cusp_layers(portions, probes, cap=cap)
    elif settings.strategy == "optimal":
        from slicer.schedule.optimal import optimal_layers

        area = {f.z: f.area for f in features}
        layers, _ = optimal_layers(mesh, portions, probes, optimal_budget(mesh, settings),
                                   reference=paper_layers(portions, probes),
                                   merged=[(m.z, area.get(m.z, 0.0)) for m in merges],
                                   layer_time=layer_time)
    else:
        raise SliceError(f"unknown layer strategy '{settings.strategy}' "
                         "(known: uniform, paper, cusp, combined, optimal)")
    return SchedulePlan(_end_at(layers, z1), settings.strategy, boundaries, merges)


def schedule_portions(mesh, settings: SliceSettings, section_areas=None):
    """What every adaptive strategy fills: (portions, probes, boundaries, merges, features)."""
    from slicer.schedule.adaptive import Portion
    from slicer.schedule.features import feature_heights, portion_boundaries
    from slicer.schedule.probe import Probes
    from slicer.schedule.tolerance import limits_for, region_heights, strictest_th_min

    z0, z1 = part_z_range(mesh)
    # the first layer is the bed's, not the criteria's: any thickness the settings allow (up to
    # 75 % of the nozzle, checked there), even above th_max
    first_top = z0 + settings.first_layer if settings.first_layer is not None else None
    probes = Probes(mesh, section_areas)
    features = feature_heights(mesh, probes.z_range)
    boundaries, merges = portion_boundaries(
        z0, z1, strictest_th_min(settings), first_top=first_top, features=features,
        soft=region_heights(settings))
    portions = [Portion(float(lo), float(hi), limits_for(settings, float(lo), float(hi)),
                        "first" if first_top is not None and lo == z0 and hi == first_top else None)
                for lo, hi in zip(boundaries[:-1], boundaries[1:])]
    return portions, probes, boundaries, merges, features


def optimal_budget(mesh, settings: SliceSettings):
    """The optimal strategy's budget from the settings (slicer.schedule.optimal.Budget)."""
    from slicer.schedule.optimal import Budget

    error = settings.target_error_pct
    return Budget(layers=settings.target_layers, time_s=settings.target_time_s,
                  max_cusp=settings.target_cusp,
                  max_error=None if error is None else error / 100 * abs(float(mesh.volume)))
