"""The predicted dimensional accuracy of a layer schedule, before any plastic is spent.

The staircase on sloped surfaces and the height error of horizontal features, per layer, come
from slicer.report.staircase (the "facets" method: from the mesh and the schedule alone, see there).
This module gathers them into fixed Z bins, so a uniform and an adaptive schedule can be
compared bin by bin and their worst ranges named, for `adahost inspect` and its plot.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from slicer.layers import Layer
from slicer.report.staircase import FeatureError, staircase_error

__all__ = ["AccuracyReport", "FeatureError", "ZRange", "compare", "default_bin_edges",
           "predict_accuracy"]


@dataclass(frozen=True)
class ZRange:
    z0: float
    z1: float
    volume_per_mm: float  # mm^3 of deviation per mm of height in the range


@dataclass(frozen=True)
class AccuracyReport:
    label: str
    layer_count: int
    height: float
    volume_mm3: float  # between the part and the layered print (sloped surfaces + features)
    cusp_max: float  # mm, the largest cusp height anywhere on the surface
    cusp_mean: float  # mm, area-weighted over the sloped surface
    layer_z: np.ndarray  # mid-layer heights
    layer_thickness: np.ndarray
    layer_volume: np.ndarray  # mm^3 per layer
    layer_cusp: np.ndarray  # mm, max cusp in each layer
    bin_edges: np.ndarray  # Z bins shared by reports of the same mesh
    bin_volume_per_mm: np.ndarray
    worst: tuple[ZRange, ...]
    features: tuple[FeatureError, ...]

    @property
    def volume_per_mm(self) -> float:
        return self.volume_mm3 / self.height if self.height > 0 else 0.0

    @property
    def feature_error_max(self) -> float:
        return max((abs(f.error) for f in self.features), default=0.0)

    def summary(self) -> dict:
        """The scalar figures and the lists, as plain JSON-ready values."""
        return {
            "label": self.label, "layers": self.layer_count, "height_mm": self.height,
            "volume_mm3": self.volume_mm3, "volume_per_mm": self.volume_per_mm,
            "cusp_max_mm": self.cusp_max, "cusp_mean_mm": self.cusp_mean,
            "feature_error_max_mm": self.feature_error_max,
            "worst_z_ranges": [vars(r) for r in self.worst],
            "features": [vars(f) for f in self.features],
        }


def predict_accuracy(mesh, layers: Sequence[Layer], label: str = "",
                     bin_edges: np.ndarray | None = None, worst: int = 3) -> AccuracyReport:
    """The staircase and feature-height errors of printing `mesh` with `layers`."""
    if not layers:
        raise ValueError("no layers to judge")
    stair = staircase_error(mesh, list(layers), "facets", worst=0)
    bottoms = np.array([layer.bottom for layer in layers])
    tops = np.array([layer.top for layer in layers])
    volume = stair.per_layer
    mid = 0.5 * (bottoms + tops)
    edges = default_bin_edges(bottoms[0], tops[-1]) if bin_edges is None else bin_edges
    which = np.clip(np.searchsorted(edges, mid, side="right") - 1, 0, len(edges) - 2)
    per_mm = np.bincount(which, weights=volume, minlength=len(edges) - 1) / np.diff(edges)
    return AccuracyReport(
        label=label, layer_count=len(layers), height=stair.height, volume_mm3=stair.total,
        cusp_max=float(stair.layer_cusp.max()), cusp_mean=stair.cusp_mean,
        layer_z=mid, layer_thickness=tops - bottoms, layer_volume=volume,
        layer_cusp=stair.layer_cusp, bin_edges=edges, bin_volume_per_mm=per_mm,
        worst=_worst_ranges(edges, per_mm, worst), features=stair.features)


def default_bin_edges(z0: float, z1: float, target_bins: int = 40) -> np.ndarray:
    """Bins of a round width (0.5, 1, 2, 5 mm ...) giving about `target_bins` over the part."""
    height = max(z1 - z0, 1e-9)
    raw = height / target_bins
    scale = 10.0 ** np.floor(np.log10(raw))
    width = min((m * scale for m in (1.0, 2.0, 5.0, 10.0) if m * scale >= raw), default=raw)
    count = max(int(np.ceil(height / width - 1e-9)), 1)
    edges = z0 + width * np.arange(count + 1)
    edges[-1] = max(edges[-1], z1)
    return edges


def _worst_ranges(edges: np.ndarray, per_mm: np.ndarray, count: int) -> tuple[ZRange, ...]:
    """The `count` worst bins, neighbours among them merged into one range, worst first."""
    if count <= 0 or not per_mm.any():
        return ()
    chosen = np.sort(np.argsort(per_mm)[::-1][:count])
    chosen = chosen[per_mm[chosen] > 0]
    runs = np.split(chosen, np.flatnonzero(np.diff(chosen) > 1) + 1)
    ranges = []
    for run in runs:
        z0, z1 = float(edges[run[0]]), float(edges[run[-1] + 1])
        vol = float((per_mm[run] * np.diff(edges)[run]).sum())
        ranges.append(ZRange(z0, z1, vol / (z1 - z0)))
    return tuple(sorted(ranges, key=lambda r: -r.volume_per_mm))


def compare(mesh, schedules: dict[str, Sequence[Layer]], worst: int = 3) -> list[AccuracyReport]:
    """Reports for several schedules of one mesh on shared Z bins."""
    z0 = min(s[0].bottom for s in schedules.values())
    z1 = max(s[-1].top for s in schedules.values())
    edges = default_bin_edges(z0, z1)
    return [predict_accuracy(mesh, layers, label, edges, worst)
            for label, layers in schedules.items()]
