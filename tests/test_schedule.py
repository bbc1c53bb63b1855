"""The layer schedule on analytic shapes: uniform, the paper's method, cusp, combined, regions."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from schedule_checks import BareMesh, flat_face_heights, placed, reference_areas, reference_cusp
from slicer.errors import SliceError
from slicer.schedule import build_schedule, plan_schedule, uniform_schedule
from slicer.settings import SliceSettings, ToleranceRegion

REASONS = {"uniform", "first", "area", "cusp", "feature", "region", "top", "min"}
STRATEGIES = ("paper", "cusp", "combined")


def thick(layers) -> np.ndarray:
    return np.array([layer.thickness for layer in layers])


def assert_stack(layers, height: float, lo: float = 0.05, hi: float = 0.2) -> None:
    """Contiguous from 0 to the top, every thickness in range, every reason known."""
    assert layers[0].bottom == 0.0
    assert layers[-1].top == pytest.approx(height, abs=1e-9)
    for below, above in zip(layers, layers[1:]):
        assert above.bottom == below.top
    t = thick(layers)
    assert t.min() >= lo - 1e-6 and t.max() <= hi + 1e-9  # 1 µm slack: float32 STL heights
    assert {layer.reason for layer in layers} <= REASONS


def cube(size=20.0):
    return placed(trimesh.creation.box([size, size, size]))


def sphere(radius=10.0):
    return placed(trimesh.creation.icosphere(subdivisions=4, radius=radius))


def cone(radius=10.0, height=20.0):
    return placed(trimesh.creation.cone(radius=radius, height=height, sections=64))


# --- uniform ---------------------------------------------------------------------------------

@pytest.mark.parametrize("height", [10.0, 10.05, 10.15, 3.33])
def test_uniform_ends_at_the_top_and_stays_within_half_to_one_layer(height):
    layers = uniform_schedule(height, SliceSettings(adaptive=False))
    assert_stack(layers, height, lo=0.1, hi=0.2)
    assert sum(1 for layer in layers if layer.reason == "uniform") >= len(layers) - 2


def test_uniform_first_layer_height():
    layers = uniform_schedule(5.0, SliceSettings(adaptive=False, first_layer_height=0.3))
    assert (layers[0].bottom, layers[0].top, layers[0].reason) == (0.0, 0.3, "first")
    assert all(abs(t - 0.2) < 1e-9 for t in thick(layers[1:-2]))


def test_build_schedule_uniform_when_not_adaptive():
    layers = build_schedule(cube(), SliceSettings(adaptive=False, layer_height=0.25))
    assert len(layers) == 80 and layers[-1].top == pytest.approx(20.0)


def stepped_part():
    """A side profile of steps extruded 10 mm in Y: flats facing up at 2.57, 2.6 (0.03 mm above
    the larger 2.57 one: merged), 4.01 and 5.29, one facing down at 1.13 (an overhang's
    underside); none on a 0.1 or 0.2 mm grid."""
    from shapely.geometry import Polygon
    from support_parts import profile_part

    profile = Polygon([(0, 0), (10, 0), (10, 1.13), (13, 1.13), (13, 2.57), (8, 2.57),
                       (8, 2.6), (6, 2.6), (6, 4.01), (3, 4.01), (3, 5.29), (0, 5.29)])
    return profile_part(profile, 10.0, "steps")


@pytest.mark.parametrize("layer_height, first", [(0.2, None), (0.2, 0.3), (0.1, None),
                                                 (0.3, 0.25)])
def test_uniform_puts_every_flat_face_on_a_boundary(layer_height, first):
    mesh = stepped_part()
    settings = SliceSettings(adaptive=False, layer_height=layer_height, first_layer_height=first)
    plan = plan_schedule(mesh, settings)
    layers = plan.layers
    assert_stack(layers, 5.29, lo=min(settings.th_min, layer_height / 2),
                 hi=max(layer_height, first or 0))
    # the first layer is kept: as set, else one layer_height
    assert layers[0].thickness == pytest.approx(first or layer_height)
    assert layers[0].reason == ("first" if first else "uniform")
    boundaries = np.array([layers[0].bottom] + [layer.top for layer in layers])
    flats = flat_face_heights(mesh.triangles)
    assert np.allclose(flats, [0, 1.13, 2.57, 2.6, 4.01, 5.29], atol=1e-5)
    assert [(round(m.z, 4), round(m.into, 4)) for m in plan.merges] == [(2.6, 2.57)]
    for z in flats:
        gap = np.abs(boundaries - z).min()
        limit = 0.05 if abs(z - 2.6) < 1e-4 else 1e-6  # the merged one: within th_min
        assert gap < limit, f"flat face at z={z} is {gap:.2e} mm off a boundary"
    # the grid restarts at each flat: at most two layers per portion differ from layer_height
    odd = np.abs(thick(layers[1:]) - layer_height) > 1e-6
    assert odd.sum() <= 2 * (len(plan.boundaries) - 1)
    assert {layer.reason for layer in layers} <= {"first", "uniform", "feature", "top"}


def test_uniform_schedule_of_a_part_without_inner_flats_is_unchanged():
    mesh = placed(trimesh.creation.box([20, 20, 20.03]))
    settings = SliceSettings(adaptive=False)
    assert plan_schedule(mesh, settings).layers == uniform_schedule(20.03, settings)


def test_flat_part_is_an_error():
    box = trimesh.creation.box([10, 10, 1e-9])  # slicer.mesh refuses it; the schedule must too
    flat = BareMesh(np.asarray(box.vertices, float), np.asarray(box.faces, int))
    with pytest.raises(SliceError, match="no height"):
        build_schedule(flat, SliceSettings())


# --- cube, sphere, cone ----------------------------------------------------------------------

@pytest.mark.parametrize("strategy", STRATEGIES)
def test_cube_gets_th_max_layers_with_boundaries_on_its_faces(strategy):
    layers = build_schedule(cube(), SliceSettings(strategy=strategy))
    assert len(layers) == 100
    assert np.allclose(thick(layers), 0.2)
    assert layers[0].reason == "first"
    assert {layer.reason for layer in layers[1:]} == {"uniform"}
    assert layers[-1].top == pytest.approx(20.0, abs=1e-9)


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_odd_height_cube_keeps_faces_on_boundaries_and_thickness_in_range(strategy):
    mesh = placed(trimesh.creation.box([20, 20, 20.03]))
    layers = build_schedule(mesh, SliceSettings(strategy=strategy))
    assert_stack(layers, 20.03)
    assert sum(1 for t in thick(layers) if abs(t - 0.2) > 1e-9) <= 2


@pytest.mark.parametrize("strategy", ["paper", "cusp"])
def test_sphere_is_thinner_near_its_poles(strategy):
    layers = build_schedule(sphere(), SliceSettings(strategy=strategy))
    assert_stack(layers, 20.0)
    mid = np.array([layer.slice_z for layer in layers])
    t = thick(layers)
    poles = t[(mid < 2) | (mid > 18)]
    equator = t[(mid > 8) & (mid < 12)]
    assert poles.mean() < 0.6 * equator.mean()
    assert equator.max() == pytest.approx(0.2)
    assert len(layers) > 100  # a uniform 0.2 schedule has 100


def test_cusp_on_a_cone_follows_its_slope():
    settings = SliceSettings(strategy="cusp", max_cusp=0.05)
    mesh = cone()
    layers = build_schedule(mesh, settings)
    assert_stack(layers, 20.0)
    side = np.abs(mesh.normals[:, 2])
    side_nz = side[(side > 0.01) & (side < 0.99)]
    assert np.ptp(side_nz) < 1e-9  # a right cone: one slope
    expected = 0.05 / side_nz[0]  # 10 / sqrt(10^2 + 20^2) -> 0.1118 mm
    t = thick(layers)
    assert t[0] == pytest.approx(0.2)  # the fixed first layer; the criteria start above it
    assert np.mean(np.abs(t[1:-2] - expected) < 1e-9) == 1.0
    assert {layer.reason for layer in layers[1:-2]} == {"cusp"}


def test_paper_on_a_cone_thins_towards_the_apex():
    layers = build_schedule(cone(), SliceSettings(strategy="paper"))
    assert_stack(layers, 20.0)
    mid = np.array([layer.slice_z for layer in layers])
    t = thick(layers)
    assert t[mid < 5].mean() > t[mid > 15].mean()
    assert "area" in {layer.reason for layer in layers}


def test_paper_cusp_check_binds_when_cusp_max_is_lowered():
    default = build_schedule(cone(), SliceSettings(strategy="paper"))
    strict = build_schedule(cone(), SliceSettings(strategy="paper", cusp_max=0.03))
    assert len(strict) > len(default)
    assert "cusp" in {layer.reason for layer in strict}


def test_combined_is_never_thicker_than_either_strategy_allows():
    mesh = sphere()
    combined = build_schedule(mesh, SliceSettings(strategy="combined", max_cusp=0.05))
    paper = build_schedule(mesh, SliceSettings(strategy="paper"))
    assert_stack(combined, 20.0)
    paper_b = np.array([layer.bottom for layer in paper])
    paper_t = np.array([layer.top for layer in paper])
    for layer in combined:
        if layer.reason in ("feature", "first"):
            continue  # set by the distance to the part's end or the bed, checked by assert_stack
        over = (paper_t > layer.bottom + 1e-7) & (paper_b < layer.top - 1e-7)
        assert layer.thickness <= thick(paper)[over].min() * (1 + 1e-9)
        cusp = reference_cusp(mesh.triangles, layer.bottom, layer.top)
        assert cusp <= 0.05 * (1 + 1e-9) or layer.thickness <= 0.05 + 1e-9
    reasons = {layer.reason for layer in combined}
    assert "cusp" in reasons and ("area" in reasons or "min" in reasons)
    cusp_only = build_schedule(mesh, SliceSettings(strategy="cusp"))
    assert len(combined) >= max(len(paper), len(cusp_only))


# --- feature heights -------------------------------------------------------------------------

def stepped():
    """A 20 x 20 base, a 10 x 10 step on it and a through hole's ceiling: odd heights."""
    base = trimesh.creation.box([20, 20, 5.03])
    step = trimesh.creation.box([10, 10, 7.37])
    step.apply_translation([0, 0, 5.03 / 2 + 7.37 / 2])
    return placed(trimesh.util.concatenate([base, step]))


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_horizontal_faces_fall_on_layer_boundaries(strategy):
    mesh = stepped()
    layers = build_schedule(mesh, SliceSettings(strategy=strategy))
    assert_stack(layers, 12.4)
    boundaries = np.array([0.0] + [layer.top for layer in layers])
    for z in flat_face_heights(mesh.triangles):
        assert np.abs(boundaries - z).min() < 1e-6, z


