"""Skirt and brim geometry on the first layer, read from the move array."""
from __future__ import annotations

import numpy as np
import pytest
import shapely
import trimesh

from host.config import load_printer
from slicer import moves as mv
from slicer.mesh import mesh_from_trimesh
from slicer.pipeline import slice_mesh
from slicer.settings import SliceSettings

MACHINE = load_printer("generic_marlin").machine


def ring_part():
    """A 20 mm square with a 10 mm square hole, 2 mm high: the brim goes outside only."""
    profile = shapely.box(-10, -10, 10, 10).difference(shapely.box(-5, -5, 5, 5))
    triangles = shapely.get_parts(shapely.constrained_delaunay_triangles(profile))
    corners = np.stack([np.asarray(t.exterior.coords)[:3] for t in triangles])
    vertices, inverse = np.unique(corners.reshape(-1, 2), axis=0, return_inverse=True)
    tm = trimesh.creation.extrude_triangulation(vertices, inverse.reshape(-1, 3), 2.0)
    return mesh_from_trimesh(tm, "ring")


def first_layer_lines(result, kind):
    m = result.moves
    rows = np.flatnonzero((m["kind"] == kind) & (m["layer"] == 0))
    return m[rows - 1], m[rows]


def outline(result):
    return result.sections[0]


def test_brim_touches_the_outline_and_reaches_its_width_outside_only():
    result = slice_mesh(ring_part(), SliceSettings(adhesion="brim", brim_width=2.0), MACHINE)
    start, end = first_layer_lines(result, mv.SKIRT)
    assert len(end)
    pts = np.stack([end["x"], end["y"]], axis=1)
    mid = 0.5 * (pts + np.stack([start["x"], start["y"]], axis=1))  # on the lines' straight runs
    part = outline(result)
    edge = part.exterior if part.geom_type == "Polygon" else part.geoms[0].exterior
    d = shapely.distance(edge, shapely.points(mid))
    assert d.min() == pytest.approx(0.2, abs=0.02)  # the first line's centre, half a line out
    assert d.max() == pytest.approx(2.0 - 0.2, abs=0.05)  # 5 lines of 0.4 mm: 2 mm wide
    assert not shapely.contains_xy(part.convex_hull, pts[:, 0], pts[:, 1]).any()  # not in hole
    assert all(r["layer"] == 0 for r in end)
    assert not (result.moves["kind"][result.moves["layer"] > 0] == mv.SKIRT).any()


def test_skirt_stands_its_distance_off_and_none_prints_nothing():
    part = ring_part()
    skirt = slice_mesh(part, SliceSettings(adhesion="skirt", skirt_distance=5, skirt_loops=2),
                       MACHINE)
    start, end = first_layer_lines(skirt, mv.SKIRT)
    hull = outline(skirt).convex_hull.exterior
    mid = 0.5 * np.stack([start["x"] + end["x"], start["y"] + end["y"]], axis=1)
    d = shapely.distance(hull, shapely.points(mid))
    # the straight runs lie 5 mm off the outline (the first loop) and a line further out;
    # the round corners' chords come a little closer
    assert np.isclose(d, 5.0, atol=1e-3).any() and np.isclose(d, 5.4, atol=1e-3).any()
    assert d.min() > 4.75 and d.max() <= 5.4 + 1e-3
    none = slice_mesh(part, SliceSettings(adhesion="none"), MACHINE)
    assert not (none.moves["kind"] == mv.SKIRT).any()
