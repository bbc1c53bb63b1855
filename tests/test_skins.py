"""Solid skins: thickness in mm over mixed layers, exposed steps, cavities, containment."""
from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import given, settings as hsettings, strategies as st

from slicer.errors import SliceError
from slicer.layers import Layer
from slicer.regions import plan_regions
from slicer.settings import SliceSettings
from slicer.skins import skin_bands, solid_regions

W = 0.4


def stack(thicknesses) -> list[Layer]:
    tops = np.cumsum(thicknesses)
    bottoms = np.r_[0.0, tops[:-1]]
    return [Layer(round(float(b), 9), round(float(t), 9)) for b, t in zip(bottoms, tops)]


def box_sections(layers, side=20.0):
    return [shapely.box(0, 0, side, side)] * len(layers)


def skin_layers(paths) -> list[int]:
    return [p.index for p in paths if len(p.skin)]


def test_box_gets_solid_bottom_and_top_layers_for_the_thickness_in_mm():
    layers = stack([0.2] * 50)  # 10 mm box
    paths = plan_regions(box_sections(layers), layers, SliceSettings())
    # 1 mm of 0.2 mm layers: five at the bottom, five at the top
    assert skin_layers(paths) == [0, 1, 2, 3, 4, 45, 46, 47, 48, 49]
    for p in paths:
        assert (len(p.infill) == 0) == (p.index in skin_layers(paths))


@pytest.mark.parametrize("bottom, top", [(1.0, 1.0), (0.6, 1.4), (0.0, 0.8), (0.5, 0.0)])
def test_mixed_thickness_schedule_keeps_the_skin_thickness_in_mm(bottom, top):
    # thin layers at the bottom and the top, thick in between, one odd layer in the middle
    thick = [0.05] * 40 + [0.2] * 20 + [0.15] + [0.2] * 20 + [0.1] * 20
    layers = stack(thick)
    paths = plan_regions(box_sections(layers), layers,
                         SliceSettings(bottom_thickness=bottom, top_thickness=top))
    skins = skin_layers(paths)
    bottom_skin = [i for i in skins if layers[i].top <= 5.0]
    top_skin = [i for i in skins if layers[i].bottom >= 5.0]
    assert sorted(bottom_skin + top_skin) == skins  # nothing solid in the middle
    part_top = layers[-1].top
    if bottom:
        skin_top = layers[bottom_skin[-1]].top
        # solid from the bed up to the first boundary at or above the asked thickness
        assert bottom - 1e-9 <= skin_top < bottom + layers[bottom_skin[-1]].thickness
        assert bottom_skin == list(range(len(bottom_skin)))
    else:
        assert bottom_skin == []
    if top:
        skin_bottom = layers[top_skin[0]].bottom
        assert top - 1e-9 <= part_top - skin_bottom < top + layers[top_skin[0]].thickness
        assert top_skin == list(range(top_skin[0], len(layers)))
    else:
        assert top_skin == []


@hsettings(max_examples=25, deadline=None)
@given(thicknesses=st.lists(st.sampled_from([0.05, 0.075, 0.1, 0.15, 0.2]), min_size=30,
                            max_size=80),
       bottom=st.one_of(st.just(0.0), st.floats(1e-3, 1.5)),
       top=st.one_of(st.just(0.0), st.floats(1e-3, 1.5)))
def test_any_schedule_gets_skins_as_thick_as_asked(thicknesses, bottom, top):
    # a skin thinner than the boundaries' float tolerance (1e-6 mm) is no skin; none is asked for
    layers = stack(thicknesses)
    height = layers[-1].top
    paths = plan_regions(box_sections(layers, side=6.0), layers,
                         SliceSettings(bottom_thickness=bottom, top_thickness=top))
    for p in paths:
        layer = p.layer
        # solid exactly when the bed lies less than `bottom` below the layer's bottom or the
        # air less than `top` above its top (up to float noise in the boundaries)
        if abs(layer.bottom - bottom) < 1e-6 or abs(height - layer.top - top) < 1e-6:
            continue
        solid = (bottom > 0 and layer.bottom < bottom) or (top > 0 and height - layer.top < top)
        assert (len(p.skin) > 0) == solid, (p.index, layer)
        assert (len(p.infill) > 0) != solid, (p.index, layer)


def test_thin_layers_need_more_skin_layers_for_the_same_thickness():
    coarse, fine = stack([0.2] * 30), stack([0.05] * 120)
    settings = SliceSettings()
    n_coarse = len(skin_layers(plan_regions(box_sections(coarse), coarse, settings)))
    n_fine = len(skin_layers(plan_regions(box_sections(fine), fine, settings)))
    assert (n_coarse, n_fine) == (10, 40)


def test_step_gets_top_skin_on_the_exposed_top_of_the_lower_box():
    layers = stack([0.2] * 50)  # lower box 0..5 mm, upper box 5..10 mm
    lower, upper = shapely.box(0, 0, 30, 30), shapely.box(10, 10, 20, 20)
    sections = [lower if layer.top <= 5.0 + 1e-9 else upper for layer in layers]
    settings = SliceSettings()
    paths = plan_regions(sections, layers, settings)
    inner_upper = upper.buffer(-3 * W, join_style="mitre")
    exposed = [p for p in paths if 4.0 < p.layer.top <= 5.0 + 1e-9]
    assert len(exposed) == 5
    for p in exposed:
        lines = shapely.linestrings(p.skin)
        assert len(p.skin) and len(p.infill)
        # skin on the ring the upper box leaves open, sparse infill under the upper box
        assert not shapely.intersects(lines, inner_upper.buffer(-0.2)).any()
        assert shapely.intersects(shapely.linestrings(p.infill), inner_upper).all()
        ring_area = lower.buffer(-3 * W).area - inner_upper.area
        assert np.linalg.norm(p.skin[:, 1] - p.skin[:, 0], axis=1).sum() * W == \
            pytest.approx(ring_area, rel=0.05)
    # the layers of the lower box below that band, and the upper box's first layers, which sit
    # on the lower box's material, stay sparse
    for p in paths:
        if 1.0 + 1e-9 < p.layer.top <= 4.0 + 1e-9 or 5.0 + 1e-9 < p.layer.top <= 9.0 + 1e-9:
            assert len(p.skin) == 0 and len(p.infill), p.index