def test_features_closer_than_th_min_are_merged_and_reported():
    base = trimesh.creation.box([20, 20, 5.0])
    shim = trimesh.creation.box([4, 4, 5.02])
    shim.apply_translation([30, 0, 0.01])  # a separate sliver 0.02 mm taller than the base
    tower = trimesh.creation.box([4, 4, 10.0])
    tower.apply_translation([0, 30, 2.5])  # keeps the part's top away at 10 mm
    mesh = placed(trimesh.util.concatenate([base, shim, tower]))
    plan = plan_schedule(mesh, SliceSettings(strategy="paper"))
    bounds = np.array([0.0] + [layer.top for layer in plan.layers])
    assert [(round(m.z, 6), round(m.into, 6)) for m in plan.merges] == [(5.02, 5.0)]
    assert np.abs(bounds - 5.0).min() < 1e-9  # the larger face keeps its boundary
    assert np.abs(bounds - 5.02).min() == pytest.approx(0.02, abs=1e-9)
    assert_stack(plan.layers, 10.0)


# --- first layer ----------------------------------------------------------------------------

@pytest.mark.parametrize("strategy", STRATEGIES)
def test_first_layer_height_is_exact_up_to_three_quarters_of_the_nozzle(strategy):
    exact = build_schedule(cube(), SliceSettings(strategy=strategy, first_layer_height=0.12))
    assert (exact[0].top, exact[0].reason) == (pytest.approx(0.12), "first")
    assert_stack(exact, 20.0)
    # above th_max (0.2) is allowed for the first layer: 75 % of the 0.4 mm nozzle
    thick_first = build_schedule(cube(), SliceSettings(strategy=strategy,
                                                       first_layer_height=0.3))
    assert (thick_first[0].top, thick_first[0].reason) == (pytest.approx(0.3), "first")
    assert thick(thick_first[1:]).max() <= 0.2 + 1e-9  # the criteria's range above it


