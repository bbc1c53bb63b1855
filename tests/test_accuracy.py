"""The predicted accuracy report: staircase volume, cusp heights and feature-height errors."""
from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from slicer.report.accuracy import compare, default_bin_edges, predict_accuracy
from slicer.layers import Layer
from slicer.mesh import mesh_from_triangles, mesh_from_trimesh
from slicer.report.staircase import area_below


def uniform(z0: float, z1: float, t: float) -> list[Layer]:
    edges = np.linspace(z0, z1, int(round((z1 - z0) / t)) + 1)
    return [Layer(float(b), float(u)) for b, u in zip(edges[:-1], edges[1:])]


def through(*boundaries: float) -> list[Layer]:
    return [Layer(b, t) for b, t in zip(boundaries[:-1], boundaries[1:])]


@pytest.fixture(scope="module")
def sphere():
    s = trimesh.creation.icosphere(subdivisions=4, radius=10.0)
    s.apply_translation([0, 0, 10.0])
    return mesh_from_trimesh(s, "sphere")


def box(x, y, z0, z1):
    b = trimesh.creation.box([x, y, z1 - z0])
    b.apply_translation([0, 0, 0.5 * (z0 + z1)])
    return b


@pytest.fixture(scope="module")
def stepped():
    """An L-shaped prism 10 mm deep: 10 mm wide up to z = 5.1, 5 mm wide up to 10 (a 5 x 10
    step face at z = 5.1)."""
    profile = [(0, 0), (10, 0), (10, 5.1), (5, 5.1), (5, 10), (0, 10)]  # (x, z)
    caps = [(0, 1, 2), (0, 2, 3), (0, 3, 5), (3, 4, 5)]
    vertices = [(x, y, z) for y in (0.0, 10.0) for x, z in profile]
    faces = [c for c in caps] + [tuple(6 + i for i in c[::-1]) for c in caps]
    for i in range(6):
        j = (i + 1) % 6
        faces += [(i, j, 6 + j), (i, 6 + j, 6 + i)]
    mesh = mesh_from_triangles(np.array(vertices)[np.array(faces)], "stepped")  # fixes winding
    assert mesh.volume == pytest.approx(10 * 5.1 * 10 + 5 * 4.9 * 10)
    return mesh


def test_sphere_deviation_grows_with_layer_thickness(sphere):
    reports = compare(sphere, {f"{t} mm": uniform(0, 20, t) for t in (0.05, 0.1, 0.2)})
    volumes = [r.volume_mm3 for r in reports]
    cusps = [r.cusp_max for r in reports]
    assert volumes[0] < volumes[1] < volumes[2]
    assert cusps[0] < cusps[1] < cusps[2]
    # per Z bin too: the thick schedule is worse everywhere it has surface
    assert np.all(reports[2].bin_volume_per_mm >= reports[0].bin_volume_per_mm - 1e-12)


def test_sphere_staircase_volume_matches_the_surface_integral(sphere):
    # mean gap t|n_z|/4 over the surface: integral of |n_z| dA is twice the projected disc
    t = 0.2
    r = predict_accuracy(sphere, uniform(0, 20, t))
    expected = t / 4 * 2 * math.pi * 10.0 ** 2
    assert r.volume_mm3 == pytest.approx(expected, rel=0.01)
    assert r.cusp_max == pytest.approx(t / 2, rel=0.01)  # at the poles n_z -> 1
    assert r.volume_per_mm == pytest.approx(r.volume_mm3 / 20.0)


def test_thin_layers_where_the_sphere_is_flat_beat_uniform_there(sphere):
    # 0.05 mm only in the top 3 mm where the surface is nearly horizontal
    mixed = uniform(0, 17, 0.2) + uniform(17, 20, 0.05)
    base, better = compare(sphere, {"uniform": uniform(0, 20, 0.2), "mixed": mixed})
    top = base.bin_edges[:-1] >= 17
    assert np.all(better.bin_volume_per_mm[top] < base.bin_volume_per_mm[top])
    assert better.volume_mm3 < base.volume_mm3
    # the worst range of the uniform schedule is at a pole, where the slope is flattest
    assert base.worst[0].z0 < 2.0 or base.worst[0].z1 > 18.0


def test_cube_with_boundaries_on_its_faces_has_zero_feature_error():
    cube = mesh_from_trimesh(box(10, 10, 0, 10), "cube")
    r = predict_accuracy(cube, uniform(0, 10, 0.2))
    assert [f.z for f in r.features] == pytest.approx([0.0, 10.0])
    assert r.feature_error_max == 0.0
    assert r.volume_mm3 == pytest.approx(0.0, abs=1e-9)  # vertical walls: no staircase either


def test_step_between_boundaries_is_off_by_the_distance_to_the_nearest_one(stepped):
    r = predict_accuracy(stepped, uniform(0, 10, 0.2))
    step = [f for f in r.features if abs(f.z - 5.1) < 1e-6]
    assert len(step) == 1
    assert abs(step[0].error) == pytest.approx(0.1, abs=1e-6)
    assert step[0].printed_z in (pytest.approx(5.0), pytest.approx(5.2))
    # the step's area (5 x 10) times the error is the volume: every other face is vertical
    assert r.volume_mm3 == pytest.approx(50.0 * 0.1, rel=1e-6)


def test_boundary_on_the_step_removes_its_error(stepped):
    layers = uniform(0, 5.1, 0.17) + uniform(5.1, 10.0, 0.245)
    r = predict_accuracy(stepped, layers)
    assert r.feature_error_max == pytest.approx(0.0, abs=1e-9)


def test_area_below_splits_a_triangle_exactly():
    zs = np.array([[0.0, 1.0, 3.0]])
    # the area below the middle vertex is (z1 - z0) / (z2 - z0) of the whole
    assert area_below(zs, np.array([1.0]))[0] == pytest.approx(1 / 3)
    assert area_below(zs, np.array([-1.0]))[0] == 0.0
    assert area_below(zs, np.array([3.0]))[0] == 1.0
    z = np.linspace(0, 3, 301)
    frac = area_below(np.repeat(zs, len(z), axis=0), z)
    assert np.all(np.diff(frac) >= 0)


def test_bins_are_round_and_cover_the_part():
    edges = default_bin_edges(0.0, 23.7)
    assert edges[0] == 0.0 and edges[-1] >= 23.7
    assert np.diff(edges)[0] in (0.5, 1.0)


def test_summary_is_plain_values(sphere):
    s = predict_accuracy(sphere, uniform(0, 20, 0.2), "uniform").summary()
    assert s["label"] == "uniform" and s["layers"] == 100
    assert all(isinstance(v, float) for v in (s["volume_mm3"], s["cusp_max_mm"]))
