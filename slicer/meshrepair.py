"""From a raw triangle soup to an indexed, closed, outward-wound surface — or a clear refusal.

What is repaired is what cannot change the solid: facets that collapse to an edge and exact duplicate facets are dropped (a facet and its reverse
twin cancel, like an internal double wall), inconsistent winding is made consistent, an
inside-out surface is turned outward, and one- or two-facet holes are filled. What remains
open, flat or without volume is refused, since it cannot be sliced into closed loops.
Exactly coincident vertices are merged too, but that is reading, not repairing: an STL stores
every facet's corners apart, so every file repeats its vertices and no repair is reported.

A closed, consistently wound surface uses every edge as often in one direction as in the
other (a manifold edge once each way; where two bodies touch along an edge, twice each way):
that balance is the closedness and winding check.

Zero-area facets whose three vertices are distinct stay: dropping one would open a sliver hole
in the surface, and their crossing segments have zero length, which the contour stage drops.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from slicer.distinct import sorted_distinct
from slicer.errors import MeshError


def merge_vertices(triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique vertices and (F, 3) faces indexing them; coincident means bit-identical.

    Points are grouped by a 64-bit hash of their coordinates' bits (one sort, not three) and
    every group is then checked to hold one point; on a collision a full sort decides.
    """
    points = np.ascontiguousarray(triangles.reshape(-1, 3) + 0.0)  # -0.0 and 0.0 merge
    key = _hash(points.view(np.uint64))
    merged = _merged_by_packed_key(points, key)
    if merged is not None:
        return merged
    order = np.argsort(key)
    ranked = key[order]
    starts = np.empty(len(ranked), dtype=bool)
    starts[0] = True
    np.not_equal(ranked[1:], ranked[:-1], out=starts[1:])
    ranked_points = np.take(points, order, axis=0)  # take: 3x faster than points[order] here
    same_as_previous = _same_as_previous(ranked_points)
    if (same_as_previous == starts[1:]).any():  # a group holding two different points
        order = np.lexsort(points.T[::-1])
        ranked_points = points[order]
        np.any(ranked_points[1:] != ranked_points[:-1], axis=1, out=starts[1:])
    return _grouped(ranked_points, order, starts)


def _same_as_previous(ranked_points: np.ndarray) -> np.ndarray:
    """Each point (but the first) equal to the one before it, compared column by column
    (8x faster than an all(axis=1) over rows of three)."""
    a, b = ranked_points[1:], ranked_points[:-1]
    return (a[:, 0] == b[:, 0]) & (a[:, 1] == b[:, 1]) & (a[:, 2] == b[:, 2])


def _grouped(ranked_points: np.ndarray, order: np.ndarray, starts: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    ids = np.cumsum(starts) - 1
    inverse = np.empty_like(ids)
    inverse[order] = ids
    return ranked_points[starts], inverse.reshape(-1, 3)


def _merged_by_packed_key(points: np.ndarray, key: np.ndarray
                          ) -> tuple[np.ndarray, np.ndarray] | None:
    """merge_vertices' result from one plain sort: each point's index in the low bits, the
    hash's top bits above it, so sorting values (SIMD, ~3x faster than argsort) gives the
    order too. Distinct points whose top bits differ rank as by the whole hash, so the
    vertices come out in the same order; None when the top bits of two points collide."""
    bits = max(int(len(points) - 1).bit_length(), 1)
    low = np.uint64((1 << bits) - 1)
    packed = np.sort((key & ~low) | np.arange(len(points), dtype=np.uint64))
    ranked = packed & ~low
    order = (packed & low).astype(np.int64)
    starts = np.empty(len(ranked), dtype=bool)
    starts[0] = True
    np.not_equal(ranked[1:], ranked[:-1], out=starts[1:])
    ranked_points = np.take(points, order, axis=0)
    same_as_previous = _same_as_previous(ranked_points)
    if (same_as_previous == starts[1:]).any():
        return None
    return _grouped(ranked_points, order, starts)


def _mix(x: np.ndarray) -> np.ndarray:
    """The splitmix64 finaliser: every input bit reaches every output bit."""
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


def _hash(bits: np.ndarray) -> np.ndarray:
    return _mix(_mix(_mix(bits[:, 0]) ^ bits[:, 1]) ^ bits[:, 2])


def drop_collapsed(faces: np.ndarray) -> tuple[np.ndarray, int]:
    """Facets with two equal vertex indices; their two real edges cancel, so removing is safe."""
    keep = ((faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2])
            & (faces[:, 2] != faces[:, 0]))
    return faces[keep], int((~keep).sum())