def test_ceiling_of_a_cavity_gets_bottom_skin():
    layers = stack([0.2] * 50)
    cavity = shapely.box(8, 8, 22, 22)
    solid, hollow = shapely.box(0, 0, 30, 30), shapely.box(0, 0, 30, 30).difference(cavity)
    sections = [hollow if 2.0 < layer.bottom + 1e-9 and layer.top < 6.0 + 1e-9 else solid
                for layer in layers]
    paths = plan_regions(sections, layers, SliceSettings())
    above = [p for p in paths if 6.0 - 1e-9 < p.layer.bottom < 7.0 - 1e-9]
    assert len(above) == 5
    for p in above:
        assert shapely.intersects(shapely.linestrings(p.skin), cavity.buffer(-1.0)).any()


def test_no_skin_when_both_thicknesses_are_zero():
    layers = stack([0.2] * 20)
    paths = plan_regions(box_sections(layers), layers,
                         SliceSettings(top_thickness=0, bottom_thickness=0))
    assert skin_layers(paths) == [] and all(len(p.infill) for p in paths)


def test_skin_bands_measure_millimetres():
    layers = stack([0.1] * 5 + [0.3] * 5)  # bottoms 0, .1, ... .4, .5, .8, 1.1, 1.4, 1.7
    below_lo, above_hi, solid = skin_bands(layers, bottom_thickness=0.5, top_thickness=0.6)
    # layer 6 (bottom 0.8): the 0.5 mm below reach down to 0.3, into layers 3, 4 and 5
    assert below_lo[6] == 3
    # layer 2 (top 0.3): the 0.6 mm above reach up to 0.9, into layers 3 .. 6
    assert above_hi[2] == 6
    # layers with bottom under 0.5 mm see the bed, layers with top above 2.0 - 0.6 see the air
    assert list(np.flatnonzero(solid)) == [0, 1, 2, 3, 4, 8, 9]


def test_solid_regions_checks_its_inputs():
    with pytest.raises(ValueError):
        solid_regions([shapely.box(0, 0, 1, 1)], stack([0.2, 0.2]), 1.0, 1.0)
    with pytest.raises(SliceError, match="sections"):
        plan_regions([shapely.box(0, 0, 1, 1)], stack([0.2, 0.2]), SliceSettings())


def test_all_geometry_stays_inside_the_section():
    # a part with two islands, a round hole and a slope, on a mixed schedule
    layers = stack([0.1] * 20 + [0.2] * 20)
    sections = []
    for layer in layers:
        r = 12.0 - layer.slice_z  # a cone-like island shrinking upwards
        island = shapely.Point(20, 20).buffer(r, quad_segs=32).difference(
            shapely.Point(20, 20).buffer(3, quad_segs=32))
        sections.append(shapely.MultiPolygon([island, shapely.box(40, 0, 43, 30)]))
    paths = plan_regions(sections, layers, SliceSettings())
    for p, section in zip(paths, sections):
        grown = section.buffer(1e-6)
        for loop in p.walls:
            assert grown.covers(shapely.LinearRing(loop.points))
        for seg in (p.infill, p.skin):
            if len(seg):
                assert shapely.covers(grown, shapely.linestrings(seg)).all()
    # the slope exposes a band of every layer's inner region to the air above: skin there
    assert all(len(p.skin) for p in paths)


def test_overlay_that_geos_refuses_is_redone_on_a_grid():
    from slicer import skins

    calls = []

    def fussy_intersection(a, b, grid_size=None):
        calls.append(grid_size)
        if isinstance(a, np.ndarray) or (grid_size is None and a.area > 50):
            raise shapely.errors.GEOSException("TopologyException: side location conflict")
        return shapely.intersection(a, b, grid_size=grid_size)

    a = np.array([shapely.box(0, 0, 10, 10), shapely.box(0, 0, 5, 5)], dtype=object)
    b = np.array([shapely.box(5, 5, 15, 15), shapely.box(1, 1, 6, 6)], dtype=object)
    out = skins._overlay(fussy_intersection, a, b)
    assert [g.area for g in out] == pytest.approx([25.0, 16.0])
    assert skins.OVERLAY_GRID in calls  # the big pair went to the grid, the small one did not
    assert calls.count(skins.OVERLAY_GRID) == 1


def test_a_region_within_float_noise_of_covering_another_covers_it_in_the_bands():
    from slicer.skins import NEAR_COVER_MM, intersect_regions

    a = np.array([shapely.box(0, 0, 10, 10)], dtype=object)
    noisy = np.array([shapely.box(0, 0, 5, 10 + 1e-9)], dtype=object)  # pokes out by 1e-9
    far = np.array([shapely.box(0, 0, 5, 10 + 10 * NEAR_COVER_MM)], dtype=object)
    assert intersect_regions(a, noisy, near=NEAR_COVER_MM)[0] is noisy[0]  # no overlay
    exact = intersect_regions(a, noisy)[0]
    assert exact is not noisy[0] and exact.bounds[3] == 10  # the overlay clips the noise
    clipped = intersect_regions(a, far, near=NEAR_COVER_MM)[0]
    assert clipped is not far[0] and clipped.bounds[3] == 10  # beyond `near`: overlaid
