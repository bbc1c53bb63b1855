"""Repeated layers: a prism's layers share their walls, a taper's do not drift."""
from __future__ import annotations

import numpy as np
import shapely

from slicer.perimeters import plan_walls
from slicer.repeats import REPEAT_MM, repeated_layers, same_objects, unique_calls
from slicer.settings import SliceSettings


def _rotated_start(poly: shapely.Polygon, by: int) -> shapely.Polygon:
    ring = np.asarray(poly.exterior.coords)[:-1]
    return shapely.Polygon(np.roll(ring, by, axis=0))


def test_noisy_copies_of_a_section_repeat_the_first_and_a_taper_does_not_drift():
    base = shapely.Polygon([(0, 0), (10, 0), (10, 4), (6, 4), (6, 10), (0, 10)])
    noisy = [shapely.affinity.translate(_rotated_start(base, k), 2e-5 * k, 0) for k in range(4)]
    # a slow taper: each layer within REPEAT_MM of the one below, the last far from the first
    taper = [shapely.affinity.scale(base, 1 + 0.6 * REPEAT_MM * k / 10, 1, origin=(0, 0))
             for k in range(1, 6)]
    other = [shapely.box(20, 20, 25, 25)]
    islands = np.array(noisy + taper + other, dtype=object)
    source = repeated_layers(islands, np.arange(len(islands)), len(islands))
    assert list(source[:4]) == [0, 0, 0, 0]  # same outline, other start point, float noise
    run = source[4:9]
    # within every run, each layer lies within REPEAT_MM of its run's first layer
    for k, s in zip(range(4, 9), run):
        assert shapely.hausdorff_distance(islands[k], islands[s]) <= REPEAT_MM
    assert len(set(run)) >= 2  # the taper is cut into runs instead of drifting
    assert source[9] == 9


def test_a_prism_computes_its_walls_once_and_every_layer_gets_them():
    outline = shapely.Polygon([(0, 0), (20, 0), (20, 12), (8, 12), (8, 20), (0, 20)]).difference(
        shapely.Point(5, 5).buffer(2))
    sections = [shapely.MultiPolygon([shapely.affinity.translate(outline, 1e-5 * (k % 2))])
                for k in range(6)]
    sections.append(shapely.MultiPolygon([shapely.box(0, 0, 20, 20)]))  # a different layer
    walls = plan_walls(sections, SliceSettings())
    first = walls[0]
    for lw in walls[1:6]:
        assert lw.inner is first.inner
        assert len(lw.loops) == len(first.loops)
        assert all(a is b for a, b in zip(lw.loops, first.loops))
        assert lw.loops is not first.loops  # a list of its own
    assert walls[6].inner is not first.inner
    assert walls[6].inner.area > first.inner.area


def test_unique_calls_calls_once_per_distinct_row_and_keeps_the_order():
    a, b = shapely.box(0, 0, 1, 1), shapely.box(0, 0, 2, 2)
    regions = np.array([a, a, b, a, b], dtype=object)
    angles = np.array([0.0, 0.0, 0.0, 90.0, 0.0])
    seen = []

    def area_times(rs, angle):
        seen.append(len(rs))
        return shapely.area(rs) * (1 + angle)

    out = unique_calls(area_times, regions, angles)
    assert seen == [3]  # (a, 0), (b, 0), (a, 90)
    assert list(out) == [1.0, 1.0, 4.0, 91.0, 4.0]
    assert list(same_objects(regions, np.array([a, b, b, a, a], dtype=object))) == \
        [True, False, True, True, False]
