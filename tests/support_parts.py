"""Test parts with overhangs, made from 2-D profiles with trimesh (no files needed).

Each profile is drawn in the XZ plane (x across, z up), extruded `depth` mm and turned so the
extrusion runs along Y: a T, a bridge between two pillars, a block with a horizontal hole.
"""
from __future__ import annotations

import numpy as np
import shapely
import trimesh

from slicer.mesh import Mesh, mesh_from_trimesh


def profile_part(profile: shapely.Polygon, depth: float, name: str) -> Mesh:
    # shapely's constrained Delaunay triangulates the profile (holes too), so no
    # triangulation engine needs installing for trimesh
    triangles = shapely.get_parts(shapely.constrained_delaunay_triangles(profile))
    corners = np.stack([np.asarray(t.exterior.coords)[:3] for t in triangles])
    vertices, inverse = np.unique(corners.reshape(-1, 2), axis=0, return_inverse=True)
    faces = inverse.reshape(-1, 3)
    tm = trimesh.creation.extrude_triangulation(vertices, faces, depth)
    # +90 degrees about X: the profile's y becomes z (up), the extrusion runs along -y
    tm.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    return mesh_from_trimesh(tm, name)


def t_part(depth: float = 10.0) -> Mesh:
    """A stem 6 mm wide and 15 mm high under a bar 30 x 5 mm: 12 mm arms over air."""
    profile = shapely.union(shapely.box(-3, 0, 3, 15), shapely.box(-15, 15, 15, 20))
    return profile_part(profile, depth, "tee")


def bridge_part(span: float = 10.0, depth: float = 10.0) -> Mesh:
    """Two 5 mm pillars 10 mm high, `span` mm apart, under a 3 mm deck."""
    half = span / 2
    profile = shapely.union_all([shapely.box(-half - 5, 0, -half, 10),
                                 shapely.box(half, 0, half + 5, 10),
                                 shapely.box(-half - 5, 10, half + 5, 13)])
    return profile_part(profile, depth, "bridge")


def holed_block(radius: float = 6.0, depth: float = 20.0) -> Mesh:
    """A 30 x 30 block (x, z) with a horizontal round hole of `radius` at mid-height."""
    profile = shapely.difference(shapely.box(-15, 0, 15, 30),
                                 shapely.Point(0, 15).buffer(radius, quad_segs=32))
    return profile_part(profile, depth, "holed")
