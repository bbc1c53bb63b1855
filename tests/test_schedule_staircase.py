"""slicer.staircase: the volume between the part and its stack of layer prisms."""
import numpy as np
import pytest
import trimesh

from schedule_checks import placed, reference_areas
from slicer.schedule import build_schedule, uniform_schedule
from slicer.settings import SliceSettings
from slicer.staircase import staircase_error


def cone(radius=10.0, height=20.0):
    return placed(trimesh.creation.cone(radius=radius, height=height, sections=64))


@pytest.mark.parametrize("method", ["exact", "area"])
def test_a_cube_has_no_staircase_error(method):
    mesh = placed(trimesh.creation.box([20, 20, 20]))
    report = staircase_error(mesh, uniform_schedule(20.0, SliceSettings(adaptive=False)), method)
    assert report.total == pytest.approx(0.0, abs=1e-6)
    assert report.part_volume == pytest.approx(8000.0, rel=1e-6)
    assert all(v < 1e-6 for _, _, v in report.worst)


@pytest.mark.parametrize("method", ["exact", "area"])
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


def test_area_method_is_a_lower_bound_blind_to_sideways_walls():
    box = trimesh.creation.box([10, 10, 10])
    shear = np.eye(4)
    shear[0, 2] = 0.5  # x += z / 2: a leaning prism, every section the same area
    box.apply_transform(shear)
    mesh = placed(box)
    layers = uniform_schedule(10.0, SliceSettings(adaptive=False))
    exact = staircase_error(mesh, layers, "exact")
    cheap = staircase_error(mesh, layers, "area")
    assert cheap.total == pytest.approx(0.0, abs=1e-6)
    # each layer: two slivers of width |x - x_c| = |z - z_c| / 2 along a 10 mm edge
    # sym. difference 2 x 10 mm x |z - z_c| / 2; over a layer 10 t² / 4; 50 layers
    assert exact.total == pytest.approx(50 * 10 * 0.2 ** 2 / 4, rel=1e-6)


@pytest.mark.parametrize("strategy", ["paper", "cusp"])
def test_adaptive_layers_reduce_the_sphere_staircase(strategy):
    mesh = placed(trimesh.creation.icosphere(subdivisions=4, radius=10))
    uniform = staircase_error(mesh, build_schedule(mesh, SliceSettings(adaptive=False)), "area")
    adaptive = staircase_error(mesh, build_schedule(mesh, SliceSettings(strategy=strategy)), "area")
    assert adaptive.total < 0.8 * uniform.total
    assert adaptive.relative < uniform.relative


def test_worst_bands_are_sorted_and_hold_part_of_the_total():
    mesh = cone()
    layers = build_schedule(mesh, SliceSettings(adaptive=False))
    report = staircase_error(mesh, layers, "area", band=2.0, worst=3)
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
    with pytest.raises(ValueError, match="unknown staircase method"):
        staircase_error(mesh, uniform_schedule(20.0, SliceSettings(adaptive=False)), "guess")
