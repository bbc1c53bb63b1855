"""plan_moves on hand-built LayerPaths: order, extrusion, retraction, Z, speeds, skirt."""
import math

import numpy as np
import pytest
import shapely

from slicer import moves as mv
from slicer.layers import Layer
from slicer.paths import LayerPaths, Loop
from slicer.settings import MachineSpec, SliceSettings
from slicer.toolpath import RETRACT_MIN_TRAVEL, SKIRT_GAP, order_raster, plan_moves

MACHINE = MachineSpec(bed_x=200, bed_y=200, max_z=200, filament_diameter=1.75,
                      hotend_max_temp=260, bed_max_temp=100, retract_length=1.5)
SETTINGS = SliceSettings(skirt_loops=0)


def square(x0, y0, size):
    return np.array([[x0, y0], [x0 + size, y0], [x0 + size, y0 + size], [x0, y0 + size]], float)


def raster(x0, x1, ys):
    return np.array([[[x0, y], [x1, y]] for y in ys], float)


def island_walls(x0, y0, size, island=0, depths=3, width=0.4):
    return [Loop(square(x0 + d * width, y0 + d * width, size - 2 * d * width),
                 mv.WALL_OUTER if d == 0 else mv.WALL_INNER, island, d) for d in range(depths)]


def extruded(rows):
    return np.diff(rows["e"], prepend=0.0)


def path_length(paths: LayerPaths) -> float:
    """Printed length straight from the geometry: closed loops plus raster segments."""
    total = 0.0
    for loop in paths.walls:
        closed = np.vstack([loop.points, loop.points[:1]])
        total += np.linalg.norm(np.diff(closed, axis=0), axis=1).sum()
    for segs in (paths.infill, paths.skin):
        total += np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1).sum()
    return total


def test_extrusion_is_width_times_layer_thickness_over_filament_area():
    layers = [Layer(0.0, 0.3), Layer(0.3, 0.4)]  # unequal on purpose
    paths = [LayerPaths(i, layer, walls=island_walls(50, 50, 20),
                        infill=raster(52, 68, np.arange(52, 68, 4.0)),
                        skin=raster(52, 68, np.arange(53, 68, 0.4)))
             for i, layer in enumerate(layers)]
    moves, starts = plan_moves(paths, SETTINGS, MACHINE)
    area = math.pi * 1.75 ** 2 / 4
    for i, p in enumerate(paths):
        rows = moves[starts[i]:starts[i + 1]]
        de = np.diff(moves["e"], prepend=0.0)[starts[i]:starts[i + 1]]
        want = path_length(p) * 0.4 * p.layer.thickness / area
        assert de[np.isin(rows["kind"], mv.EXTRUDING_KINDS)].sum() == pytest.approx(want, rel=1e-9)
    # retractions give back what they take: the final E is the extruded total
    assert moves["e"][-1] == pytest.approx(sum(path_length(p) * 0.4 * p.layer.thickness / area
                                               for p in paths), rel=1e-9)


def test_layer_starts_and_z_per_layer():
    layers = [Layer(0.0, 0.2), Layer(0.2, 0.3), Layer(0.3, 0.5)]
    paths = [LayerPaths(i, l, walls=island_walls(10, 10, 10, depths=1)) for i, l in
             enumerate(layers)]
    moves, starts = plan_moves(paths, SETTINGS, MACHINE)
    assert len(starts) == 4 and starts[0] == 0 and starts[-1] == len(moves)
    for i, layer in enumerate(layers):
        rows = moves[starts[i]:starts[i + 1]]
        assert (rows["layer"] == i).all()
        assert np.allclose(rows["z"], layer.top)
        if i:
            # the layer change is a Z-only move from where the last layer ended
            prev = moves[starts[i] - 1]
            assert (rows[0]["x"], rows[0]["y"]) == (prev["x"], prev["y"])
            assert rows[0]["kind"] == mv.TRAVEL and rows[0]["z"] == layer.top


