"""slicer.report.staircase: the volume between the part and its stack of layer prisms."""
import numpy as np
import pytest
import trimesh

from conftest import ROOT
from schedule_checks import placed, reference_areas
from slicer.mesh import load_stl
from slicer.schedule import build_schedule, uniform_schedule
from slicer.settings import SliceSettings
from slicer.report.staircase import staircase_error


def cone(radius=10.0, height=20.0):
    return placed(trimesh.creation.cone(radius=radius, height=height, sections=64))


@pytest.mark.parametrize("method", ["facets", "exact"])
def test_a_cube_has_no_staircase_error(method):
    mesh = placed(trimesh.creation.box([20, 20, 20]))
    report = staircase_error(mesh, uniform_schedule(20.0, SliceSettings(adaptive=False)), method)
    assert report.total == pytest.approx(0.0, abs=1e-6)
    assert report.part_volume == pytest.approx(8000.0, rel=1e-6)
    assert all(v < 1e-6 for _, _, v in report.worst)


@pytest.mark.parametrize("method", ["facets", "exact"])
def test_cone_error_matches_the_first_order_integral(method):
    # nested sections: the symmetric difference is |A(z) - A(slice_z)|, and for thin layers
    # the integral over a layer is |A'(slice_z)| t² / 4
    mesh = cone()
    layers = uniform_schedule(20.0, SliceSettings(adaptive=False, layer_height=0.2))
    report = staircase_error(mesh, layers, method, samples=8)
    zc = np.array([layer.slice_z for layer in layers])
    t = np.array([layer.thickness for layer in layers])
    slope = np.abs(np.gradient(reference_areas(mesh.triangles, zc), zc))  # |dA/dz|
    assert report.total == pytest.approx(float(np.sum(slope * t ** 2 / 4)), rel=0.02)
    assert report.per_mm == pytest.approx(report.total / 20.0)


@pytest.mark.parametrize("method", ["facets", "exact"])
def test_a_leaning_prism_whose_sections_keep_their_area_still_has_an_error(method):
    box = trimesh.creation.box([10, 10, 10])
    shear = np.eye(4)
    shear[0, 2] = 0.5  # x += z / 2: a leaning prism, every section the same area
    box.apply_transform(shear)
    mesh = placed(box)
    layers = uniform_schedule(10.0, SliceSettings(adaptive=False))
    report = staircase_error(mesh, layers, method)
    # each layer: two slivers of width |x - x_c| = |z - z_c| / 2 along a 10 mm edge
    # sym. difference 2 x 10 mm x |z - z_c| / 2; over a layer 10 t² / 4; 50 layers
    assert report.total == pytest.approx(50 * 10 * 0.2 ** 2 / 4, rel=1e-6)


def sphere():
    return placed(trimesh.creation.icosphere(subdivisions=4, radius=10))


def bracket():
    return placed(load_stl(ROOT / "examples" / "bracket.stl").to_trimesh())


# "facets" is first order in the layer thickness: exact on planar slopes, within 0.3 % on the
# finely tessellated sphere (measured); the bracket's rounded top and horizontal hole are
# 96-gons whose near-flat facets fall anywhere inside a layer, which the mean gap t|n_z|/4
# only matches on average (measured within 6 %, 4 or 16 exact samples alike)
@pytest.mark.parametrize("make, tolerance", [(sphere, 0.01), (bracket, 0.08)])
@pytest.mark.parametrize("settings", [SliceSettings(adaptive=False),
                                      SliceSettings(adaptive=False, layer_height=0.1),
                                      SliceSettings(strategy="paper"),
                                      SliceSettings(strategy="cusp")],
                         ids=["uniform-0.2", "uniform-0.1", "paper", "cusp"])
def test_facets_agree_with_the_exact_sections(make, tolerance, settings):
    mesh = make()
    layers = build_schedule(mesh, settings)
    facets = staircase_error(mesh, layers)
    exact = staircase_error(mesh, layers, "exact")
    assert facets.method == "facets" and exact.method == "exact"
    assert facets.total == pytest.approx(exact.total, rel=tolerance)
    assert facets.part_volume == pytest.approx(exact.part_volume, rel=0.01)
    # layer by layer too, where the error is not tiny: the same layers carry it
    big = exact.per_layer > 0.2 * exact.per_layer.max()
    assert np.corrcoef(facets.per_layer[big], exact.per_layer[big])[0, 1] > 0.9


def test_facets_report_cusps_and_feature_errors():
    mesh = placed(trimesh.creation.box([20, 20, 20]))
    layers = uniform_schedule(20.0, SliceSettings(adaptive=False))
    report = staircase_error(mesh, layers)
    assert [f.z for f in report.features] == pytest.approx([0.0, 20.0])
    assert all(f.error == 0.0 for f in report.features)
    assert report.layer_cusp.shape == (len(layers),) and not report.layer_cusp.any()
    cone_report = staircase_error(cone(), uniform_schedule(20.0, SliceSettings(adaptive=False)))
    # a 10 x 20 mm cone of 64 flat sides, each at distance rho = 10 cos(pi / 64) from the
    # axis at the base: |n_z| = rho / sqrt(20² + rho²) on every side, cusp = t/2 |n_z|
    rho = 10 * np.cos(np.pi / 64)
    cusp = 0.1 * rho / np.hypot(20, rho)
    assert cone_report.layer_cusp.max() == pytest.approx(cusp, rel=1e-9)
    assert cone_report.cusp_mean == pytest.approx(cusp, rel=1e-9)


@pytest.mark.parametrize("strategy", ["paper", "cusp"])
def test_adaptive_layers_reduce_the_sphere_staircase(strategy):
    mesh = placed(trimesh.creation.icosphere(subdivisions=4, radius=10))
    uniform = staircase_error(mesh, build_schedule(mesh, SliceSettings(adaptive=False)))
    adaptive = staircase_error(mesh, build_schedule(mesh, SliceSettings(strategy=strategy)))
    assert adaptive.total < 0.8 * uniform.total
    assert adaptive.relative < uniform.relative


def test_worst_bands_are_sorted_and_hold_part_of_the_total():
    mesh = cone()
    layers = build_schedule(mesh, SliceSettings(adaptive=False))
    report = staircase_error(mesh, layers, band=2.0, worst=3)
    volumes = [v for _, _, v in report.worst]
    assert len(volumes) == 3 and volumes == sorted(volumes, reverse=True)
    assert sum(volumes) <= report.total + 1e-9
    lo, hi, _ = report.worst[0]
    assert hi - lo == pytest.approx(2.0) and lo == pytest.approx(0.0)  # the cone's wide base
    assert report.per_layer.shape == (len(layers),)


def test_bad_arguments():
    mesh = cone()
    with pytest.raises(ValueError, match="at least one layer"):
        staircase_error(mesh, [])
    layers = uniform_schedule(20.0, SliceSettings(adaptive=False))
    with pytest.raises(ValueError, match="unknown staircase method"):
        staircase_error(mesh, layers, "area")  # the area-difference lower bound is gone
    with pytest.raises(ValueError, match="samples"):
        staircase_error(mesh, layers, "exact", samples=0)
