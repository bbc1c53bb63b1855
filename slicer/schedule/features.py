"""Feature heights: where the schedule must put a layer boundary.

The paper's feature contours are the part's horizontal faces (flat tops, steps, hole floors and
ceilings). A layer boundary on each of them makes the face come out at its true height instead of
up to a layer thickness off. They split Z into portions that the strategies fill with layers.

A face is horizontal when its three vertices lie within `FLAT_TOL` (1 nm) of one z; faces at the
same height (within 1 µm) are one feature, weighted by their total area.

Two boundaries closer than the thinnest allowed layer cannot both be kept. `portion_boundaries`
keeps boundaries by priority: the part's bottom and top, then the first layer's top, then features
by area (largest first: a big flat top matters more than a sliver), then region limits. A dropped
feature is *merged* into its nearest kept boundary and reported, never silently lost.
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np

FLAT_TOL = 1e-6  # mm: vertices of a horizontal face differ in z by float noise only
SAME_HEIGHT = 1e-3 * 1e-3  # 1 µm: faces closer than this are the same feature height


@dataclass(frozen=True, slots=True)
class Feature:
    z: float
    area: float  # mm², total area of the horizontal faces at this height


@dataclass(frozen=True, slots=True)
class Merge:
    """A feature height that could not get its own boundary, and where it went."""

    z: float
    into: float
    why: str


def facet_z_range(triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each facet's lowest and highest z (column-wise: several times faster than .min(axis=1))."""
    a, b, c = triangles[:, 0, 2], triangles[:, 1, 2], triangles[:, 2, 2]
    return np.minimum(np.minimum(a, b), c), np.maximum(np.maximum(a, b), c)


def mesh_z_range(mesh) -> tuple[np.ndarray, np.ndarray]:
    """facet_z_range from the vertex heights alone: no (F, 3, 3) triangle array is built."""
    z = mesh.vertices[:, 2][mesh.faces]
    a, b, c = z[:, 0], z[:, 1], z[:, 2]
    return np.minimum(np.minimum(a, b), c), np.maximum(np.maximum(a, b), c)


def feature_heights(mesh, z_range: tuple[np.ndarray, np.ndarray] | None = None) -> list[Feature]:
    """Heights of the part's horizontal faces, lowest first, each with its total face area."""
    zmin, zmax = z_range if z_range is not None else mesh_z_range(mesh)
    flat = np.asarray(mesh.vertices, dtype=float)[mesh.faces[(zmax - zmin) <= FLAT_TOL]]
    z = flat[:, :, 2].mean(axis=1)
    e1 = flat[:, 1, :2] - flat[:, 0, :2]
    e2 = flat[:, 2, :2] - flat[:, 0, :2]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    z, area = z[area > 0], area[area > 0]  # degenerate facets are no faces
    if not len(z):
        return []
    order = np.argsort(z)
    z, area = z[order], area[order]
    starts = np.flatnonzero(np.concatenate(([True], np.diff(z) > SAME_HEIGHT)))
    heights = np.add.reduceat(z * area, starts) / np.add.reduceat(area, starts)
    areas = np.add.reduceat(area, starts)
    return [Feature(float(h), float(a)) for h, a in zip(heights, areas)]


def portion_boundaries(z0: float, z1: float, th_min: float, *, first_top: float | None = None,
                       features: list[Feature] = (), soft: list[float] = ()
                       ) -> tuple[np.ndarray, list[Merge]]:
    """Sorted boundaries splitting [z0, z1] into portions no thinner than `th_min`.

    `first_top` is the first layer's top (if fixed), `soft` are heights worth a boundary but not
    required (region limits). Returns the boundaries and the features that were merged.
    """
    gap = th_min * (1 - 1e-9)
    kept = [z0, z1]
    merges: list[Merge] = []

    def try_keep(z: float) -> float | None:
        """Keep z if far enough from every kept boundary; else return the nearest one."""
        i = bisect.bisect_left(kept, z)
        near = [kept[j] for j in (i - 1, i) if 0 <= j < len(kept)]
        closest = min(near, key=lambda k: abs(k - z))
        if abs(closest - z) < gap:
            return closest
        kept.insert(i, z)
        return None

    if first_top is not None and z0 < first_top < z1:
        try_keep(first_top)
    for f in sorted(features, key=lambda f: -f.area):
        if not z0 < f.z < z1:
            continue  # the bottom and top are boundaries already
        into = try_keep(f.z)
        if into is not None and abs(into - f.z) > SAME_HEIGHT:
            why = ("closer than th_min to a boundary kept for a larger face, the first layer "
                   "or the part's end")
            merges.append(Merge(f.z, into, why))
    for z in soft:
        if z0 < z < z1:
            try_keep(z)
    merges.sort(key=lambda m: m.z)
    return np.array(kept), merges