def test_inner_walls_before_outer_and_loops_closed():
    paths = [LayerPaths(0, Layer(0, 0.2), walls=island_walls(10, 10, 20, depths=3))]
    moves, _ = plan_moves(paths, SETTINGS, MACHINE)
    kinds = moves["kind"][moves["kind"] != mv.TRAVEL]
    assert kinds[-1] == mv.WALL_OUTER and (kinds[:8] == mv.WALL_INNER).all()
    # each loop ends where it started (closed), with 4 extruding rows for 4 corners
    starts = np.flatnonzero(moves["kind"] == mv.TRAVEL)
    for s in starts:
        loop = moves[s:s + 5]
        assert (loop["x"][0], loop["y"][0]) == (loop["x"][-1], loop["y"][-1])
    # innermost first: the first loop lies inside the last one
    first_x = moves["x"][starts[0]:starts[0] + 5]
    last_x = moves["x"][starts[-1]:starts[-1] + 5]
    assert first_x.min() > last_x.min() and first_x.max() < last_x.max()


def test_islands_nearest_first_and_seam_near_the_nozzle():
    layers = [Layer(0, 0.2), Layer(0.2, 0.4)]
    right = island_walls(150, 100, 10, island=0, depths=1)
    both = island_walls(20, 100, 10, island=0, depths=1) + island_walls(150, 100, 10, 1, 1)
    moves, starts = plan_moves([LayerPaths(0, layers[0], walls=right),
                                LayerPaths(1, layers[1], walls=both)], SETTINGS, MACHINE)
    layer1 = moves[starts[1]:]
    printed = layer1[layer1["kind"] == mv.WALL_OUTER]
    assert printed["x"][0] > 100  # the island next to where layer 0 ended comes first
    assert printed["x"][-1] < 100
    # the nozzle ended layer 0 at its loop start; layer 1's loop starts at the same corner
    end0 = moves[starts[1] - 1]
    to_loop = layer1[1]  # after the Z move
    assert to_loop["kind"] == mv.TRAVEL and (to_loop["x"], to_loop["y"]) == (end0["x"], end0["y"])


def test_raster_order_prints_every_segment_once_and_travels_less():
    rng = np.random.default_rng(1)
    segs = np.concatenate([raster(0, 10, np.arange(0, 20, 1.0)),
                           raster(30, 40, np.arange(0, 20, 1.0))])
    shuffled = segs[rng.permutation(len(segs))]
    pts = order_raster(shuffled, np.array([0.0, 0.0]))
    printed = pts.reshape(-1, 2, 2)
    as_set = {tuple(sorted(map(tuple, s))) for s in printed}
    assert as_set == {tuple(sorted(map(tuple, s))) for s in segs}
    travel = np.linalg.norm(pts[2::2] - pts[1:-1:2], axis=1).sum()
    naive = np.linalg.norm(shuffled[1:, 0] - shuffled[:-1, 1], axis=1).sum()
    assert travel < naive / 5
    # back and forth: consecutive segments of one block run in opposite directions
    dx = printed[:, 1, 0] - printed[:, 0, 0]
    assert (np.sign(dx[1:20]) != np.sign(dx[:19])).all()
    # one jump between the two blocks: every other travel is a line spacing
    hops = np.linalg.norm(pts[2::2] - pts[1:-1:2], axis=1)
    assert (hops > 1.5).sum() == 1


def test_retract_when_a_long_travel_leaves_the_section():
    # a ring: walls around the outside and around the hole; infill on both sides of the hole
    outer, hole = square(0, 0, 40), square(15, 15, 10)
    section = shapely.Polygon(outer, [hole[::-1]])
    infill = np.array([[[2, 20], [13, 20]], [[27, 20], [38, 20]]], float)
    inside_hop = np.array([[[2, 5], [38, 5]], [[38, 6], [2, 6]]], float)
    paths = [LayerPaths(0, Layer(0, 0.2), infill=np.concatenate([inside_hop, infill]))]
    moves, _ = plan_moves(paths, SETTINGS, MACHINE, sections=[section])
    retracts = np.flatnonzero(moves["kind"] == mv.RETRACT)
    unretracts = np.flatnonzero(moves["kind"] == mv.UNRETRACT)
    assert len(retracts) == len(unretracts) >= 1
    travels = moves[np.flatnonzero(moves["kind"] == mv.TRAVEL)]
    for r, u in zip(retracts, unretracts):
        a, b = moves[r], moves[u]
        line = shapely.LineString([(a["x"], a["y"]), (b["x"], b["y"])])
        assert not section.covers(line) and line.length > RETRACT_MIN_TRAVEL
        assert moves["e"][r] == pytest.approx(moves["e"][r - 1] - 1.5)
        assert moves["e"][u] == pytest.approx(moves["e"][r - 1])
    assert len(travels) > len(retracts)  # the hops inside the section were not retracted
    # without sections every long travel retracts
    moves2, _ = plan_moves(paths, SETTINGS, MACHINE)
    assert (moves2["kind"] == mv.RETRACT).sum() > len(retracts)


