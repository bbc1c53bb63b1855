"""Table 2 of the paper: the ten positional cases of a facet and a slicing plane, each on a
hand-built mesh whose vertex, edge or facet lies exactly on the plane.

The rule under test: a vertex on the plane counts as above it, so a section at z is the limit
of the sections just below z, with no gaps, no stray points and no duplicate points.
"""
from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import example, given, settings
from hypothesis import strategies as st

from slicer.contours import horizontal_face_heights, section_areas, section_loops, slice_sections
from slicer.mesh import mesh_from_triangles


def convex_mesh(vertices, faces, shift=(0.0, 0.0, 0.0)):
    """A mesh from hand-listed faces, each turned to face away from the centroid."""
    v = np.asarray(vertices, float) + shift
    f = np.asarray(faces)
    tris = v[f]
    normal = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    inward = np.einsum("ij,ij->i", normal, tris.mean(axis=1) - v.mean(axis=0)) < 0
    tris[inward] = tris[inward][:, ::-1]
    return tris


def box(x0, x1, y0, y1, z0, z1):
    v = [[x, y, z] for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)]
    f = [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
         [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]
    return convex_mesh(v, f)


TETRA_FACES = [[0, 1, 2], [0, 1, 3], [1, 2, 3], [0, 2, 3]]


def tetra(a, b, c, d, shift=(0.0, 0.0, 0.0)):
    return convex_mesh([a, b, c, d], TETRA_FACES, shift)


def cases_at(tris: np.ndarray, z: float) -> set[int]:
    """Table 2's case of each facet against the plane z (8: above, 9: below)."""
    found = set()
    for zs in tris[:, :, 2]:
        on, above, below = (zs == z).sum(), (zs > z).sum(), (zs < z).sum()
        found.add({(0, 1, 2): 1, (0, 2, 1): 2, (1, 1, 1): 3, (1, 0, 2): 4, (1, 2, 0): 5,
                   (2, 0, 1): 6, (2, 1, 0): 7, (0, 3, 0): 8, (0, 0, 3): 9,
                   (3, 0, 0): 10}[(on, above, below)])
    return found


def hull_section_area(points: np.ndarray, z: float) -> float:
    """Section area of a convex solid, independently: the hull of every vertex pair's crossing."""
    crossings = []
    for i in range(len(points)):
        for j in range(len(points)):
            a, b = points[i], points[j]
            if a[2] <= z <= b[2] and a[2] != b[2]:
                t = (z - a[2]) / (b[2] - a[2])
                crossings.append(a[:2] + t * (b[:2] - a[:2]))
            elif a[2] == z:
                crossings.append(a[:2])
    return shapely.MultiPoint(crossings).convex_hull.area if crossings else 0.0


def section(tris, z):
    mesh = mesh_from_triangles(tris)
    sec = slice_sections(mesh, np.array([z]))[0]
    loops = section_loops(mesh, np.array([z]))
    return mesh, sec, loops


def assert_clean(sec):
    assert sec.is_valid
    for poly in sec.geoms:
        for ring in [poly.exterior, *poly.interiors]:
            pts = np.asarray(ring.coords)[:-1]
            assert len(np.unique(pts, axis=0)) == len(pts), "duplicate point in a loop"


def assert_areas_agree(mesh, sec, z):
    assert section_areas(mesh, np.array([z]))[0] == pytest.approx(sec.area, rel=1e-9, abs=1e-12)


APEX_UP = tetra([0, 0, 0], [6, 0, 0], [0, 6, 0], [1, 1, 4])
APEX_DOWN = tetra([0, 0, 4], [6, 0, 4], [0, 6, 4], [1, 1, 0])


@pytest.mark.parametrize("tris, z, cases", [(APEX_UP, 1.0, {1, 9}), (APEX_DOWN, 3.0, {2, 8})],
                         ids=["case1-one-above", "case2-two-above"])
def test_cases_1_2_facets_crossing_the_plane(tris, z, cases):
    assert cases_at(tris, z) == cases
    mesh, sec, loops = section(tris, z)
    assert loops.count == 1
    assert sec.area == pytest.approx(18.0 * (3 / 4) ** 2)  # similar triangle, scale 3/4
    assert len(sec.geoms[0].exterior.coords) - 1 == 3
    assert_clean(sec)
    assert_areas_agree(mesh, sec, z)


def test_case_3_plane_through_a_vertex_between_its_neighbours():
    pts = np.array([[0, 0, 0], [6, 1, 1], [1, 5, 2], [2, 2, 4]], float)
    tris = tetra(*pts)
    assert 3 in cases_at(tris, 1.0)
    mesh, sec, loops = section(tris, 1.0)
    assert loops.count == 1
    assert sec.area == pytest.approx(hull_section_area(pts, 1.0))
    ring = np.asarray(sec.geoms[0].exterior.coords)[:-1]
    assert len(ring) == 3 and (np.abs(ring - [6, 1]).sum(axis=1) < 1e-12).sum() == 1
    assert_clean(sec)
    assert_areas_agree(mesh, sec, 1.0)


@pytest.mark.parametrize("apex_z, tris, case", [
    (4.0, tetra([20, 0, 0], [26, 0, 0], [20, 6, 0], [21, 1, 4]), 4),
    (4.0, tetra([20, 0, 8], [26, 0, 8], [20, 6, 8], [21, 1, 4]), 5),
], ids=["case4-apex-up-touches", "case5-apex-down-touches"])
def test_cases_4_5_single_vertex_contact_adds_nothing(apex_z, tris, case):
    assert case in cases_at(tris, apex_z)
    alone = mesh_from_triangles(tris)
    assert section_loops(alone, np.array([apex_z])).count == 0
    assert slice_sections(alone, np.array([apex_z]))[0].is_empty
    with_box = np.concatenate([box(0, 10, 0, 10, 0, 8), tris])
    mesh, sec, loops = section(with_box, apex_z)
    assert loops.count == 1 and len(sec.geoms) == 1
    assert sec.area == pytest.approx(100.0)
    assert sec.bounds == pytest.approx((0, 0, 10, 10))
    assert_clean(sec)
    assert_areas_agree(mesh, sec, apex_z)


def rhombus_prism(length=10.0):
    """Along x, cross-section a rhombus in (y, z) whose side corners lie on z = 1."""
    yz = [(0, 1), (1, 0), (2, 1), (1, 2)]
    v = [[x, y, z] for x in (0.0, length) for (y, z) in yz]
    sides = []
    for k in range(4):
        a, b = k, (k + 1) % 4
        sides += [[a, b, b + 4], [a, b + 4, a + 4]]
    caps = [[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]]  # diagonals 0-2 and 4-6 on z = 1
    return convex_mesh(v, sides + caps)


def test_cases_6_7_edges_lying_on_the_plane():
    tris = rhombus_prism()
    assert {6, 7} <= cases_at(tris, 1.0)
    mesh, sec, loops = section(tris, 1.0)
    assert loops.count == 1
    assert sec.area == pytest.approx(20.0)
    assert sec.bounds == pytest.approx((0, 0, 10, 2))
    assert_clean(sec)
    assert_areas_agree(mesh, sec, 1.0)


def test_cases_6_7_ridge_on_the_plane_is_no_section():
    ridge = convex_mesh([[x, y, z] for x in (0, 10) for (y, z) in [(0, 0), (2, 0), (1, 1)]],
                        [[0, 1, 2], [3, 4, 5], [0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4],
                         [2, 0, 3], [2, 3, 5]])
    assert 6 in cases_at(ridge, 1.0)
    mesh = mesh_from_triangles(ridge)
    assert section_loops(mesh, np.array([1.0])).count == 0
    assert slice_sections(mesh, np.array([1.0]))[0].is_empty


def test_cases_8_9_facets_off_the_plane_give_no_segments():
    tris = box(0, 10, 0, 10, 0, 4)
    assert {8, 9} <= cases_at(tris, 2.0)
    mesh, sec, loops = section(tris, 2.0)
    assert loops.count == 1
    # only the 8 side facets cross: their 8 points, the top and bottom add none
    assert len(loops.points) == 8
    assert sec.area == pytest.approx(100.0)
    assert_clean(sec)


def test_case_10_facet_in_the_plane_belongs_to_the_solid_below():
    tris = box(0, 10, 0, 10, 0, 4)
    assert 10 in cases_at(tris, 4.0)
    mesh = mesh_from_triangles(tris)
    top, bottom = slice_sections(mesh, np.array([4.0, 0.0]))
    assert top.area == pytest.approx(100.0) and bottom.is_empty
    assert_clean(top)
    assert_areas_agree(mesh, top, 4.0)
    assert list(horizontal_face_heights(mesh)) == [0.0, 4.0]


def test_case_10_step_face_in_the_plane_between_two_blocks():
    """A wide block with a narrow one standing on it: two closed bodies that share vertices and
    touch in the plane z = 4, where the step's horizontal facets lie."""
    tris = np.concatenate([box(0, 20, 0, 10, 0, 4), box(0, 10, 0, 10, 4, 8)])
    mesh = mesh_from_triangles(tris)
    assert mesh.repairs == () and len(mesh.vertices) == 14  # nothing to repair; 2 corners shared
    assert 10 in cases_at(mesh.triangles, 4.0)
    at_step, above, below = slice_sections(mesh, np.array([4.0, 4.0 + 1e-9, 4.0 - 1e-9]))
    assert at_step.area == pytest.approx(below.area) == pytest.approx(200.0)
    assert above.area == pytest.approx(100.0)
    assert section_loops(mesh, np.array([4.0])).count == 1
    assert_clean(at_step)
    assert list(horizontal_face_heights(mesh)) == [0.0, 4.0, 8.0]


OCTAHEDRON = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]],
                      float)