def test_first_layer_above_three_quarters_of_the_nozzle_is_refused():
    with pytest.raises(ValueError, match=r"first_layer_height 0.31 mm is above 75% of the "
                                         r"0.4 mm nozzle \(0.3 mm\)"):
        SliceSettings(first_layer_height=0.31)
    assert SliceSettings(first_layer_height=0.45, nozzle_diameter=0.6).first_layer == 0.45


def test_adaptive_schedules_start_with_a_fixed_first_layer():
    # a sphere's criteria would start at th_min; the bed wants a real first layer
    for strategy in STRATEGIES:
        layers = build_schedule(sphere(), SliceSettings(strategy=strategy))
        assert layers[0].reason == "first" and layers[0].thickness == pytest.approx(0.2)
        assert thick(layers[1:]).min() < 0.2  # the criteria decide above it
    none_set = build_schedule(cube(), SliceSettings(adaptive=False))
    assert {layer.reason for layer in none_set} == {"uniform"}  # uniform: one of its layers


# --- tolerance regions -----------------------------------------------------------------------

def test_region_narrows_thickness_only_inside_its_range():
    region = ToleranceRegion(z_min=5, z_max=10, th_max=0.1)
    plain = build_schedule(cube(), SliceSettings(strategy="paper"))
    layers = build_schedule(cube(), SliceSettings(strategy="paper", regions=(region,)))
    assert_stack(layers, 20.0)
    inside = [layer for layer in layers if 5 <= layer.slice_z <= 10]
    outside = [layer for layer in layers if not 5 <= layer.slice_z <= 10]
    assert thick(inside).max() <= 0.1 + 1e-9 and {layer.reason for layer in inside} == {"region"}
    assert np.allclose(thick(outside), 0.2)
    assert len(layers) == len(plain) + 25


