"""Seam modes: where the wall loops start, read from the move array."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from host.config import load_printer
from slicer import moves as mv
from slicer.mesh import Mesh
from slicer.pipeline import slice_mesh
from slicer.settings import SliceSettings

MACHINE = load_printer("generic_marlin").machine


def mesh(tm) -> Mesh:
    return Mesh(np.asarray(tm.vertices, float), np.asarray(tm.faces, np.int64), name="p",
                source_format="generated")


def outer_starts(result) -> np.ndarray:
    """(x, y) where each outer wall loop starts (the travel before its first line ends there),
    one per layer here (one island, one outer loop)."""
    m = result.moves
    k = m["kind"]
    first = np.flatnonzero((k[1:] == mv.WALL_OUTER) & (k[:-1] != mv.WALL_OUTER)) + 1
    # the loop starts where the row before it left the nozzle
    at = first - 1
    return np.stack([m["x"][at], m["y"][at]], axis=1), m["layer"][first]


def sliced(tm, seam):
    return slice_mesh(mesh(tm), SliceSettings(seam=seam, min_layer_time=0), MACHINE)


def test_aligned_seams_stack_on_one_corner():
    starts, _ = outer_starts(sliced(trimesh.creation.box([20, 10, 3]), "aligned"))
    assert np.ptp(starts, axis=0).max() < 1e-6  # every layer on the same spot
    result = sliced(trimesh.creation.box([20, 10, 3]), "aligned")
    x0, y1 = result.mesh.bounds[0][0], result.mesh.bounds[1][1]
    assert starts[0] == pytest.approx([x0 + 0.2, y1 - 0.2], abs=0.02)  # the rear-left corner


def test_rear_seams_sit_at_the_back():
    tm = trimesh.creation.cylinder(radius=8, height=3, sections=48)
    result = sliced(tm, "rear")
    starts, _ = outer_starts(result)
    y1 = result.mesh.bounds[1][1]
    assert (starts[:, 1] > y1 - 0.3).all()
    assert np.ptp(starts[:, 0]) < 1.1  # the middle of the back, layer on layer


def test_nearest_seams_follow_the_nozzle():
    tm = trimesh.creation.cylinder(radius=8, height=3, sections=48)
    nearest = outer_starts(sliced(tm, "nearest"))[0]
    rear = outer_starts(sliced(tm, "rear"))[0]
    assert np.ptp(nearest, axis=0).max() > 1.0  # they wander with the end of each layer
    assert not np.allclose(nearest, rear)
