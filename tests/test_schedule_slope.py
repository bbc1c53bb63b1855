"""slicer.schedule.probe.SlopeProfile against a brute-force scan of the facets."""
import numpy as np
import pytest
import trimesh

from slicer.schedule.probe import SlopeProfile


def brute(tri, normals, lo, hi, box=None):
    zmin, zmax = tri[:, :, 2].min(axis=1), tri[:, :, 2].max(axis=1)
    ok = zmax - zmin > 1e-6
    if box is not None:
        x0, y0, x1, y1 = box
        lo_xy, hi_xy = tri[:, :, :2].min(axis=1), tri[:, :, :2].max(axis=1)
        ok &= (lo_xy[:, 0] <= x1) & (hi_xy[:, 0] >= x0) & (lo_xy[:, 1] <= y1) & (hi_xy[:, 1] >= y0)
    nz = np.abs(normals[:, 2])
    return np.array([nz[ok & (zmin < h) & (zmax > l)].max(initial=0.0) for l, h in zip(lo, hi)])


@pytest.fixture(scope="module")
def blob():
    rng = np.random.default_rng(7)
    tm = trimesh.creation.icosphere(subdivisions=3, radius=10)
    tm.vertices += rng.normal(scale=0.4, size=tm.vertices.shape)  # uneven slopes and spans
    return np.asarray(tm.triangles), np.asarray(tm.face_normals)


@pytest.mark.parametrize("box", [None, (-3.0, -8.0, 4.0, 2.0)])
def test_max_slope_matches_brute_force(blob, box):
    tri, normals = blob
    rng = np.random.default_rng(3)
    lo = rng.uniform(-12, 12, 500)
    hi = lo + rng.choice([1e-4, 0.05, 0.2, 3.0, 30.0], size=500)
    got = SlopeProfile(tri, normals, box).max_slope(lo, hi)
    assert np.array_equal(got, brute(tri, normals, lo, hi, box))
    assert got.max() > 0.9 and (got == 0).any()  # both ends of the range are exercised


def test_facets_touching_an_interval_only_at_its_end_do_not_count():
    tm = trimesh.creation.cone(radius=5, height=10, sections=16)  # side from z=0 to 10
    profile = SlopeProfile(np.asarray(tm.triangles), np.asarray(tm.face_normals))
    side = np.abs(tm.face_normals[:, 2]).min()
    assert profile.max_slope([10.0], [11.0])[0] == 0.0
    assert profile.max_slope([-1.0], [0.0])[0] == 0.0
    assert profile.max_slope([9.9], [10.0])[0] == pytest.approx(side)
    # the flat base is excluded even though it lies inside (-1, 1)
    assert profile.max_slope([-1.0], [1.0])[0] == pytest.approx(side)


@pytest.mark.parametrize("box", [None, (-3.0, -8.0, 4.0, 2.0), (50.0, 50.0, 60.0, 60.0)])
def test_the_mesh_profile_is_the_triangle_profile(blob, box):
    """SlopeProfile.of_mesh (per-mesh tables, vertex heights as intervals) answers exactly
    as the profile built from triangles and normals, and its slopes are mesh.normals' floats."""
    from slicer.mesh import mesh_from_triangles
    from slicer.schedule.probe import facet_slopes

    tri, _ = blob
    mesh = mesh_from_triangles(tri)
    assert np.array_equal(facet_slopes(mesh), np.abs(mesh.normals[:, 2]))
    rng = np.random.default_rng(5)
    lo = rng.uniform(-12, 12, 500)
    hi = lo + rng.choice([1e-4, 0.05, 0.2, 3.0, 30.0], size=500)
    want = SlopeProfile(mesh.triangles, mesh.normals, box).max_slope(lo, hi)
    assert np.array_equal(SlopeProfile.of_mesh(mesh, box).max_slope(lo, hi), want)
    # the far box meets no facet: every answer 0; the others see steep facets
    assert (want.max() == 0) if box == (50.0, 50.0, 60.0, 60.0) else (want.max() > 0.9)