@pytest.mark.parametrize("strategy", ["paper", "cusp"])
def test_region_delta_leaves_the_schedule_outside_unchanged(strategy):
    mesh = sphere()
    key = "delta" if strategy == "paper" else "max_cusp"
    region = ToleranceRegion(z_min=5, z_max=10, **{key: 0.005 if strategy == "paper" else 0.01})
    plain = build_schedule(mesh, SliceSettings(strategy=strategy))
    tight = build_schedule(mesh, SliceSettings(strategy=strategy, regions=(region,)))
    assert_stack(tight, 20.0)
    # below the region the walk or the tiling from z = 0 is the same (the cusp walk may re-fit
    # its last layers to end on the region's bottom)
    margin = 0.0 if strategy == "paper" else 0.5
    def below(ls):
        return [(round(l.bottom, 9), round(l.top, 9)) for l in ls if l.top <= 5 - margin + 1e-9]

    assert below(tight) == below(plain) and len(below(plain)) > 10
    inside_plain = [l for l in plain if 5 < l.slice_z < 10]
    inside_tight = [l for l in tight if 5 < l.slice_z < 10]
    assert len(inside_tight) > len(inside_plain)
    assert "region" in {l.reason for l in inside_tight}
    assert all(l.reason != "region" for l in tight if not 5 <= l.slice_z <= 10)


