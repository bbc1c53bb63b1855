"""Edge-level checks and repairs of an indexed surface: closedness, winding, small holes.

A closed, consistently wound surface uses every edge as often in one direction as in the
other (a manifold edge once each way; where two bodies touch along an edge, twice each way).
"""
from __future__ import annotations

import numpy as np

# a boundary loop this short is a missing facet or two; anything longer is a real hole
MAX_FILLED_LOOP = 4


def _directed_edges(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return faces.ravel(), np.roll(faces, -1, axis=1).ravel()


def edge_ids(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """(F, 3) id of the undirected edge from corner k to corner k + 1 of each facet."""
    u, v = _directed_edges(faces)
    key = np.minimum(u, v) * np.int64(n_vertices) + np.maximum(u, v)
    _, inverse = np.unique(key, return_inverse=True)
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
    fwd_keys = np.unique(forward)
    rev_pos = np.searchsorted(fwd_keys, backward)
    rev_pos = np.minimum(rev_pos, len(fwd_keys) - 1)
    has_reverse = fwd_keys[rev_pos] == backward
    boundary = ~has_reverse
    if not boundary.any():
        return faces, 0
    start, end = u[boundary], v[boundary]
    if len(np.unique(start)) != len(start):
        return faces, 0  # boundary loops that touch: not a simple missing facet
    step = dict(zip(start.tolist(), end.tolist()))
    added: list[list[int]] = []
    seen: set[int] = set()
    for first in step:
        if first in seen:
            continue
        loop = [first]
        while (nxt := step.get(loop[-1])) is not None and nxt != first and len(loop) <= MAX_FILLED_LOOP:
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
