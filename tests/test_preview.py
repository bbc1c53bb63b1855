"""Toolpath previews: the segments drawn per layer and kind, and the PNGs."""
from __future__ import annotations

import numpy as np
import pytest

from slicer import moves as M
from slicer.report.accuracy import predict_accuracy
from slicer.layers import Layer
from slicer.report.preview import layer_segments, pick_layers, plot_accuracy, plot_toolpaths

PNG = b"\x89PNG\r\n\x1a\n"


def two_layers() -> np.ndarray:
    """Layer 0: a travel then a 10 mm square wall; layer 1: a retract, travel and infill line."""
    rows = [(0, 0, 0.2, 0, M.TRAVEL, -1), (0, 0, 0.2, 0, M.TRAVEL, 0),
            (10, 0, 0.2, 1, M.WALL_OUTER, 0), (10, 10, 0.2, 2, M.WALL_OUTER, 0),
            (0, 10, 0.2, 3, M.WALL_OUTER, 0), (0, 0, 0.2, 4, M.WALL_OUTER, 0),
            (0, 0, 0.4, 3, M.RETRACT, 1), (2, 2, 0.4, 3, M.TRAVEL, 1),
            (2, 2, 0.4, 4, M.UNRETRACT, 1), (8, 2, 0.4, 4.6, M.INFILL, 1)]
    arr = M.empty(len(rows))
    for i, (x, y, z, e, kind, layer) in enumerate(rows):
        arr[i] = (x, y, z, e, 30.0, kind, layer)
    return arr


def test_layer_segments_by_kind_skip_e_only_rows():
    arr = two_layers()
    first = layer_segments(arr, 0)
    assert set(first) == {M.WALL_OUTER}  # the travel of layer 0 does not move in XY
    assert len(first[M.WALL_OUTER]) == 4
    lengths = np.linalg.norm(first[M.WALL_OUTER][:, 1] - first[M.WALL_OUTER][:, 0], axis=1)
    assert lengths.sum() == pytest.approx(40.0)
    second = layer_segments(arr, 1)
    assert set(second) == {M.TRAVEL, M.INFILL}  # retract/unretract draw nothing
    assert second[M.INFILL].tolist() == [[[2, 2], [8, 2]]]


def test_toolpath_png(tmp_path):
    out = plot_toolpaths(two_layers(), [0, 1], tmp_path / "p.png", {0: 0.2, 1: 0.4}, "square")
    assert out.read_bytes()[:8] == PNG


def test_accuracy_png(tmp_path):
    import trimesh

    from slicer.mesh import mesh_from_trimesh

    s = trimesh.creation.icosphere(subdivisions=2, radius=5.0)
    s.apply_translation([0, 0, 5])
    mesh = mesh_from_trimesh(s)
    layers = [Layer(i * 0.2, (i + 1) * 0.2) for i in range(50)]
    out = plot_accuracy([predict_accuracy(mesh, layers, "uniform")], tmp_path / "a.png")
    assert out.read_bytes()[:8] == PNG


@pytest.mark.parametrize("spec, expected", [
    ("0,last", [0, 99]), ("50%", [50]), ("-1,-2", [99, 98]), ("0, 10 ,", [0, 10])])
def test_pick_layers(spec, expected):
    assert pick_layers(spec, 100) == expected


@pytest.mark.parametrize("spec", ["100", "x", "", "-101"])
def test_pick_layers_rejects_junk(spec):
    with pytest.raises(ValueError):
        pick_layers(spec, 100)


@pytest.mark.parametrize("spec", ["abc", "1,x%"])
def test_pick_layers_names_the_bad_item(spec):
    with pytest.raises(ValueError, match="is not a layer"):
        pick_layers(spec, 100)