OCTA_FACES = [[a, b, c] for a in (0, 1) for b in (2, 3) for c in (4, 5)]


@settings(max_examples=60, deadline=None)
@given(angles=st.tuples(*[st.floats(0, 2 * np.pi)] * 3),
       pick=st.integers(0, 5), scale=st.floats(0.5, 30))
# turned by the smallest normal float: halves a few ulps thin, whose 1 / w overflows
@example(angles=(2.2250738585072014e-308, 0.0, 0.0), pick=0, scale=4.0)
def test_plane_through_any_vertex_of_a_turned_solid(angles, pick, scale):
    """Whatever vertex, edge or facet the plane meets exactly, the section is the convex
    hull's, clean and valid."""
    a, b, c = angles
    rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    rz = np.array([[np.cos(c), -np.sin(c), 0], [np.sin(c), np.cos(c), 0], [0, 0, 1]])
    pts = scale * OCTAHEDRON @ (rz @ ry @ rx).T
    tris = convex_mesh(pts, OCTA_FACES)
    z = pts[pick, 2]
    if z == pts[:, 2].min():
        z = pts[:, 2].max()  # the lowest vertex has the empty section by the rule
    mesh, sec, _ = section(tris, z)
    assert sec.area == pytest.approx(hull_section_area(pts, z), rel=1e-7, abs=1e-9 * scale**2)
    assert_clean(sec)
    assert_areas_agree(mesh, sec, z)


def test_planes_through_every_vertex_height_of_a_real_part(example_stl):
    """On the bracket, planes exactly at its vertex heights (every case at once, on curved and
    flat faces): valid clean sections, equal to the sections an instant below."""
    from slicer.mesh import load_stl

    mesh = load_stl(example_stl)
    heights = np.unique(mesh.vertices[:, 2])
    heights = heights[heights > heights[0]]
    at = slice_sections(mesh, heights)
    below = section_areas(mesh, heights - 1e-9)
    # abs: a facet sloping away from a ridge at the very top gives a sliver an instant below
    assert np.array([s.area for s in at]) == pytest.approx(below, rel=1e-6, abs=1e-4)
    for sec in at:
        assert_clean(sec)
    assert_areas_agree_many(mesh, at, heights)


def assert_areas_agree_many(mesh, sections, zs):
    fast = section_areas(mesh, zs)
    assert fast == pytest.approx([s.area for s in sections], rel=1e-9, abs=1e-9)
