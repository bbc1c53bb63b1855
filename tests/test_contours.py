"""Sections: loops, holes, islands in holes, areas against geometry, and the shared models."""
from __future__ import annotations

import numpy as np
import pytest
import shapely
import trimesh

import slicer.intersect
from conftest import shared_model_params
from slicer.contours import horizontal_face_heights, section_areas, section_loops, slice_sections
from slicer.mesh import load_stl, mesh_from_trimesh, mesh_from_triangles


def tube(r_in, r_out, height=10.0, sections=64):
    return trimesh.creation.annulus(r_in, r_out, height=height, sections=sections)


def ngon_area(r, n):
    return 0.5 * n * r * r * np.sin(2 * np.pi / n)


def test_tube_section_is_one_polygon_with_one_hole():
    mesh = mesh_from_trimesh(tube(4, 8))
    (sec,) = slice_sections(mesh, np.array([1.0]))
    assert len(sec.geoms) == 1 and len(sec.geoms[0].interiors) == 1
    assert sec.area == pytest.approx(ngon_area(8, 64) - ngon_area(4, 64))
    poly = sec.geoms[0]
    assert poly.exterior.is_ccw and not poly.interiors[0].is_ccw
    assert not sec.contains(shapely.Point(0, 0)) and sec.contains(shapely.Point(6, 0))


def test_tube_inside_a_tube_gives_an_island_inside_the_hole():
    core = trimesh.creation.cylinder(radius=1, height=10, sections=16)
    both = trimesh.util.concatenate([tube(6, 9), tube(2, 4), core])
    mesh = mesh_from_trimesh(both)
    (sec,) = slice_sections(mesh, np.array([0.0]))
    assert sec.is_valid
    assert sorted(len(p.interiors) for p in sec.geoms) == [0, 1, 1]
    expected = (ngon_area(9, 64) - ngon_area(6, 64) + ngon_area(4, 64) - ngon_area(2, 64)
                + ngon_area(1, 16))
    assert sec.area == pytest.approx(expected)
    for inside in [(7.5, 0), (3, 0), (0.0, 0.0)]:
        assert sec.contains(shapely.Point(inside))
    for outside in [(5, 0), (1.5, 0), (10, 0)]:
        assert not sec.contains(shapely.Point(outside))


def test_loops_are_ccw_outside_and_cw_for_holes():
    mesh = mesh_from_trimesh(tube(4, 8))
    loops = section_loops(mesh, np.array([0.0]))
    assert loops.count == 2
    assert sorted(np.sign(loops.area)) == [-1, 1]
    outer = int(np.argmax(loops.area))
    assert loops.area[outer] == pytest.approx(ngon_area(8, 64))


def test_cylinder_area_is_the_inscribed_polygons():
    mesh = mesh_from_trimesh(trimesh.creation.cylinder(radius=5, height=20, sections=90))
    zs = np.linspace(-9.9, 9.9, 50)
    areas = section_areas(mesh, zs)
    assert areas == pytest.approx(np.full(50, ngon_area(5, 90)), rel=1e-12)
    assert areas == pytest.approx(np.pi * 25, rel=1e-2)


def test_sphere_areas_follow_pi_r2_minus_z2():
    r = 10.0
    mesh = mesh_from_trimesh(trimesh.creation.icosphere(subdivisions=5, radius=r))
    zs = np.linspace(-9, 9, 37)
    areas = section_areas(mesh, zs)
    # the mesh is inscribed: its sections are a little smaller, more so near the poles
    assert areas == pytest.approx(np.pi * (r * r - zs * zs), rel=5e-3)
    assert (areas <= np.pi * (r * r - zs * zs) + 1e-9).all()


def test_section_areas_agree_with_the_polygons_on_the_bracket(example_stl):
    mesh = load_stl(example_stl)
    zs = np.arange(0.05, mesh.bounds[1, 2], 0.1)
    polygons = np.array([s.area for s in slice_sections(mesh, zs)])
    assert section_areas(mesh, zs) == pytest.approx(polygons, rel=1e-9, abs=1e-9)
    # the volume is the integral of the areas (midpoint rule on a fine grid)
    fine = np.arange(0.0025, mesh.bounds[1, 2], 0.005)
    assert section_areas(mesh, fine).sum() * 0.005 == pytest.approx(mesh.volume, rel=2e-3)


