"""The staircase error of a schedule: how much the stack of layer prisms differs from the part.

A layer prints its section at slice_z (mid-layer) as a prism from its bottom to its top. Its
error is the volume between that prism and the part over the layer,

    V = integral from bottom to top of area( S(z) symmetric-difference S(slice_z) ) dz,

material added where the part is not plus material missing where it is. Two methods:

- "facets" (default): from the facets alone, no sections. On a sloped facet with unit normal
  n the wall stands where the surface crosses mid-layer, and the surface leans away from it by
  |z - slice_z| |n_z| along the normal: (t/2)|n_z| at the layer's bottom and top (the cusp
  height) and (t/4)|n_z| on average. So a layer's volume is t|n_z|/4 times the facet area
  inside it, summed over facets; each facet's area is split between the layers it crosses
  exactly (a triangle's area below z is piecewise quadratic in z). A horizontal face (a
  feature, slicer.schedule.features) comes out at the layer boundary nearest to it and adds its area
  times that height error. First order in t (it takes the surface as plane over a layer):
  within 2 % of "exact" on 3DBenchy and a sphere, 1-6 % on the other shared models, and
  ~20x cheaper (0.14 s against 2.6 s on 3DBenchy); the one `adahost inspect` uses.
- "exact": the reference. The symmetric difference of the shapely sections, at `samples`
  heights per layer (midpoints of equal sub-intervals, so a layer is never sampled on its own
  cut), times the layer's thickness / samples: one vectorised slice_sections call and one
  vectorised shapely call for all layers. A face inside a layer is a step in the integrand,
  which the midpoint samples place only to t / (2 samples): raise `samples` where faces fall
  between boundaries (cura_testModel at 0.2 mm: 43.6 mm³ with 4 samples, 48.6 with 64, the
  facets 49.6).

The report gives the per-layer volumes, the total, the total per mm of height and relative to
the part's volume, the worst Z bands (1 mm by default), and with "facets" the cusp heights and
each feature's height error, for `adahost inspect` (slicer.report.accuracy) and the bench.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from slicer.schedule.features import FLAT_TOL, feature_heights
from slicer.layers import Layer

Method = Literal["facets", "exact"]
_VERTICAL = 1e-9  # |n_z| below this: a vertical facet, no staircase
_MAX_PAIRS = 2_000_000  # (facet, layer) pairs per chunk, to bound memory on big meshes


@dataclass(frozen=True)
class FeatureError:
    z: float  # the horizontal face's height, mm
    area: float  # mm^2
    printed_z: float  # the layer boundary it comes out at
    error: float  # printed_z - z, mm


@dataclass(frozen=True)
class StaircaseReport:
    per_layer: np.ndarray  # mm³, one per layer
    total: float  # mm³
    height: float  # mm
    part_volume: float  # mm³ (the mesh's; "exact": from the mean section area, same samples)
    worst: list[tuple[float, float, float]]  # (z_lo, z_hi, mm³) of the worst bands, worst first
    method: str
    samples: int  # section heights per layer ("exact"; 0 for "facets")
    layer_cusp: np.ndarray | None = None  # "facets": mm, the largest cusp in each layer
    cusp_mean: float | None = None  # "facets": mm, area-weighted over the sloped surface
    features: tuple[FeatureError, ...] = ()  # "facets": each horizontal face's height error

    @property
    def per_mm(self) -> float:
        """Error volume per mm of height (mm³/mm = mm²): comparable across parts."""
        return self.total / self.height if self.height > 0 else 0.0

    @property
    def relative(self) -> float:
        """Error volume as a fraction of the part's volume."""
        return self.total / self.part_volume if self.part_volume > 0 else 0.0


def staircase_error(mesh, layers: list[Layer], method: Method = "facets", samples: int = 4,
                    band: float = 1.0, worst: int = 5) -> StaircaseReport:
    """The staircase error of `layers` on `mesh` (see the module docstring); `samples` is
    for "exact" only."""
    if not layers:
        raise ValueError("staircase_error needs at least one layer")
    cuts = np.array([layer.slice_z for layer in layers])
    bottom, top = layers[0].bottom, layers[-1].top
    if method == "facets":
        facets = _facet_staircase(mesh, layers)
        per_layer = facets.volume
        extra = dict(layer_cusp=facets.cusp, cusp_mean=facets.cusp_mean,
                     features=facets.features)
        part_volume, samples = float(mesh.volume), 0
    elif method == "exact":
        per_layer, part_volume, samples = _exact_staircase(mesh, layers, samples)
        extra = {}
    else:
        raise ValueError(f"unknown staircase method '{method}' (facets or exact)")
    return StaircaseReport(per_layer, float(per_layer.sum()), top - bottom, part_volume,
                           worst_bands(cuts, per_layer, bottom, band, worst), method, samples,
                           **extra)


def sample_heights(layers: list[Layer], samples: int) -> np.ndarray:
    """(L, samples) heights: the midpoints of `samples` equal sub-intervals of each layer."""
    bottom = np.array([layer.bottom for layer in layers])
    thick = np.array([layer.thickness for layer in layers])
    frac = (np.arange(samples) + 0.5) / samples
    return bottom[:, None] + thick[:, None] * frac[None, :]