def drop_duplicates(faces: np.ndarray) -> tuple[np.ndarray, int]:
    """One facet per vertex triple; a facet and its reverse twin cancel out entirely."""
    keys = _triple_keys(_sorted_rows(faces))
    if keys.ndim == 1 and len(keys):  # the usual answer, none, from a plain sort
        ranked = np.sort(keys)
        if (ranked[1:] != ranked[:-1]).all():
            return faces, 0
    rolled = _canonical_rotation(faces)
    sign = np.where(rolled[:, 1] < rolled[:, 2], 1, -1)
    _, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    if inverse.max(initial=-1) + 1 == len(faces):
        return faces, 0
    net = np.bincount(inverse, weights=sign)
    candidate = np.flatnonzero(sign == np.sign(net)[inverse])
    _, first = np.unique(inverse[candidate], return_index=True)
    kept = np.sort(candidate[first])
    return faces[kept], len(faces) - len(kept)


def _sorted_rows(faces: np.ndarray) -> np.ndarray:
    """np.sort(faces, axis=1) for three columns, by min / max (a sort along rows of three
    is ~10x slower)."""
    a, b, c = faces[:, 0], faces[:, 1], faces[:, 2]
    lo = np.minimum(np.minimum(a, b), c)
    hi = np.maximum(np.maximum(a, b), c)
    return np.column_stack([lo, a + b + c - lo - hi, hi])


def _triple_keys(triples: np.ndarray) -> np.ndarray:
    """One int64 per index triple when the indices fit in 21 bits, else the rows themselves."""
    n = int(triples.max(initial=0)) + 1
    if n < 1 << 21:
        return (triples[:, 0] * n + triples[:, 1]) * n + triples[:, 2]
    return triples


def _canonical_rotation(faces: np.ndarray) -> np.ndarray:
    """Each facet's indices rotated (winding kept) so the smallest comes first."""
    shift = np.argmin(faces, axis=1)
    cols = (shift[:, None] + np.arange(3)) % 3
    return np.take_along_axis(faces, cols, axis=1)


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Volume by the divergence theorem, about the bounding-box centre for precision."""
    lo, hi = column_bounds(vertices)
    mid = 0.5 * (lo + hi)
    # one coordinate at a time, gathered for every corner (row k: corner k): a 1-D take is
    # ~4x faster than gathering rows of three, and the triple product a . (b x c) is then
    # plain elementwise arithmetic
    x, y, z = (np.take(vertices[:, j] - mid[j], faces.T) for j in range(3))
    triple = (x[0] * (y[1] * z[2] - z[1] * y[2]) + y[0] * (z[1] * x[2] - x[1] * z[2])
              + z[0] * (x[1] * y[2] - y[1] * x[2]))
    return float(triple.sum() / 6.0)


# a boundary loop this short is a missing facet or two; anything longer is a real hole
MAX_FILLED_LOOP = 4


def column_bounds(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-column min and max of an (N, k) array; a reduction down each column on its own
    is ~20x faster than min(axis=0), whose inner loop runs over only k values."""
    columns = [points[:, j] for j in range(points.shape[1])]
    return (np.array([c.min() for c in columns]), np.array([c.max() for c in columns]))


