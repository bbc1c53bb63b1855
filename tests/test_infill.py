"""Raster infill: spacing, angles, the global grid, clipping, zig-zag order, density limits."""
from __future__ import annotations

import numpy as np
import pytest
import shapely

from slicer.infill import infill_spacing, layer_angle, raster
from slicer.layers import Layer
from slicer.regions import plan_regions
from slicer.settings import SliceSettings

W = 0.4


def lengths(seg: np.ndarray) -> np.ndarray:
    return np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)


def directions_deg(seg: np.ndarray) -> np.ndarray:
    d = seg[:, 1] - seg[:, 0]
    return np.degrees(np.arctan2(d[:, 1], d[:, 0])) % 180.0


def tall_box(side=20.0, layers=30, thickness=0.2):
    schedule = [Layer(i * thickness, (i + 1) * thickness) for i in range(layers)]
    return [shapely.box(0, 0, side, side)] * layers, schedule


def test_lines_are_spacing_apart_across_the_region():
    (seg,) = raster([shapely.box(0, 0, 20, 10)], [0.0], 4.0)
    assert np.allclose(seg[:, 0, 1], seg[:, 1, 1])  # horizontal
    # the grid's lines are at (k + 1/2) * spacing: 2 and 6 cross the box, 10 touches its edge
    assert np.allclose(np.unique(seg[:, 0, 1]), [2.0, 6.0])
    assert np.allclose(lengths(seg), 20.0)


def test_preset_spacing_is_line_width_over_density():
    assert infill_spacing(SliceSettings(infill_density=0.1)) == pytest.approx(W / 0.1)
    assert infill_spacing(SliceSettings(infill_density=1.0)) == pytest.approx(W)
    assert infill_spacing(SliceSettings(infill_density=0.0)) is None


def test_lines_sit_on_a_global_grid_so_layers_stack():
    spacing = 4.0
    a, b = raster([shapely.box(0, 0, 20, 20), shapely.box(1.3, 2.7, 21.3, 22.7)], [0.0, 0.0],
                  spacing)
    for seg in (a, b):
        k = seg[:, 0, 1] / spacing - 0.5
        assert np.allclose(k, np.round(k))
    # where the two regions overlap, their lines are the same lines
    overlap_ys = {round(y, 9) for y in a[:, 0, 1] if 2.7 < y < 20}
    assert overlap_ys == {round(y, 9) for y in b[:, 0, 1] if 2.7 < y < 20}


@pytest.mark.parametrize("angle", [0.0, 30.0, 45.0, 90.0, 135.0])
def test_lines_follow_the_angle_and_stay_inside_the_region(angle):
    region = shapely.Point(0, 0).buffer(10).difference(shapely.box(-3, -3, 3, 3))
    (seg,) = raster([region], [angle], 1.0)
    assert len(seg) > 10
    assert np.allclose(directions_deg(seg), angle % 180.0, atol=1e-6)
    grown = region.buffer(1e-7)
    assert shapely.covers(grown, shapely.linestrings(seg)).all()
    # nothing crosses the hole
    hole = shapely.box(-3, -3, 3, 3).buffer(-1e-7)
    assert not shapely.intersects(shapely.linestrings(seg), hole).any()


def test_zigzag_order_alternates_direction_and_keeps_travel_short():
    (seg,) = raster([shapely.box(0, 0, 20, 20)], [0.0], 2.0)
    d = seg[:, 1, 0] - seg[:, 0, 0]
    assert np.all(np.sign(d[1:]) == -np.sign(d[:-1]))
    hops = np.linalg.norm(seg[1:, 0] - seg[:-1, 1], axis=1)
    assert hops.max() == pytest.approx(2.0)


def test_short_pieces_are_dropped():
    # a diamond: the lines near its tips are shorter than the minimum
    diamond = shapely.Polygon([(0, -5), (5, 0), (0, 5), (-5, 0)])
    (all_seg,) = raster([diamond], [0.0], 0.4)
    (seg,) = raster([diamond], [0.0], 0.4, min_length=1.0)
    assert lengths(all_seg).min() < 1.0
    assert lengths(seg).min() >= 1.0 and len(seg) < len(all_seg)


def test_empty_regions_give_no_lines_and_others_are_unaffected():
    box = shapely.box(0, 0, 10, 10)
    out = raster([box, shapely.MultiPolygon(), box], [0.0, 0.0, 0.0], 2.0)
    assert out[1].shape == (0, 2, 2)
    assert np.array_equal(out[0], out[2]) and len(out[0]) == 5


def test_infill_angle_alternates_layer_by_layer():
    sections, layers = tall_box()
    settings = SliceSettings(infill_angles=(0.0, 90.0))
    paths = plan_regions(sections, layers, settings)
    sparse = [p for p in paths if len(p.infill)]
    assert len(sparse) >= 10
    for p in sparse:
        expected = 0.0 if p.index % 2 == 0 else 90.0
        assert p.infill_angle == expected == layer_angle(p.index, settings)
        assert np.allclose(directions_deg(p.infill), expected, atol=1e-6)