def _exact_staircase(mesh, layers: list[Layer], samples: int
                     ) -> tuple[np.ndarray, float, int]:
    """Per-layer symmetric-difference volumes, the part's volume, the samples used."""
    import shapely

    from slicer.contours import slice_sections

    if samples < 1:
        raise ValueError("samples must be at least 1")
    if samples % 2 == 1:
        samples += 1  # an odd count would sample the layer's own cut height, where the error is 0
    zs = sample_heights(layers, samples)
    cuts = np.array([layer.slice_z for layer in layers])
    thick = np.array([layer.thickness for layer in layers])
    sections = np.array(slice_sections(mesh, np.concatenate([zs.ravel(), cuts])), dtype=object)
    at_z = sections[: zs.size].reshape(zs.shape)
    at_cut = np.repeat(sections[zs.size:, None], samples, axis=1)
    diff = shapely.area(shapely.symmetric_difference(at_z, at_cut))
    part_volume = float((shapely.area(at_z).mean(axis=1) * thick).sum())
    return diff.mean(axis=1) * thick, part_volume, samples


@dataclass(frozen=True)
class _FacetStaircase:
    volume: np.ndarray  # mm³ per layer, sloped surfaces and features
    cusp: np.ndarray  # mm, largest cusp per layer
    cusp_mean: float
    features: tuple[FeatureError, ...]


def _facet_staircase(mesh, layers: list[Layer]) -> _FacetStaircase:
    bottoms = np.array([layer.bottom for layer in layers])
    tops = np.array([layer.top for layer in layers])
    thick = tops - bottoms
    n = len(layers)
    tri = np.asarray(mesh.triangles, dtype=float)
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(cross, axis=1)
    nz = np.abs(np.divide(cross[:, 2], 2 * area, out=np.zeros(len(area)), where=area > 0))
    z = tri[:, :, 2]
    flat = (np.maximum(np.maximum(z[:, 0], z[:, 1]), z[:, 2])
            - np.minimum(np.minimum(z[:, 0], z[:, 1]), z[:, 2])) <= FLAT_TOL  # features' rule
    sloped = ~flat & (area > 0) & (nz > _VERTICAL)

    volume, cusp = np.zeros(n), np.zeros(n)
    sloped_area, cusp_area = np.zeros(n), np.zeros(n)  # for the area-weighted mean cusp
    zs = np.sort(z[sloped], axis=1)
    f_area, f_nz = area[sloped], nz[sloped]
    first = np.clip(np.searchsorted(tops, zs[:, 0], side="right"), 0, n - 1)
    last = np.clip(np.searchsorted(bottoms, zs[:, 2], side="left") - 1, 0, n - 1)
    counts = np.maximum(last - first + 1, 1)
    for lo, hi in _chunks(counts):
        c = counts[lo:hi]
        facet = np.repeat(np.arange(lo, hi), c)
        layer = first[facet] + np.arange(len(facet)) - np.repeat(np.cumsum(c) - c, c)
        zf = zs[facet]
        share = (area_below(zf, np.minimum(tops[layer], zf[:, 2]))
                 - area_below(zf, np.maximum(bottoms[layer], zf[:, 0])))
        a = f_area[facet] * np.clip(share, 0.0, 1.0)
        h = thick[layer] * f_nz[facet]  # t |n_z|: twice the cusp, four times the mean gap
        volume += np.bincount(layer, weights=a * h / 4, minlength=n)
        sloped_area += np.bincount(layer, weights=a, minlength=n)
        cusp_area += np.bincount(layer, weights=a * h / 2, minlength=n)
        inside = a > 0
        np.maximum.at(cusp, layer[inside], h[inside] / 2)

    features = tuple(_feature_errors(mesh, bottoms, tops))
    for f in features:
        i = int(np.clip(np.searchsorted(tops, f.z, side="left"), 0, n - 1))
        volume[i] += f.area * abs(f.error)
    total_area = sloped_area.sum()
    return _FacetStaircase(volume, cusp, float(cusp_area.sum() / total_area)
                           if total_area > 0 else 0.0, features)


def area_below(zs: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Fraction of each triangle's area below height z; zs is (N, 3) corner heights, sorted."""
    z0, z1, z2 = zs[:, 0], zs[:, 1], zs[:, 2]
    span = np.maximum(z2 - z0, 1e-300)
    with np.errstate(divide="ignore", invalid="ignore"):
        lower = np.where(z1 > z0, (z - z0) ** 2 / (span * (z1 - z0)), 1.0)
        upper = np.where(z2 > z1, 1.0 - (z2 - z) ** 2 / (span * (z2 - z1)), 0.0)
    frac = np.where(z <= z0, 0.0, np.where(z < z1, lower, np.where(z < z2, upper, 1.0)))
    return np.clip(frac, 0.0, 1.0)


def _chunks(counts: np.ndarray):
    """[lo, hi) facet ranges whose (facet, layer) pairs stay under _MAX_PAIRS."""
    total = np.cumsum(counts)
    lo = 0
    while lo < len(counts):
        base = total[lo - 1] if lo else 0
        hi = max(int(np.searchsorted(total, base + _MAX_PAIRS, side="right")), lo + 1)
        yield lo, hi
        lo = hi


def _feature_errors(mesh, bottoms: np.ndarray, tops: np.ndarray):
    """Each horizontal face comes out at the layer boundary nearest to it."""
    boundaries = np.union1d(bottoms, tops)
    for feature in feature_heights(mesh):
        k = int(np.searchsorted(boundaries, feature.z))
        near = [boundaries[j] for j in (k - 1, k) if 0 <= j < len(boundaries)]
        printed = float(min(near, key=lambda b: abs(b - feature.z)))
        yield FeatureError(feature.z, feature.area, printed, printed - feature.z)


def worst_bands(z: np.ndarray, volume: np.ndarray, bottom: float, band: float,
                count: int) -> list[tuple[float, float, float]]:
    """The `count` Z bands of width `band` holding the most error volume, worst first."""
    index = np.floor((z - bottom) / band).astype(int)
    totals = np.bincount(index, weights=volume)
    order = np.argsort(totals)[::-1][:count]
    return [(float(bottom + i * band), float(bottom + (i + 1) * band), float(totals[i]))
            for i in order if totals[i] > 0]
