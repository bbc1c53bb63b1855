"""The mesh reading's fast paths (packed value sorts, column reductions) give exactly what
the plain numpy calls they replace give: the vertex order and the edge ids feed the contours,
so a different order would change the G-code."""
from __future__ import annotations

import numpy as np
import trimesh

from slicer import meshrepair


def _soup(seed: int = 0) -> np.ndarray:
    """An icosphere's triangles in shuffled facet order: every vertex repeated 5-6 times."""
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=7.0)
    rng = np.random.default_rng(seed)
    return np.asarray(sphere.triangles, dtype=np.float64)[rng.permutation(len(sphere.faces))]


def _merged_by_argsort(triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The reference: unique points ranked by their whole 64-bit hash."""
    points = triangles.reshape(-1, 3) + 0.0
    key = meshrepair._hash(points.view(np.uint64))
    unique_keys, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    return points[first], inverse.reshape(-1, 3)


def test_vertex_merge_ranks_vertices_by_the_whole_hash():
    triangles = _soup()
    vertices, faces = meshrepair.merge_vertices(triangles)
    want_vertices, want_faces = _merged_by_argsort(triangles)
    assert len(vertices) == 642
    assert np.array_equal(vertices, want_vertices)
    assert np.array_equal(faces, want_faces)


def test_vertex_merge_when_the_hashes_top_bits_collide(monkeypatch):
    # distinct hashes that differ only in the low bits the packed sort gives to the index
    monkeypatch.setattr(meshrepair, "_hash",
                        lambda bits: bits[:, 0] % np.uint64(7) + np.uint64(1 << 40))
    triangles = _soup(1)
    vertices, faces = meshrepair.merge_vertices(triangles)
    assert len(vertices) == 642
    assert np.array_equal(vertices[faces], triangles + 0.0)


def test_edge_ids_are_numpy_uniques_inverse():
    vertices, faces = meshrepair.merge_vertices(_soup(2))
    u, v = faces.ravel(), np.roll(faces, -1, axis=1).ravel()
    key = np.minimum(u, v) * len(vertices) + np.maximum(u, v)
    want = np.unique(key, return_inverse=True)[1].reshape(-1, 3)
    assert np.array_equal(meshrepair.edge_ids(faces, len(vertices)), want)
    # a vertex count too large to pack beside the positions takes np.unique itself
    huge = 1 << 31
    assert np.array_equal(meshrepair.edge_ids(faces, huge), np.unique(
        np.minimum(u, v) * huge + np.maximum(u, v), return_inverse=True)[1].reshape(-1, 3))


def test_sorted_rows_and_column_bounds_match_numpy():
    rng = np.random.default_rng(3)
    faces = rng.integers(0, 50, size=(500, 3))
    assert np.array_equal(meshrepair._sorted_rows(faces), np.sort(faces, axis=1))
    points = rng.normal(size=(400, 3))
    lo, hi = meshrepair.column_bounds(points)
    assert np.array_equal(lo, points.min(axis=0)) and np.array_equal(hi, points.max(axis=0))


def test_duplicate_facets_found_past_the_sorted_check():
    vertices, faces = meshrepair.merge_vertices(_soup(4))
    doubled = np.concatenate([faces, faces[:5], faces[7:9, ::-1]])
    kept, dropped = meshrepair.drop_duplicates(doubled)
    # 5 repeats dropped; a facet and its reverse twin cancel, both go
    assert dropped == 5 + 4
    assert len(kept) == len(faces) - 2