def _directed_edges(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return faces.ravel(), faces[:, [1, 2, 0]].ravel()


def edge_ids(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """(F, 3) id of the undirected edge from corner k to corner k + 1 of each facet."""
    u, v = _directed_edges(faces)
    key = np.minimum(u, v) * np.int64(n_vertices) + np.maximum(u, v)
    bits = max(int(len(key) - 1).bit_length(), 1)
    if int(n_vertices) ** 2 >= 1 << (63 - bits):
        _, inverse = np.unique(key, return_inverse=True)
        return inverse.reshape(-1, 3)
    # np.unique's inverse (the rank of each key among the distinct ones) from one plain sort
    # of key and position packed together: a value sort is ~3x faster than an argsort
    low = np.int64((1 << bits) - 1)
    packed = np.sort((key << bits) | np.arange(len(key), dtype=np.int64))
    ranked = packed >> bits
    ids = np.empty(len(key), dtype=np.int64)
    ids[0] = 0
    np.cumsum(ranked[1:] != ranked[:-1], out=ids[1:])
    inverse = np.empty_like(ids)
    inverse[packed & low] = ids
    return inverse.reshape(-1, 3)


def edge_balance(faces: np.ndarray, edges: np.ndarray) -> tuple[int, int]:
    """(open edges, misoriented edges): undirected edges used an odd number of times, and
    edges used an even number of times but not equally often in each direction."""
    u, v = _directed_edges(faces)
    ids = edges.ravel()
    n_edges = int(ids.max()) + 1
    uses = np.bincount(ids, minlength=n_edges)
    net = np.bincount(ids, weights=np.where(u < v, 1, -1), minlength=n_edges)
    odd = uses % 2 == 1
    return int(odd.sum()), int(((net != 0) & ~odd).sum())


def fill_small_holes(faces: np.ndarray, n_vertices: int) -> tuple[np.ndarray, int]:
    """Faces with every boundary loop of 3 or 4 edges closed by a fan; and how many were added.

    Longer loops are left open (the caller refuses the mesh): guessing a large missing patch
    would change the part.
    """
    u, v = _directed_edges(faces)
    n = np.int64(n_vertices)
    forward, backward = u * n + v, v * n + u
    # boundary: a directed edge whose reverse is not used (counts, for repeated edges)
    fwd_keys = sorted_distinct(forward)
    rev_pos = np.searchsorted(fwd_keys, backward)
    rev_pos = np.minimum(rev_pos, len(fwd_keys) - 1)
    has_reverse = fwd_keys[rev_pos] == backward
    boundary = ~has_reverse
    if not boundary.any():
        return faces, 0
    start, end = u[boundary], v[boundary]
    if len(sorted_distinct(start)) != len(start):
        return faces, 0  # boundary loops that touch: not a simple missing facet
    step = dict(zip(start.tolist(), end.tolist()))
    added: list[list[int]] = []
    seen: set[int] = set()
    for first in step:
        if first in seen:
            continue
        loop = [first]
        while len(loop) <= MAX_FILLED_LOOP:
            nxt = step.get(loop[-1])
            if nxt is None or nxt == first:
                break
            loop.append(nxt)
        seen.update(loop)
        if step.get(loop[-1]) == first and 3 <= len(loop) <= MAX_FILLED_LOOP:
            # the missing facets run against the boundary's direction
            added += [[loop[0], loop[k + 1], loop[k]] for k in range(1, len(loop) - 1)]
    if not added:
        return faces, 0
    return np.concatenate([faces, np.array(added, dtype=faces.dtype)]), len(added)


def consistent_winding(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Faces flipped so neighbours agree, and a body number per face; None if the surface is
    not orientable (a Moebius strip, a Klein bottle). Which way each body faces is arbitrary."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n_faces = len(faces)
    u, v = _directed_edges(faces)
    owner = np.repeat(np.arange(n_faces), 3)
    undirected = np.minimum(u, v) * np.int64(faces.max() + 1) + np.maximum(u, v)
    order = np.argsort(undirected, kind="stable")
    key = undirected[order]
    pairs = np.flatnonzero(key[1:] == key[:-1])  # consecutive uses of the same edge
    a, b = order[pairs], order[pairs + 1]
    same_direction = u[a] == u[b]  # they disagree: one of the two facets must turn
    fa, fb = owner[a], owner[b]
    # 2-colouring on the doubled graph: node f is "f as is", node f + F is "f flipped"
    src = np.concatenate([fa, fa + n_faces])
    dst = np.concatenate([np.where(same_direction, fb + n_faces, fb),
                          np.where(same_direction, fb, fb + n_faces)])
    graph = coo_matrix((np.ones(len(src)), (src, dst)), shape=(2 * n_faces, 2 * n_faces))
    _, label = connected_components(graph, directed=False)
    if (label[:n_faces] == label[n_faces:]).any():
        return None
    flip = label[:n_faces] > label[n_faces:]
    fixed = faces.copy()
    fixed[flip] = fixed[flip][:, ::-1]
    _, body = np.unique(np.minimum(label[:n_faces], label[n_faces:]), return_inverse=True)
    return fixed, body


class Repaired(NamedTuple):
    vertices: np.ndarray  # (V, 3)
    faces: np.ndarray  # (F, 3) consistently wound, outward
    edges: np.ndarray  # (F, 3) undirected edge id of corner k -> k + 1
    repairs: tuple[str, ...]


def repair(label: str, triangles: np.ndarray) -> Repaired:
    """Merged vertices, consistently outward faces, and the repairs done; MeshError otherwise.

    `label` names the source (a file path) in every message.
    """
    if len(triangles) == 0:
        raise MeshError(f"{label}: no facets")
    if not np.isfinite(triangles).all():
        raise MeshError(f"{label}: NaN or infinite coordinates")
    _thick_extent(label, triangles.reshape(-1, 3))
    repairs: list[str] = []
    vertices, faces = merge_vertices(triangles)
    faces, collapsed = drop_collapsed(faces)
    if collapsed:
        repairs.append(f"dropped {_facets(collapsed, 'degenerate')}")
    faces, duplicates = drop_duplicates(faces)
    if duplicates:
        repairs.append(f"dropped {_facets(duplicates, 'duplicate')}")
    if len(faces) == 0:
        raise MeshError(f"{label}: no facets with area (all {len(triangles)} are degenerate "
                        "or cancel out)")
    vertices, faces = _compacted(vertices, faces)
    extent = _thick_extent(label, vertices)
    edges = edge_ids(faces, len(vertices))
    open_edges, misoriented = edge_balance(faces, edges)
    if open_edges:
        faces, filled = fill_small_holes(faces, len(vertices))
        edges = edge_ids(faces, len(vertices))
        open_edges, misoriented = edge_balance(faces, edges)
        if open_edges:
            raise MeshError(f"{label}: not closed: {open_edges} open edges (holes in the "
                            "surface), so its sections are not closed loops; repair it in a "
                            "mesh tool first")
        repairs.append(f"filled {_facets(filled, 'missing')}")
    if misoriented:
        faces = _wound_outward(label, vertices, faces)
        edges = edge_ids(faces, len(vertices))
        if edge_balance(faces, edges)[1]:
            raise MeshError(f"{label}: facet winding cannot be made consistent (edges shared "
                            "by more than two facets disagree)")
        repairs.append(f"made facet winding consistent ({misoriented} edges disagreed)")
    volume = signed_volume(vertices, faces)
    if abs(volume) <= 1e-9 * float(np.prod(extent)):
        raise MeshError(f"{label}: encloses no volume (its shells cancel out)")
    if volume < 0:
        # reversed corners (c, b, a) have their edges in the order b-c, a-b, c-a
        faces, edges = faces[:, ::-1].copy(), edges[:, [1, 0, 2]].copy()
        repairs.append("turned inside-out facets outward")
    return Repaired(vertices, faces.astype(np.int64), edges, tuple(repairs))


def _facets(count: int, kind: str) -> str:
    return f"{count} {kind} facet" + ("" if count == 1 else "s")


def _compacted(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Only the vertices facets use, renumbered in the same order."""
    used = np.zeros(len(vertices), dtype=bool)
    used[faces] = True
    if used.all():
        return vertices, faces
    return vertices[used], (np.cumsum(used) - 1)[faces]


def _thick_extent(label: str, points: np.ndarray) -> np.ndarray:
    """The bounding-box size, refusing a part with no thickness along some axis."""
    lo, hi = column_bounds(points)
    extent = hi - lo
    if (extent <= 1e-9 * max(float(extent.max()), 1e-300)).any():
        axis = "xyz"[int(np.argmin(extent))]
        raise MeshError(f"{label}: flat part: zero thickness along {axis} (extent "
                        f"{extent[0]:.4g} x {extent[1]:.4g} x {extent[2]:.4g} mm), "
                        "nothing to print")
    return extent


def _wound_outward(label: str, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Consistent winding with every body facing out.

    Only for a file whose winding was inconsistent: its intent is lost, so a shell nested in
    another is taken as a second body, not a cavity.
    """
    fixed = consistent_winding(faces)
    if fixed is None:
        raise MeshError(f"{label}: facet winding cannot be made consistent (the surface is "
                        "not orientable)")
    faces, body = fixed
    centred = vertices - vertices.mean(axis=0)
    a, b, c = (centred[faces[:, k]] for k in range(3))
    volumes = np.bincount(body, weights=np.einsum("ij,ij->i", a, np.cross(b, c)))
    inward = volumes[body] < 0
    faces[inward] = faces[inward][:, ::-1]
    return faces
