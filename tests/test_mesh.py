"""Reading, repair, orientation and placement of the part."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from conftest import shared_model_params
from host.config import load_printer
from slicer.errors import MeshError, SliceError
from slicer.meshrepair import signed_volume
from slicer.mesh import Mesh, load_stl, mesh_from_triangles, mesh_from_trimesh, orient, place_on_bed
from slicer.settings import MachineSpec

BOX_CORNERS = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
BOX_FACES = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])


def box_triangles(size=(1.0, 1.0, 1.0)):
    return (BOX_CORNERS * size)[BOX_FACES]


def write_binary(path, triangles, header=b"adahost test"):
    records = np.zeros(len(triangles), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)),
                                              ("a", "<u2")])
    records["v"] = triangles
    path.write_bytes(header.ljust(80, b" ") + np.uint32(len(triangles)).tobytes()
                     + records.tobytes())
    return path


def write_ascii(path, triangles, keyword_case=str.lower):
    lines = ["solid part"]
    for tri in triangles:
        lines += ["facet normal 0 0 0", "outer loop"]
        lines += [f"{keyword_case('vertex')} {float(x)!r} {float(y)!r} {float(z)!r}"
                  for x, y, z in tri]
        lines += ["endloop", "endfacet"]
    path.write_text("\n".join(lines + ["endsolid part", ""]))
    return path


def test_ascii_and_binary_of_the_same_mesh_read_equal(tmp_path):
    tris = box_triangles((20.0, 10.5, 3.25))
    a = load_stl(write_ascii(tmp_path / "box_a.stl", tris))
    b = load_stl(write_binary(tmp_path / "box_b.stl", tris))
    assert (a.source_format, b.source_format) == ("ascii", "binary")
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
    assert a.name == "box_a"
    assert a.volume == pytest.approx(20 * 10.5 * 3.25)


def test_ascii_of_a_real_part_reads_like_its_binary(tmp_path, example_stl):
    binary = load_stl(example_stl)
    text = trimesh.exchange.stl.export_stl_ascii(binary.to_trimesh())
    (tmp_path / "bracket.stl").write_text(text)
    ascii_ = load_stl(tmp_path / "bracket.stl")
    assert ascii_.source_format == "ascii"
    assert ascii_.facet_count == binary.facet_count
    assert ascii_.volume == pytest.approx(binary.volume, rel=1e-6)
    assert np.allclose(ascii_.bounds, binary.bounds, atol=1e-5)


def test_capital_keywords_in_ascii_are_read(tmp_path):
    mesh = load_stl(write_ascii(tmp_path / "caps.stl", box_triangles(), keyword_case=str.upper))
    assert mesh.facet_count == 12


def test_ascii_with_two_solids_reads_like_one(tmp_path):
    """Not the usual 21-token layout, so the general token reader does it."""
    tris = box_triangles((3.0, 2.0, 1.0))
    one = write_ascii(tmp_path / "one.stl", tris).read_text()
    first, second = write_ascii(tmp_path / "a.stl", tris[:6]).read_text(), \
        write_ascii(tmp_path / "b.stl", tris[6:]).read_text()
    (tmp_path / "two.stl").write_text(first + second.replace("solid part", "solid lid", 1))
    a, b = load_stl(tmp_path / "two.stl"), load_stl(tmp_path / "one.stl")
    assert one.count("endsolid") == 1
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)


def test_binary_whose_header_starts_with_solid_is_read_as_binary(tmp_path):
    path = write_binary(tmp_path / "sneaky.stl", box_triangles(), header=b"solid made by CAD")
    mesh = load_stl(path)
    assert mesh.source_format == "binary" and mesh.facet_count == 12


def test_properties_of_a_box():
    mesh = mesh_from_triangles(box_triangles((4.0, 2.0, 1.0)), name="box")
    assert mesh.facet_count == 12 and len(mesh.vertices) == 8
    assert mesh.triangles.shape == (12, 3, 3)
    assert mesh.bounds == pytest.approx(np.array([[0, 0, 0], [4, 2, 1]]))
    assert mesh.volume == pytest.approx(8.0)
    assert np.linalg.norm(mesh.normals, axis=1) == pytest.approx(np.ones(12))
    outward = mesh.triangles.mean(axis=1) - mesh.vertices.mean(axis=0)
    assert (np.einsum("ij,ij->i", mesh.normals, outward) > 0).all()
    assert mesh.to_trimesh().is_watertight
    assert mesh.repairs == ()  # every STL repeats its vertices: merging them is no repair


def test_merged_vertices_are_shared_by_facets():
    mesh = mesh_from_trimesh(trimesh.creation.icosphere(subdivisions=2))
    # every edge of a closed manifold is used by exactly two facets
    _, counts = np.unique(mesh.face_edges, return_counts=True)
    assert (counts == 2).all()
    assert mesh.face_edges.max() + 1 == 3 * mesh.facet_count // 2


def test_inside_out_mesh_is_turned_outward():
    mesh = mesh_from_triangles(box_triangles()[:, ::-1])
    assert mesh.volume == pytest.approx(1.0)
    assert "turned inside-out facets outward" in mesh.repairs


def test_inconsistent_winding_is_made_consistent_per_body():
    a = box_triangles()
    b = box_triangles() + [3.0, 0, 0]
    a[[1, 4, 9]] = a[[1, 4, 9]][:, ::-1]
    b = b[:, ::-1]  # the second body wholly inside out as well
    mesh = mesh_from_triangles(np.concatenate([a, b]))
    assert mesh.volume == pytest.approx(2.0)
    assert any("winding" in r for r in mesh.repairs)
    first = mesh.triangles.mean(axis=1)[:, 0] < 2
    for body in (first, ~first):
        assert signed_volume(mesh.vertices, mesh.faces[body]) == pytest.approx(1.0)


def test_degenerate_and_duplicate_facets_are_dropped():
    tris = box_triangles()
    collapsed = np.array([[[0, 0, 0], [0, 0, 0], [1, 1, 1]]], float)
    mesh = mesh_from_triangles(np.concatenate([tris, tris[:3], collapsed]))
    assert mesh.facet_count == 12 and mesh.volume == pytest.approx(1.0)
    assert "dropped 1 degenerate facet" in mesh.repairs
    assert "dropped 3 duplicate facets" in mesh.repairs
    assert len(mesh.repairs) == 2


def test_a_missing_facet_is_filled():
    mesh = mesh_from_triangles(box_triangles()[1:])
    assert mesh.facet_count == 12 and mesh.volume == pytest.approx(1.0)
    assert "filled 1 missing facet" in mesh.repairs


def test_a_missing_square_of_two_facets_is_filled():
    mesh = mesh_from_triangles(box_triangles()[2:])
    assert mesh.facet_count == 12 and mesh.volume == pytest.approx(1.0)
    assert "filled 2 missing facets" in mesh.repairs


def test_a_large_hole_is_refused():
    with pytest.raises(MeshError, match="not closed: 6 open edges"):
        mesh_from_triangles(box_triangles()[2:-2], name="two-sides-missing")


def test_generated_source_names_itself_in_errors():
    with pytest.raises(MeshError, match="^cube: flat part"):
        mesh_from_triangles(box_triangles((1.0, 1.0, 0.0)), name="cube")


@pytest.mark.parametrize("axis, extents", [("z", (10, 20, 30)), ("x", (20, 30, 10)),
                                           ("y", (30, 10, 20))])
def test_orient_brings_the_chosen_axis_up(axis, extents):
    mesh = mesh_from_triangles(box_triangles((10.0, 20.0, 30.0)))
    turned = orient(mesh, axis)
    assert turned.extents == pytest.approx(extents)
    assert turned.volume == pytest.approx(6000.0)  # a rotation: still outward, not mirrored


def test_orient_axis_x_puts_the_part_x_extent_vertical():
    # a wedge rising along +x: after axis x its tall end must be at the top
    wedge = mesh_from_trimesh(trimesh.creation.cone(radius=2, height=10, sections=16)
                              .apply_transform(trimesh.transformations.rotation_matrix(
                                  np.pi / 2, [0, 1, 0])))
    up = orient(wedge, "x")
    apex = up.vertices[np.argmax(wedge.vertices[:, 0])]
    assert apex[2] == pytest.approx(up.bounds[1, 2])


def test_rotate_about_the_build_axis():
    mesh = mesh_from_triangles(box_triangles((10.0, 20.0, 30.0)))
    quarter = orient(mesh, "z", 90.0)
    assert quarter.extents == pytest.approx([20, 10, 30])
    # counter-clockwise seen from above: the +x corner goes to +y
    corner = orient(mesh_from_triangles(box_triangles((10.0, 20.0, 30.0)) + [5, 0, 0]), "z", 90)
    assert corner.bounds[:, 1] == pytest.approx([5, 15])
    eighth = orient(mesh, "x", 45.0)
    assert eighth.extents[2] == pytest.approx(10.0)
    assert eighth.extents[0] == pytest.approx((20 + 30) / np.sqrt(2))
    assert orient(mesh, "z", 360.0) is mesh


def test_orient_rejects_an_unknown_axis():
    with pytest.raises(SliceError, match="axis 'w'"):
        orient(mesh_from_triangles(box_triangles()), "w")


def test_place_on_bed_centres_the_part_at_z_zero():
    machine = load_printer("generic_marlin").machine
    mesh = mesh_from_triangles(box_triangles((10.0, 20.0, 5.0)) + [-100, 40, 17])
    placed = place_on_bed(mesh, machine)
    lo, hi = placed.bounds
    assert lo[2] == 0.0 and hi[2] == pytest.approx(5.0)
    assert 0.5 * (lo[:2] + hi[:2]) == pytest.approx([machine.bed_x / 2, machine.bed_y / 2])
    assert placed.volume == pytest.approx(mesh.volume)


def test_place_on_a_centre_origin_bed():
    machine = MachineSpec(bed_x=200, bed_y=200, max_z=200, origin_at_center=True,
                          filament_diameter=1.75, hotend_max_temp=280, bed_max_temp=110)
    placed = place_on_bed(mesh_from_triangles(box_triangles((10.0, 20.0, 5.0)) + 7), machine)
    assert placed.bounds == pytest.approx(np.array([[-5, -10, 0], [5, 10, 5]]))


@pytest.mark.parametrize("size", [(230.0, 10.0, 10.0), (10.0, 221.0, 10.0), (10, 10, 251.0)])
def test_a_part_too_big_is_refused_with_both_sizes(size):
    machine = load_printer("generic_marlin").machine
    mesh = mesh_from_triangles(box_triangles(size), name="big")
    with pytest.raises(SliceError) as caught:
        place_on_bed(mesh, machine)
    message = str(caught.value)
    assert f"{size[0]:.1f} x {size[1]:.1f} x {size[2]:.1f} mm" in message
    assert f"{machine.bed_x:g} x {machine.bed_y:g} x {machine.max_z:g} mm" in message


def test_a_part_exactly_the_bed_size_fits():
    machine = load_printer("generic_marlin").machine
    size = (machine.bed_x, machine.bed_y, machine.max_z)
    placed = place_on_bed(mesh_from_triangles(box_triangles(size)), machine)
    assert placed.bounds[0] == pytest.approx([0, 0, 0])


def test_mesh_is_immutable():
    mesh = mesh_from_triangles(box_triangles())
    with pytest.raises(AttributeError):
        mesh.name = "other"
    assert isinstance(mesh, Mesh)


@pytest.mark.shared
@pytest.mark.parametrize("path", shared_model_params())
def test_every_shared_model_loads_closed_and_outward(path):
    mesh = load_stl(path)
    assert mesh.facet_count > 0 and mesh.volume > 0
    assert mesh.source_format == "binary"
    assert mesh.name == path.stem
    placed = place_on_bed(mesh, load_printer("raise3d_n2").machine)
    assert placed.bounds[0, 2] == 0.0


def test_vertex_merge_survives_a_hash_collision(monkeypatch):
    import slicer.meshrepair as meshrepair

    # every point in one hash bucket: the check must notice and sort for real
    monkeypatch.setattr(meshrepair, "_hash", lambda bits: np.zeros(len(bits), np.uint64))
    tris = box_triangles((2.0, 3.0, 4.0))
    vertices, faces = meshrepair.merge_vertices(tris)
    assert len(vertices) == 8
    assert np.array_equal(vertices[faces], tris)


def test_vertex_merge_keeps_mirror_images_apart():
    """Points that differ only in signs or by swapped coordinates stay distinct."""
    pts = np.array([[x, y, z] for x in (-1.5, 1.5) for y in (-1.5, 1.5) for z in (-2.0, 2.0)]
                   + [[1.5, 2.0, -1.5], [2.0, 1.5, -1.5], [-0.0, 0.0, 1.0], [0.0, -0.0, 1.0]])
    from slicer.meshrepair import merge_vertices

    vertices, faces = merge_vertices(pts[np.arange(12).reshape(4, 3)])
    assert len(vertices) == 11
    assert np.array_equal(vertices[faces].reshape(-1, 3), pts + 0.0)