def test_region_box_restricts_the_area_check_to_the_box():
    block = trimesh.creation.box([40, 40, 20])
    ball = trimesh.creation.icosphere(subdivisions=4, radius=10)
    ball.apply_translation([40, 0, 0])
    mesh = placed(trimesh.util.concatenate([block, ball]))
    plain = build_schedule(mesh, SliceSettings(strategy="paper"))
    region = ToleranceRegion(z_min=0, z_max=20, xy_box=(25, -15, 55, 15))
    boxed = build_schedule(mesh, SliceSettings(strategy="paper", regions=(region,)))
    assert_stack(boxed, 20.0)
    # the big block dilutes the ball's area change; inside the box the ball alone is judged
    assert len(boxed) > len(plain) + 20
    assert "region" in {layer.reason for layer in boxed}
    # sanity of the premise: the whole-section deviation is small where the box one is large
    z = np.array([2.0, 2.2])
    whole = reference_areas(mesh.triangles, z)
    assert abs(whole[0] - whole[1]) / whole[1] < 0.045


def test_region_leaving_no_thickness_is_an_error():
    region = ToleranceRegion(z_min=5, z_max=10, th_min=0.3)
    with pytest.raises(SliceError, match="no thickness"):
        build_schedule(cube(), SliceSettings(strategy="paper", regions=(region,)))


def test_unknown_strategy_is_rejected_by_the_settings():
    with pytest.raises(ValueError):
        SliceSettings(strategy="fancy")


def test_region_box_restricts_the_cusp_check_to_facets_in_the_box():
    block = trimesh.creation.cone(radius=10, height=20, sections=64)  # shallow slope everywhere
    tower = trimesh.creation.box([10, 10, 20])
    tower.apply_translation([40, 0, 10])
    mesh = placed(trimesh.util.concatenate([block, tower]))
    settings = SliceSettings(strategy="cusp", max_cusp=0.1)
    plain = build_schedule(mesh, settings)
    # a tight cusp over the tower only: its walls are vertical, so nothing changes
    tower_box = (30.0, -10.0, 50.0, 10.0)
    over_tower = ToleranceRegion(z_min=0, z_max=20, xy_box=tower_box, max_cusp=0.02)
    same = build_schedule(mesh, settings.model_copy(update={"regions": (over_tower,)}))
    assert [(l.bottom, l.top) for l in same] == [(l.bottom, l.top) for l in plain]
    # the same limit over the cone thins the layers
    over_cone = ToleranceRegion(z_min=0, z_max=20, xy_box=(-12, -12, 12, 12), max_cusp=0.03)
    thin = build_schedule(mesh, settings.model_copy(update={"regions": (over_cone,)}))
    assert len(thin) > 1.5 * len(plain)
    assert "region" in {layer.reason for layer in thin}


@pytest.mark.parametrize("shape", ["stepped", "sphere"])
def test_paper_halves_on_a_th_min_grid_with_one_leftover_layer_per_portion(shape):
    mesh = stepped() if shape == "stepped" else placed(
        trimesh.creation.icosphere(subdivisions=4, radius=10.013))
    plan = plan_schedule(mesh, SliceSettings(strategy="paper"))
    t = thick(plan.layers)
    units = t / 0.05
    off_grid = np.abs(units - np.round(units)) > 1e-6
    portions = len(plan.boundaries) - 1
    assert 1 <= off_grid.sum() <= portions  # each portion's length is off the grid here
    assert {layer.reason for layer, off in zip(plan.layers, off_grid) if off} <= {"feature", "min"}
    assert set(np.round(t[~off_grid], 9)) <= {0.05, 0.1, 0.15, 0.2}