def test_three_angles_cycle():
    settings = SliceSettings(infill_angles=(0.0, 60.0, 120.0))
    assert [layer_angle(i, settings) for i in range(5)] == [0.0, 60.0, 120.0, 0.0, 60.0]


def test_sparse_infill_length_matches_density():
    sections, layers = tall_box(side=40.0)
    settings = SliceSettings(infill_density=0.2)
    paths = plan_regions(sections, layers, settings)
    mid = paths[len(paths) // 2]
    assert len(mid.skin) == 0
    # the filled area divided by the spacing is the line length needed, up to one line's worth
    inner = 40.0 - 2 * 3 * W + 2 * settings.infill_overlap * W
    spacing = W / 0.2
    assert lengths(mid.infill).sum() == pytest.approx(inner * inner / spacing, rel=0.1)


def test_density_zero_gives_no_infill():
    sections, layers = tall_box()
    paths = plan_regions(sections, layers, SliceSettings(infill_density=0.0))
    assert all(len(p.infill) == 0 for p in paths)
    assert any(len(p.skin) for p in paths)  # skins do not depend on the density


def test_density_one_is_solid():
    sections, layers = tall_box()
    settings = SliceSettings(infill_density=1.0)
    paths = plan_regions(sections, layers, settings)
    mid = paths[len(paths) // 2]
    ys = np.unique(np.round(mid.infill[:, 0, 1], 9)) if mid.infill_angle == 0 else \
        np.unique(np.round(mid.infill[:, 0, 0], 9))
    assert np.allclose(np.diff(ys), W)
    inner = 20.0 - 2 * 3 * W + 2 * settings.infill_overlap * W
    # lines a line width apart cover the area: line length x width ~ area
    assert lengths(mid.infill).sum() * W == pytest.approx(inner * inner, rel=0.05)


def test_infill_stays_clear_of_a_hole_and_inside_the_walls():
    part = shapely.box(0, 0, 30, 30).difference(shapely.Point(15, 15).buffer(5, quad_segs=32))
    layers = [Layer(i * 0.2, (i + 1) * 0.2) for i in range(20)]
    settings = SliceSettings()
    paths = plan_regions([part] * 20, layers, settings)
    hole = shapely.Point(15, 15).buffer(5, quad_segs=32)
    # raster lines reach infill_overlap line widths into the last wall, no further
    clearance = (3 - settings.infill_overlap) * W - 0.02
    for p in paths:
        for seg in (p.infill, p.skin):
            if len(seg):
                lines = shapely.linestrings(seg)
                assert shapely.distance(lines, hole).min() >= clearance
                assert shapely.distance(lines, part.exterior).min() >= clearance


def _blobs(seed: int, n: int) -> list:
    """Unions of discs with round holes: curved outlines, several islands, holes."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        discs = shapely.buffer(shapely.points(rng.uniform(0, 20, (6, 2))), rng.uniform(1, 4, 6),
                               quad_segs=5)
        holes = shapely.buffer(shapely.points(rng.uniform(0, 20, (3, 2))), 1.0, quad_segs=5)
        out.append(shapely.union_all(discs).difference(shapely.union_all(holes)))
    return out


@pytest.mark.parametrize("angle", [0.0, 45.0, 90.0, 135.0, 17.0])
def test_crossings_give_the_overlays_pieces(angle):
    """The edge-crossing fill and shapely's clipping of the scan lines agree, and regions
    with a vertex on a scan line (a box on the grid) are left to the overlay."""
    from slicer import infill

    regions = _blobs(7, 12) + [shapely.box(0.0, 0.0, 4.0, 2.0 * 0.4 + 0.2)]  # y = (2 + 1/2) 0.4
    geoms = np.empty(len(regions), dtype=object)
    geoms[:] = regions
    rad = np.radians(np.full(len(regions), angle))
    along = np.stack([np.cos(rad), np.sin(rad)], axis=1)
    normal = np.stack([-np.sin(rad), np.cos(rad)], axis=1)
    filled = np.ones(len(regions), dtype=bool)
    seg, layer, rest = infill._crossing_spans(geoms, filled, along, normal, W)
    if angle == 0.0:
        assert rest[-1]  # its top edge lies on a scan line
    assert not rest[:-1].any()
    ref, ref_layer = infill._clipped_lines(geoms, ~rest, along, normal, W)
    assert len(seg) == len(ref) > 100
    key = np.lexsort((ref[:, 0, 1], ref[:, 0, 0], ref_layer))
    mine = np.lexsort((seg[:, 0, 1], seg[:, 0, 0], layer))
    assert np.array_equal(layer[mine], ref_layer[key])
    # the overlay may end a piece on the other end, and clips long edges (1 ulp apart)
    a, b = np.sort(seg[mine], axis=1), np.sort(ref[key], axis=1)
    assert np.abs(a - b).max() < 1e-12
