"""The raster the support is planned on (slicer/support_raster.py) and its polygons
(slicer/support_trace.py): pixels in by their centres, layers packed in bits, discs grown and
shrunk, and masks traced back to valid polygons with their holes."""
from __future__ import annotations

import math

import numpy as np
import shapely

from slicer.support_raster import (Grid, grown, layer_counts, layers_shifted, packed,
                                   rasterize, shrunk, unpacked)
from slicer.support_trace import traced

GRID = Grid(x0=0.0, y0=0.0, pixel=0.1, rows=120, cols=140, layers=11)


def ring_part():
    """A 10 x 8 mm plate with a 4 x 2 mm hole and an island in it."""
    plate = shapely.box(1, 1, 11, 9).difference(shapely.box(3, 3, 7, 5))
    return shapely.union(plate, shapely.box(4, 3.5, 5, 4.5))


def layers_of(geom, at):
    geoms = np.empty(GRID.layers, dtype=object)
    geoms[:] = [geom if i in at else shapely.MultiPolygon() for i in range(GRID.layers)]
    return geoms


def test_pixels_are_in_by_their_centres_on_their_layers_only():
    part = ring_part()
    masks = unpacked(rasterize(layers_of(part, {2, 9}), GRID), GRID)
    counts = masks.sum(axis=(1, 2))
    assert counts[[0, 1, 3, 8, 10]].sum() == 0
    assert counts[2] == counts[9] == round(part.area / 0.01)  # edges on half pixels: exact
    # the island in the hole is in, the hole around it out
    assert masks[2, 40, 45] and not masks[2, 40, 35] and masks[2, 20, 20]
    assert (layer_counts(packed(masks), GRID) == counts).all()


def test_layers_shift_across_the_bytes_and_stop_at_the_ends():
    stack = rasterize(layers_of(shapely.box(2, 2, 4, 4), {0, 7, 8, 10}), GRID)
    for k in (1, 3, -1, -4):
        got = unpacked(layers_shifted(stack, k, GRID), GRID).any(axis=(1, 2))
        want = np.zeros(GRID.layers, dtype=bool)
        for j in (0, 7, 8, 10):
            if 0 <= j - k < GRID.layers:
                want[j - k] = True
        assert (got == want).all(), k


def test_growing_and_shrinking_use_a_disc():
    dot = rasterize(layers_of(shapely.box(6.95, 5.95, 7.05, 6.05), {4}), GRID)  # one pixel
    disc = unpacked(grown(dot, 10), GRID)[4]
    assert abs(disc.sum() - math.pi * 100) < 0.05 * math.pi * 100
    square = rasterize(layers_of(shapely.box(2, 2, 8, 8), {4}), GRID)
    inner = unpacked(shrunk(square, 10, GRID), GRID)[4]
    assert inner.sum() == 40 * 40  # centres 2.0-7.9 are in, 10 pixels off either end: 3.0-6.9
    # a strip 15 pixels wide keeps nothing of an erosion by 8 pixels (17 wide)
    strip = rasterize(layers_of(shapely.box(2, 2, 3.5, 9), {4}), GRID)
    assert not unpacked(shrunk(strip, 8, GRID), GRID).any()


def test_traced_polygons_are_the_pixels_with_their_holes():
    part = ring_part()
    stack = rasterize(layers_of(part, {1, 8}), GRID)
    regions = traced(stack, GRID, simplify_px=0.0)
    assert shapely.is_valid(regions).all()
    assert [r.is_empty for r in regions] == [i not in (1, 8) for i in range(GRID.layers)]
    for i in (1, 8):
        assert math.isclose(regions[i].area, part.area, rel_tol=1e-9)
        # pixel squares round the centres inside: the outline half a pixel lower left
        moved = shapely.transform(part, lambda xy: xy - 0.05)
        assert shapely.equals_exact(shapely.normalize(regions[i]), shapely.normalize(moved),
                                    tolerance=1e-9)
        assert len(shapely.get_parts(regions[i])) == 2  # the plate and the island


def test_pixels_touching_at_a_corner_are_separate_valid_polygons():
    masks = np.zeros((GRID.layers, GRID.rows, GRID.cols), dtype=bool)
    masks[3, 10:20, 10:20] = True
    masks[3, 20:30, 20:30] = True  # touches the first at one corner
    masks[3, 10:20, 30:40] = True
    masks[3, 20:30, 40:45] = True  # and a third square beside it, likewise
    regions = traced(packed(masks), GRID)
    parts = shapely.get_parts(regions[3])
    assert len(parts) == 4 and shapely.is_valid(regions[3])
    assert math.isclose(regions[3].area, masks.sum() * 0.01, rel_tol=0.02)
