"""Independent checks of a layer schedule, and the meshes the schedule tests build.

The checker recomputes each final layer's section areas and cusp height from the triangles with
its own code (a per-facet loop of plain geometry, no shared helpers with the scheduler), so a
scheduler bug cannot hide behind the same bug in its evaluation.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh


@dataclass
class BareMesh:
    """What the schedule reads of a mesh, for shapes slicer.mesh would refuse to build."""

    vertices: np.ndarray
    faces: np.ndarray

    @property
    def triangles(self) -> np.ndarray:
        return self.vertices[self.faces]

    @property
    def normals(self) -> np.ndarray:
        tri = self.triangles
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        length = np.linalg.norm(n, axis=1, keepdims=True)
        return np.divide(n, length, out=np.zeros_like(n), where=length > 0)

    @property
    def bounds(self) -> np.ndarray:
        return np.array([self.vertices.min(axis=0), self.vertices.max(axis=0)])


def placed(tm: trimesh.Trimesh):
    """A slicer.mesh.Mesh standing on z = 0."""
    from slicer.mesh import mesh_from_trimesh

    tm = tm.copy()
    tm.apply_translation([0, 0, -tm.bounds[0, 2]])
    return mesh_from_trimesh(tm)


def load_placed(path):
    return placed(trimesh.load(path, force="mesh"))


def reference_area(triangles: np.ndarray, z: float) -> float:
    """Section area at z by the shoelace sum of the facet segments, each oriented by its normal."""
    total = 0.0
    for tri in triangles:
        d = tri[:, 2] - z
        above = d > 0
        if above.all() or (~above).all():
            continue
        pts = []
        for i in range(3):
            a, b = tri[i], tri[(i + 1) % 3]
            da, db = a[2] - z, b[2] - z
            if (da > 0) != (db > 0):
                pts.append(a + (b - a) * (da / (da - db)))
        if len(pts) != 2:
            continue
        n = np.cross(tri[1] - tri[0], tri[2] - tri[0])
        p, q = pts
        direction = q[:2] - p[:2]
        # travel with the material on the left: outward normal to the right of the direction
        if direction[0] * n[1] - direction[1] * n[0] > 0:
            p, q = q, p
        total += 0.5 * (p[0] * q[1] - q[0] * p[1])
    return total


def reference_areas(triangles: np.ndarray, zs) -> np.ndarray:
    """reference_area for many heights, only looking at facets that can cross each one."""
    tri = np.asarray(triangles, float)
    zmin, zmax = tri[:, :, 2].min(axis=1), tri[:, :, 2].max(axis=1)
    return np.array([reference_area(tri[(zmin < z) & (zmax > z)], z) for z in np.atleast_1d(zs)])


def reference_cusp(triangles: np.ndarray, bottom: float, top: float) -> float:
    """Classic cusp of a layer: thickness x the largest |n_z| of the sloped facets crossing it."""
    tri = np.asarray(triangles, float)
    zmin, zmax = tri[:, :, 2].min(axis=1), tri[:, :, 2].max(axis=1)
    crossing = (zmin < top - 1e-6) & (zmax > bottom + 1e-6) & (zmax - zmin > 1e-6)
    if not crossing.any():
        return 0.0
    t = tri[crossing]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    nz = np.abs(n[:, 2]) / np.linalg.norm(n, axis=1)
    return (top - bottom) * float(nz.max())


def flat_face_heights(triangles: np.ndarray) -> np.ndarray:
    """z of every facet lying flat, found without the scheduler's code."""
    tri = np.asarray(triangles, float)
    z = tri[:, :, 2]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flat = (np.ptp(z, axis=1) < 1e-7) & (np.linalg.norm(n, axis=1) > 1e-12)
    return np.unique(np.round(z[flat, 0], 7))


def reference_section_areas(mesh, zs):
    """reference_area vectorised over facets (one height at a time): the checker's S_i."""
    tri = np.asarray(mesh.triangles, float)
    zs = np.atleast_1d(np.asarray(zs, float))
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    zmin, zmax = tri[:, :, 2].min(axis=1), tri[:, :, 2].max(axis=1)
    order = np.argsort(zmin)
    out = np.zeros(len(zs))
    for k, z in enumerate(zs):
        cand = order[: np.searchsorted(zmin[order], z)]
        cand = cand[zmax[cand] > z]
        t, nn = tri[cand], n[cand]
        d = t[:, :, 2] - z
        pts = []
        for i in range(3):
            a, b = t[:, i], t[:, (i + 1) % 3]
            da, db = d[:, i], d[:, (i + 1) % 3]
            cross = (da > 0) != (db > 0)
            with np.errstate(divide="ignore", invalid="ignore"):
                p = a + (b - a) * (da / (da - db))[:, None]
            pts.append(np.where(cross[:, None], p, np.nan))
        pts = np.stack(pts, axis=1)  # (F, 3 edges, 3)
        valid = ~np.isnan(pts[:, :, 0])
        two = valid.sum(axis=1) == 2
        pts, valid, nn = pts[two], valid[two], nn[two]
        idx = np.argsort(~valid, axis=1, kind="stable")[:, :2]
        p = np.take_along_axis(pts, idx[:, :, None], axis=1)
        a, b = p[:, 0, :2], p[:, 1, :2]
        d2 = b - a
        flip = d2[:, 0] * nn[:, 1] - d2[:, 1] * nn[:, 0] > 0
        a2 = np.where(flip[:, None], b, a)
        b2 = np.where(flip[:, None], a, b)
        out[k] = 0.5 * np.sum(a2[:, 0] * b2[:, 1] - b2[:, 0] * a2[:, 1])
    return out
