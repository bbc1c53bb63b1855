"""The predicted dimensional accuracy of a layer schedule, before any plastic is spent.

Two effects of slicing, both from the mesh and the schedule alone:

- The staircase on sloped surfaces. A layer [b, t] is printed as a prism of its section at
  mid-layer, so on a facet with unit normal n the wall stands where the surface crosses
  mid-layer, and the surface leans away from it by up to (t/2)|n_z| at the layer's bottom and
  top (the cusp height, measured along the normal) and by (t/4)|n_z| on average. The volume
  between part and print is that mean times the surface area, summed per layer; we split each
  facet's area between the layers it crosses exactly (a triangle's area below z is piecewise
  quadratic in z), so no sampling.
- Horizontal features (flat tops, steps, hole floors: slicer.features). The face comes out at the
  layer boundary nearest to it, so its height error is the distance from the feature's z to the
  nearest boundary, and it adds face area x |error| to the volume.

Everything is per layer, then gathered into fixed Z bins so a uniform and an adaptive schedule
can be compared bin by bin and their worst ranges named.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from slicer.features import FLAT_TOL, feature_heights
from slicer.layers import Layer

_VERTICAL = 1e-9  # |n_z| below this: a vertical facet, no staircase
_MAX_PAIRS = 2_000_000  # (facet, layer) pairs per chunk, to bound memory on big meshes


@dataclass(frozen=True)
class FeatureError:
    z: float  # the horizontal face's height, mm
    area: float  # mm^2
    printed_z: float  # the layer boundary it comes out at
    error: float  # printed_z - z, mm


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


def area_below(zs: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Fraction of each triangle's area below height z; zs is (N, 3) corner heights, sorted."""
    z0, z1, z2 = zs[:, 0], zs[:, 1], zs[:, 2]
    span = np.maximum(z2 - z0, 1e-300)
    with np.errstate(divide="ignore", invalid="ignore"):
        lower = np.where(z1 > z0, (z - z0) ** 2 / (span * (z1 - z0)), 1.0)
        upper = np.where(z2 > z1, 1.0 - (z2 - z) ** 2 / (span * (z2 - z1)), 0.0)
    frac = np.where(z <= z0, 0.0, np.where(z < z1, lower, np.where(z < z2, upper, 1.0)))
    return np.clip(frac, 0.0, 1.0)


def predict_accuracy(mesh, layers: Sequence[Layer], label: str = "",
                     bin_edges: np.ndarray | None = None, worst: int = 3) -> AccuracyReport:
    """The staircase and feature-height errors of printing `mesh` with `layers`."""
    if not layers:
        raise ValueError("no layers to judge")
    bottoms = np.array([layer.bottom for layer in layers])
    tops = np.array([layer.top for layer in layers])
    thick = tops - bottoms
    n = len(layers)
    tri = np.asarray(mesh.triangles, dtype=float)
    edge1, edge2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    cross = np.cross(edge1, edge2)
    area = 0.5 * np.linalg.norm(cross, axis=1)
    nz = np.abs(np.divide(cross[:, 2], 2 * area, out=np.zeros(len(area)), where=area > 0))
    z = tri[:, :, 2]
    flat = (np.maximum(np.maximum(z[:, 0], z[:, 1]), z[:, 2])
            - np.minimum(np.minimum(z[:, 0], z[:, 1]), z[:, 2])) <= FLAT_TOL  # features' rule
    sloped = ~flat & (area > 0) & (nz > _VERTICAL)

    volume = np.zeros(n)
    cusp = np.zeros(n)
    sloped_area = np.zeros(n)
    cusp_area = np.zeros(n)  # sum of area x cusp, for the area-weighted mean
    zs = np.sort(tri[sloped][:, :, 2], axis=1)
    f_area, f_nz = area[sloped], nz[sloped]
    first = np.clip(np.searchsorted(tops, zs[:, 0], side="right"), 0, n - 1)
    last = np.clip(np.searchsorted(bottoms, zs[:, 2], side="left") - 1, 0, n - 1)
    counts = np.maximum(last - first + 1, 1)
    for lo, hi in _chunks(counts):
        c = counts[lo:hi]
        facet = np.repeat(np.arange(lo, hi), c)
        within = np.arange(len(facet)) - np.repeat(np.cumsum(c) - c, c)
        layer = first[facet] + within
        z = zs[facet]
        share = (area_below(z, np.minimum(tops[layer], z[:, 2]))
                 - area_below(z, np.maximum(bottoms[layer], z[:, 0])))
        a = f_area[facet] * np.clip(share, 0.0, 1.0)
        h = thick[layer] * f_nz[facet]  # t |n_z|: twice the cusp, four times the mean gap
        volume += np.bincount(layer, weights=a * h / 4, minlength=n)
        sloped_area += np.bincount(layer, weights=a, minlength=n)
        cusp_area += np.bincount(layer, weights=a * h / 2, minlength=n)
        np.maximum.at(cusp, layer[a > 0], h[a > 0] / 2)

    features = tuple(_feature_errors(mesh, bottoms, tops))
    for f in features:
        i = int(np.clip(np.searchsorted(tops, f.z, side="left"), 0, n - 1))
        volume[i] += f.area * abs(f.error)

    mid = 0.5 * (bottoms + tops)
    height = float(tops[-1] - bottoms[0])
    edges = default_bin_edges(bottoms[0], tops[-1]) if bin_edges is None else bin_edges
    which = np.clip(np.searchsorted(edges, mid, side="right") - 1, 0, len(edges) - 2)
    per_mm = np.bincount(which, weights=volume, minlength=len(edges) - 1) / np.diff(edges)
    total_area = sloped_area.sum()
    return AccuracyReport(
        label=label, layer_count=n, height=height, volume_mm3=float(volume.sum()),
        cusp_max=float(cusp.max()), cusp_mean=float(cusp_area.sum() / total_area)
        if total_area > 0 else 0.0,
        layer_z=mid, layer_thickness=thick, layer_volume=volume, layer_cusp=cusp,
        bin_edges=edges, bin_volume_per_mm=per_mm, worst=_worst_ranges(edges, per_mm, worst),
        features=features)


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


def _chunks(counts: np.ndarray):
    """[lo, hi) facet ranges whose (facet, layer) pairs stay under _MAX_PAIRS."""
    total = np.cumsum(counts)
    lo = 0
    while lo < len(counts):
        base = total[lo - 1] if lo else 0
        hi = int(np.searchsorted(total, base + _MAX_PAIRS, side="right"))
        hi = max(hi, lo + 1)
        yield lo, hi
        lo = hi


def _feature_errors(mesh, bottoms: np.ndarray, tops: np.ndarray):
    boundaries = np.union1d(bottoms, tops)
    for feature in feature_heights(mesh):
        k = int(np.searchsorted(boundaries, feature.z))
        near = [boundaries[j] for j in (k - 1, k) if 0 <= j < len(boundaries)]
        printed = float(min(near, key=lambda b: abs(b - feature.z)))
        yield FeatureError(feature.z, feature.area, printed, printed - feature.z)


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
