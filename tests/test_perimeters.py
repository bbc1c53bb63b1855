"""Wall loops: counts, offsets around outlines and holes, thin regions, simplification."""
from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import given, settings as hsettings, strategies as st

from conftest import shared_model_params
from slicer.moves import WALL_INNER, WALL_OUTER
from slicer.perimeters import plan_walls, wall_count
from slicer.settings import SliceSettings

W = 0.4


def square_with_hole(side=10.0, hole=2.0, x=0.0, y=0.0):
    c = side / 2
    return shapely.box(x, y, x + side, y + side).difference(
        shapely.box(x + c - hole / 2, y + c - hole / 2, x + c + hole / 2, y + c + hole / 2))


def signed_area(points: np.ndarray) -> float:
    x, y = points[:, 0], points[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


@pytest.mark.parametrize("thickness, width, walls", [
    (1.0, 0.4, 3),  # 2.5 lines: the half rounds up
    (0.8, 0.4, 2),
    (1.2, 0.4, 3),
    (0.4, 0.4, 1),
    (0.1, 0.4, 1),  # never fewer than one wall while a shell is asked for
    (0.0, 0.4, 0),
    (1.0, 0.5, 2),
])
def test_wall_count(thickness, width, walls):
    assert wall_count(SliceSettings(wall_thickness=thickness, line_width=width)) == walls


def test_square_with_hole_gets_loops_around_outline_and_hole_at_the_right_offsets():
    side, hole = 10.0, 2.0
    (result,) = plan_walls([shapely.MultiPolygon([square_with_hole(side, hole)])],
                           SliceSettings())
    assert len(result.loops) == 6
    for depth in range(3):
        at_depth = [loop for loop in result.loops if loop.depth == depth]
        outer = [lp for lp in at_depth if signed_area(lp.points) > 0]
        holes = [lp for lp in at_depth if signed_area(lp.points) < 0]
        assert len(outer) == 1 and len(holes) == 1
        inset = (depth + 0.5) * W
        assert signed_area(outer[0].points) == pytest.approx((side - 2 * inset) ** 2)
        assert -signed_area(holes[0].points) == pytest.approx((hole + 2 * inset) ** 2)
        assert shapely.LinearRing(outer[0].points).length == pytest.approx(4 * (side - 2 * inset))
        expected_kind = WALL_OUTER if depth == 0 else WALL_INNER
        assert all(lp.kind == expected_kind and lp.island == 0 for lp in at_depth)
    # the inner region starts at the inner edge of the third wall
    assert result.inner.area == pytest.approx((side - 6 * W) ** 2 - (hole + 6 * W) ** 2)


def test_loops_are_open_ended_and_ordered_outside_in():
    (result,) = plan_walls([square_with_hole()], SliceSettings())
    for loop in result.loops:
        assert not np.allclose(loop.points[0], loop.points[-1])
    depths = [loop.depth for loop in result.loops]
    assert depths == sorted(depths)


def test_hole_gets_no_wall_points_inside_it():
    hole = shapely.Point(5, 5).buffer(1.5, quad_segs=32)
    part = shapely.box(0, 0, 10, 10).difference(hole)
    (result,) = plan_walls([part], SliceSettings())
    points = np.concatenate([loop.points for loop in result.loops])
    # every centre line keeps at least half a line width off the hole's edge
    assert shapely.distance(shapely.points(points), hole).min() >= 0.5 * W - 0.011
    assert not shapely.intersects(result.inner, hole)


def test_separate_islands_are_numbered():
    section = shapely.MultiPolygon([shapely.box(0, 0, 5, 5), shapely.box(10, 0, 15, 5)])
    (result,) = plan_walls([section], SliceSettings())
    islands = {loop.island for loop in result.loops}
    assert islands == {0, 1}
    for island in islands:
        assert len([lp for lp in result.loops if lp.island == island]) == 3


@pytest.mark.parametrize("width", [0.05, 0.3, 0.39])
def test_sliver_narrower_than_a_line_gets_nothing(width):
    sliver = shapely.box(0, 0, width, 20)
    (result,) = plan_walls([sliver], SliceSettings())
    assert result.loops == [] and result.inner.is_empty


@pytest.mark.parametrize("width, depths", [
    (1.25, [0]),  # the second loop would circle a 0.05 mm strip, retracing itself: dropped
    (1.5, [0, 1]),  # the second loop circles a 0.3 mm strip; the third has no room
    (2.5, [0, 1, 2]),
])
def test_region_too_thin_for_all_walls_gets_only_the_walls_that_fit(width, depths):
    (result,) = plan_walls([shapely.box(0, 0, width, 20)], SliceSettings())
    assert [loop.depth for loop in result.loops] == depths
    inner_width = width - 6 * W
    if inner_width > 0:
        assert result.inner.area == pytest.approx(inner_width * (20 - 6 * W))
    else:
        assert result.inner.is_empty


@hsettings(max_examples=60, deadline=None)
@given(width=st.floats(0.05, 3.0), length=st.floats(0.5, 30.0), angle=st.floats(0, 180),
       wedge=st.booleans())
def test_thin_regions_give_no_garbage(width, length, angle, wedge):
    if wedge:  # a long thin triangle: every width from `width` down to zero along it
        shape = shapely.Polygon([(0, 0), (length, 0), (0, width)])
    else:
        shape = shapely.box(0, 0, length, width)
    section = shapely.affinity.rotate(shape, angle, origin=(0, 0))
    (result,) = plan_walls([section], SliceSettings())
    allowed = section.buffer(-0.5 * W + 0.02)  # centre lines half a line inside, within tolerance
    for loop in result.loops:
        ring = shapely.LinearRing(loop.points)
        assert ring.is_valid and ring.is_simple
        assert shapely.Polygon(ring).area >= 0.25 * W ** 2
        assert allowed.buffer(1e-9).covers(ring)
    assert result.inner.is_empty or section.buffer(1e-9).covers(result.inner)


def test_curves_are_simplified_within_tolerance():
    disc = shapely.Point(0, 0).buffer(10, quad_segs=1024)  # 4096 points on the circle
    (result,) = plan_walls([disc], SliceSettings())
    outer = result.loops[0]
    assert len(outer.points) < 1000
    radius = np.linalg.norm(outer.points, axis=1)
    assert np.all(np.abs(radius - (10 - 0.5 * W)) < 0.011)


def test_empty_and_zero_wall_sections():
    empty, square = plan_walls([shapely.MultiPolygon(), shapely.box(0, 0, 5, 5)],
                               SliceSettings(wall_thickness=0))
    assert empty.loops == [] and empty.inner.is_empty
    assert square.loops == [] and square.inner.area == pytest.approx(25.0)


@pytest.mark.shared
@pytest.mark.parametrize("stl", shared_model_params())
def test_shared_models_give_valid_walls_and_lines_inside_every_section(stl):
    from slicer.contours import slice_sections
    from slicer.mesh import load_stl, place_on_bed
    from slicer.regions import plan_regions
    from slicer.schedule import build_schedule
    from slicer.settings import MachineSpec

    machine = MachineSpec(bed_x=305, bed_y=305, max_z=305, filament_diameter=1.75,
                          hotend_max_temp=300, bed_max_temp=120)
    settings = SliceSettings()  # the adaptive schedule: mixed thicknesses
    mesh = place_on_bed(load_stl(stl), machine)
    layers = build_schedule(mesh, settings)
    sections = slice_sections(mesh, np.array([layer.slice_z for layer in layers]))
    paths = plan_regions(sections, layers, settings)
    assert sum(len(p.walls) for p in paths) >= len(layers)
    for p, section in zip(paths, sections):
        # centre lines stay half a line width inside the section (up to the simplification)
        allowed = section.buffer(-0.5 * W + 0.02)
        rings = [shapely.LinearRing(loop.points) for loop in p.walls]
        assert all(ring.is_valid for ring in rings), p.index
        if rings:
            assert allowed.covers(shapely.MultiLineString(rings)), p.index
        segments = np.concatenate([p.infill, p.skin])
        if len(segments):
            assert section.buffer(1e-6).covers(shapely.multilinestrings(segments)), p.index


def test_self_intersecting_input_is_repaired_not_half_dropped():
    bow_tie = shapely.Polygon([(0, 0), (10, 10), (10, 0), (0, 10)])  # two triangles, invalid
    (result,) = plan_walls([bow_tie], SliceSettings())
    outer = [loop for loop in result.loops if loop.depth == 0]
    assert len(outer) == 2 and {loop.island for loop in outer} == {0, 1}


@pytest.mark.parametrize("angle", [0.0, 90.0])
def test_gap_left_by_a_dropped_loop_is_filled_with_a_centre_line(angle):
    from slicer.layers import Layer
    from slicer.regions import plan_regions

    # 1.25 mm wide: one loop covers 0..0.4 and 0.85..1.25; the 0.45 mm between is a gap
    strip = shapely.box(0, 0, 1.25, 20)
    (result,) = plan_walls([strip], SliceSettings())
    assert result.gaps.area == pytest.approx(0.45 * (20 - 0.8), rel=0.02)
    assert strip.buffer(-W + 1e-6).covers(result.gaps)
    (paths,) = plan_regions([strip], [Layer(0.0, 0.2)],
                            SliceSettings(infill_angles=(angle,), top_thickness=0,
                                          bottom_thickness=0))
    assert len(paths.infill) == 0 and len(paths.skin) == 0
    # down the gap's middle and back, half the gap's width each way (slicer/thinwalls.py)
    assert len(paths.thin_walls) == 1 and paths.thin_widths == pytest.approx([0.225], abs=0.01)
    line = shapely.LineString(paths.thin_walls[0])
    assert result.gaps.buffer(1e-6).covers(line) and line.length > 2 * (20 - 0.8 - 0.45)
    assert np.ptp(paths.thin_walls[0][:, 0]) < 0.1  # a sliver around x = 0.625


def test_regions_with_room_for_all_walls_have_no_gaps():
    (result,) = plan_walls([square_with_hole()], SliceSettings())
    assert result.gaps.is_empty