def test_heights_in_any_order_and_repeated_come_back_in_place():
    mesh = mesh_from_trimesh(trimesh.creation.cone(radius=5, height=10, sections=32))
    zs = np.array([7.0, 1.0, 4.0, 1.0, 20.0, -3.0])
    areas = section_areas(mesh, zs)
    sections = slice_sections(mesh, zs)
    assert [s.area for s in sections] == pytest.approx(list(areas), abs=1e-12)
    scale = (1 - zs / 10) ** 2
    expected = np.where((zs > 0) & (zs < 10), ngon_area(5, 32) * scale, 0.0)
    assert areas == pytest.approx(expected, rel=1e-9, abs=1e-12)
    assert sections[4].is_empty and sections[5].is_empty


def test_chunked_planes_give_the_same_sections(monkeypatch, example_stl):
    mesh = load_stl(example_stl)
    zs = np.linspace(0.1, 25.9, 80)
    whole_areas = section_areas(mesh, zs)
    whole = slice_sections(mesh, zs)
    monkeypatch.setattr(slicer.intersect, "CHUNK_PAIRS", 500)
    assert len(slicer.intersect.PlaneSpans(mesh, zs).chunks()) > 10
    assert section_areas(mesh, zs) == pytest.approx(whole_areas, rel=1e-12)
    assert all(a.equals(b) for a, b in zip(slice_sections(mesh, zs), whole))


def test_boxes_touching_along_an_edge_share_it_without_confusion():
    """Two boxes meeting on one edge: merged vertices make that edge four facets' edge."""
    a = trimesh.creation.box(bounds=[[0, 0, 0], [1, 1, 1]])
    b = trimesh.creation.box(bounds=[[1, 1, 0], [2, 2, 1]])
    mesh = mesh_from_trimesh(trimesh.util.concatenate([a, b]))
    (sec,) = slice_sections(mesh, np.array([0.5]))
    assert sec.is_valid and sec.area == pytest.approx(2.0)
    assert section_areas(mesh, np.array([0.5]))[0] == pytest.approx(2.0)


def test_overlapping_bodies_give_their_union():
    a = trimesh.creation.box(bounds=[[0, 0, 0], [2, 2, 1]])
    b = trimesh.creation.box(bounds=[[1, 1, 0], [3, 3, 1]])
    mesh = mesh_from_trimesh(trimesh.util.concatenate([a, b]))
    (sec,) = slice_sections(mesh, np.array([0.5]))
    assert sec.is_valid and sec.area == pytest.approx(7.0)


def test_horizontal_face_heights_merge_within_tolerance():
    a = trimesh.creation.box(bounds=[[0, 0, 0], [1, 1, 1]])
    b = trimesh.creation.box(bounds=[[3, 0, 1e-8], [4, 1, 2]])
    mesh = mesh_from_trimesh(trimesh.util.concatenate([a, b]))
    assert horizontal_face_heights(mesh) == pytest.approx([5e-9, 1.0, 2.0], abs=1e-8)
    assert len(horizontal_face_heights(mesh, tol=1e-12)) == 4


def test_no_planes_and_planes_missing_the_part():
    mesh = mesh_from_trimesh(trimesh.creation.box())
    assert slice_sections(mesh, np.array([])) == []
    assert section_areas(mesh, np.array([])).shape == (0,)
    assert all(s.is_empty and s.geom_type == "MultiPolygon"
               for s in slice_sections(mesh, np.array([-5.0, 5.0])))


@pytest.mark.shared
@pytest.mark.parametrize("path", shared_model_params())
def test_every_shared_model_slices_at_0_2_mm_into_valid_polygons(path):
    mesh = load_stl(path)
    lo, hi = mesh.bounds[:, 2]
    zs = np.arange(lo + 0.1, hi, 0.2)
    sections = slice_sections(mesh, zs)
    assert len(sections) == len(zs)
    assert all(s.is_valid and s.geom_type == "MultiPolygon" for s in sections)
    areas = np.array([s.area for s in sections])
    assert (areas > 0).all()
    fast = section_areas(mesh, zs)
    assert fast == pytest.approx(areas, rel=1e-9)
    # summed slabs approximate the volume
    assert areas.sum() * 0.2 == pytest.approx(mesh.volume, rel=0.03)