def test_short_travels_never_retract_and_lift_goes_up_and_down():
    lifting = MACHINE.model_copy(update={"retract_lift": 0.4})
    paths = [LayerPaths(0, Layer(0, 0.2), infill=np.array(
        [[[0, 0], [10, 0]], [[10, 1], [0, 1]], [[50, 50], [60, 50]]], float))]
    moves, _ = plan_moves(paths, SETTINGS, lifting)
    assert (moves["kind"] == mv.RETRACT).sum() == 1
    r = int(np.flatnonzero(moves["kind"] == mv.RETRACT)[0])
    block = moves[r:r + 5]
    assert list(block["kind"]) == [mv.RETRACT, mv.TRAVEL, mv.TRAVEL, mv.TRAVEL, mv.UNRETRACT]
    assert list(block["z"]) == pytest.approx([0.2, 0.6, 0.6, 0.2, 0.2])


def test_first_layer_speed_then_print_speed():
    settings = SliceSettings(skirt_loops=0, first_layer_speed=15, print_speed=55,
                             travel_speed=150)
    paths = [LayerPaths(i, Layer(0.2 * i, 0.2 * i + 0.2), walls=island_walls(10, 10, 10))
             for i in range(2)]
    moves, starts = plan_moves(paths, settings, MACHINE)
    ext = np.isin(moves["kind"], mv.EXTRUDING_KINDS)
    layer0 = np.arange(len(moves)) < starts[1]
    assert set(moves["f"][ext & layer0]) == {15}
    assert set(moves["f"][ext & ~layer0]) == {55}
    xy_travel = (moves["kind"] == mv.TRAVEL) & (np.diff(moves["x"], prepend=np.nan) != 0)
    assert set(moves["f"][xy_travel]) == {150}


def test_skirt_on_the_first_layer_only_and_on_the_bed():
    settings = SliceSettings(skirt_loops=2)
    paths = [LayerPaths(i, Layer(0.2 * i, 0.2 * i + 0.2), walls=island_walls(90, 90, 20))
             for i in range(2)]
    moves, starts = plan_moves(paths, settings, MACHINE)
    skirt = moves[moves["kind"] == mv.SKIRT]
    assert len(skirt) and (skirt["layer"] == 0).all()
    part = shapely.Polygon(square(90, 90, 20))
    distances = shapely.distance(part, shapely.points(skirt["x"], skirt["y"]))
    # the gap is from the outline, the walls' points are half a line inside it
    assert distances.min() >= SKIRT_GAP + 0.2 - 1e-6
    assert distances.max() <= SKIRT_GAP + 0.2 + 0.4 + 1e-6
    # a part against the bed's edge gets no skirt rather than one off the bed
    edge = [LayerPaths(0, Layer(0, 0.2), walls=island_walls(0.5, 0.5, 20))]
    moves, _ = plan_moves(edge, settings, MACHINE)
    assert not (moves["kind"] == mv.SKIRT).any()
    assert moves["x"].min() >= 0 and moves["y"].min() >= 0


def test_empty_layers_have_no_rows_but_keep_their_place():
    layers = [Layer(0, 0.2), Layer(0.2, 0.4), Layer(0.4, 0.6)]
    paths = [LayerPaths(0, layers[0], walls=island_walls(10, 10, 10, depths=1)),
             LayerPaths(1, layers[1]),
             LayerPaths(2, layers[2], walls=island_walls(10, 10, 10, depths=1))]
    moves, starts = plan_moves(paths, SETTINGS, MACHINE)
    assert starts[1] == starts[2]
    assert set(np.unique(moves["layer"])) == {0, 2}
    assert np.allclose(moves["z"][starts[2]:], 0.6)
