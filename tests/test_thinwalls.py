"""Thin walls: fins from 0.3 to 1.5 mm wide, checked from the G-code alone. Every wall from the
nozzle's 0.4 mm up prints on every layer (with about its own volume of plastic, not a doubled
loop); thinner ones are reported once each with their Z range."""
from __future__ import annotations

import math
import re
from functools import lru_cache

import numpy as np
import pytest
import trimesh

from host.config import load_printer
from slicer.mesh import Mesh
from slicer.pipeline import slice_mesh
from slicer.settings import SliceSettings
from slicer.thinwalls import centre_lines, strip_size

WIDTHS = (0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.7, 0.8, 1.0, 1.2, 1.5)
LENGTH, HEIGHT, GAP = 10.0, 3.0, 4.0
MACHINE = load_printer("generic_marlin").machine


def fins() -> Mesh:
    boxes, x = [], 0.0
    for w in WIDTHS:
        box = trimesh.creation.box([w, LENGTH, HEIGHT])
        box.apply_translation([x + w / 2, LENGTH / 2, HEIGHT / 2])
        boxes.append(box)
        x += w + GAP
    part = trimesh.util.concatenate(boxes)
    return Mesh(np.asarray(part.vertices, float), np.asarray(part.faces, np.int64), name="fins",
                source_format="generated")


@lru_cache(maxsize=None)
def sliced(adaptive: bool):
    return slice_mesh(fins(), SliceSettings(adaptive=adaptive), MACHINE)


def extrusions(lines):
    """(layer, x0, y0, x1, y1, de) of every extruding G1 move in the text (absolute E)."""
    out, layer, x, y, e = [], -1, 0.0, 0.0, 0.0
    for line in lines:
        if line.startswith(";LAYER:"):
            layer = int(line[7:])
        if not line.startswith(("G0", "G1")):
            if line.startswith("G92"):
                e = float(re.search(r"E(-?[\d.]+)", line).group(1))
            continue
        words = dict((w[0], float(w[1:])) for w in line.split(";")[0].split()[1:])
        nx, ny, ne = words.get("X", x), words.get("Y", y), words.get("E", e)
        if ne > e and layer >= 0 and (nx, ny) != (x, y):  # not an unretract
            out.append((layer, x, y, nx, ny, ne - e))
        x, y, e = nx, ny, ne
    return np.array(out)


def fin_boxes(result):
    x0, y0 = result.mesh.bounds[0][:2]
    boxes, x = [], x0
    for w in WIDTHS:
        boxes.append((x, y0, x + w, y0 + LENGTH))
        x += w + GAP
    return boxes


@pytest.mark.parametrize("adaptive", [True, False])
def test_every_fin_from_the_nozzle_width_up_prints_on_every_layer(adaptive):
    result = sliced(adaptive)
    moves = extrusions(result.gcode_lines())
    filament_area = math.pi * MACHINE.filament_diameter ** 2 / 4
    thickness = np.array([layer.thickness for layer in result.layers])
    for w, (bx0, by0, bx1, by1) in zip(WIDTHS, fin_boxes(result)):
        inside = ((moves[:, 1] >= bx0 - 1e-3) & (moves[:, 1] <= bx1 + 1e-3)
                  & (moves[:, 3] >= bx0 - 1e-3) & (moves[:, 3] <= bx1 + 1e-3)
                  & (moves[:, 2] >= by0 - 1e-3) & (moves[:, 4] <= by1 + 1e-3)
                  & (moves[:, 4] >= by0 - 1e-3) & (moves[:, 2] <= by1 + 1e-3))
        layers = moves[inside, 0].astype(int)
        if w < 0.4:
            assert len(layers) == 0, f"{w} mm fin: too thin, reported, not printed"
            continue
        assert set(layers) == set(range(len(result.layers))), f"{w} mm fin misses layers"
        # about the fin's own volume: one line of its width, not a loop laid twice over it
        plastic = np.bincount(layers, weights=moves[inside, 5]) * filament_area
        volume = w * LENGTH * thickness
        ratio = plastic / volume
        assert 0.8 < ratio.min() and ratio.max() < 1.25, f"{w} mm fin: {ratio.min():.2f}-" \
            f"{ratio.max():.2f} of its volume"


def test_fins_too_thin_are_reported_once_with_their_z_range():
    result = sliced(True)
    assert len(result.warnings) == 2
    boxes = fin_boxes(result)
    for w, box, warning in zip(WIDTHS[:2], boxes, result.warnings):
        assert f"a wall {w:.2f} mm wide at x {box[0]:.1f}-{box[2]:.1f}" in warning
        assert f"z 0.00-{HEIGHT:.2f} mm is thinner than the 0.4 mm" in warning


def test_a_narrower_limit_prints_the_thinner_fins_too():
    result = slice_mesh(fins(), SliceSettings(min_wall_width=0.3), MACHINE)
    assert result.warnings == []
    widths = np.concatenate([p.thin_widths for p in result.layer_paths])
    assert (np.abs(widths - 0.3) < 0.01).sum() == len(result.layers)  # the 0.3 fin, each layer


def test_centre_line_of_a_strip_runs_down_its_middle_half_a_width_short_of_each_end():
    import shapely

    strip = shapely.box(0, 0, 10, 0.5)
    assert strip_size(np.array([strip]))[0][0] == pytest.approx(0.5)
    lines, owner = centre_lines(np.array([strip]), 0.4)
    assert len(lines) == 1 and list(owner) == [0]
    xy = lines[0]
    assert np.allclose(xy[:, 1], 0.25, atol=0.02)
    assert sorted([xy[0, 0], xy[-1, 0]]) == pytest.approx([0.25, 9.75], abs=0.1)


def test_thin_walls_are_typed_as_outer_walls_as_cura_writes_them(tmp_path):
    """A thin wall is the part's outside: `;TYPE:WALL-OUTER`, the name Cura gives its own thin
    walls and the one every Cura-flavour reader (ours, Cura's, OctoPrint viewers) knows."""
    from slicer import moves as mv
    from slicer.gcode_reader import read_moves

    result = sliced(False)
    out = tmp_path / "fins.gcode"
    out.write_text("\n".join(result.gcode_lines()) + "\n")
    moves, _ = read_moves(out)
    bx0, by0, bx1, by1 = fin_boxes(result)[WIDTHS.index(0.6)]  # one centre line, no loop
    printing = moves[np.isin(moves["kind"], list(mv.EXTRUDING_KINDS))]
    inside = printing[(printing["x"] > bx0 - 1e-3) & (printing["x"] < bx1 + 1e-3)
                      & (printing["y"] > by0 - 1e-3) & (printing["y"] < by1 + 1e-3)]
    assert len(inside) >= len(result.layers)
    assert set(inside["kind"].tolist()) == {mv.WALL_OUTER}
