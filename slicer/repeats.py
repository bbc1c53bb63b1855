"""Layers that repeat a layer below: prismatic stretches of a part are computed once.

Along a vertical wall every layer's section is the same outline, but never bit for bit: the
STL's float32 vertices put the crossings of a slanted facet edge some 1e-5 mm apart from plane
to plane, and a flat face's triangulation slides the collinear crossing points (a ring's first
point among them) along a straight edge. A layer whose simplified islands (the walls' input)
match those of the layer it is compared with, island for island, with the same holes and
outlines within REPEAT_MM of each other (Hausdorff distance), takes that layer's walls, and
the stages after it see the very same region objects: `unique_calls` runs an elementwise call
once per distinct input, and the overlays skip a region met with itself.

Each layer is compared with the source of the layer below it (the first layer of its run), not
with the layer below itself, so a slow taper never drifts: every layer of a run is within
REPEAT_MM of the run's first layer. REPEAT_MM is the G-code's resolution (3 decimals) and a
tenth of the 0.01 mm the walls are simplified to anyway.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np
import shapely

REPEAT_MM = 1e-3


def repeated_layers(islands: np.ndarray, island_layer: np.ndarray, n_layers: int,
                    tolerance: float = REPEAT_MM) -> np.ndarray:
    """Per layer, the layer whose islands it repeats (itself when it repeats none).

    `islands` are the layers' polygons in layer order (`island_layer` ascending)."""
    source = np.arange(n_layers)
    if n_layers < 2 or len(islands) == 0:
        return source
    starts = np.searchsorted(island_layer, np.arange(n_layers + 1))
    counts = np.diff(starts)
    rings = shapely.get_num_interior_rings(islands)
    # a cheap vectorised first pass: only a layer alike to the one below can repeat its run,
    # with as many islands, each of about the area of the one below (outlines within the
    # tolerance differ in area by at most tolerance x perimeter)
    alike = np.zeros(n_layers, dtype=bool)
    alike[1:] = (counts[1:] == counts[:-1]) & (counts[1:] > 0)
    layer = np.repeat(np.arange(n_layers), counts)
    at = np.flatnonzero(alike[layer])  # islands of such layers, and the same island below
    below = at - counts[layer[at]]
    area, length = shapely.area(islands), shapely.length(islands)
    near = (np.abs(area[at] - area[below])
            <= tolerance * np.maximum(length[at], length[below]) + np.pi * tolerance ** 2)
    alike[layer[at[~near]]] = False
    for i in np.flatnonzero(alike):
        s = source[i - 1]
        a, b = islands[starts[i]:starts[i + 1]], islands[starts[s]:starts[s + 1]]
        if (rings[starts[i]:starts[i + 1]] == rings[starts[s]:starts[s + 1]]).all() and \
                (shapely.hausdorff_distance(a, b) <= tolerance).all():
            source[i] = s
    return source


def unique_calls(fn: Callable[..., np.ndarray], *arrays: np.ndarray, **kwargs) -> np.ndarray:
    """fn(*arrays, **kwargs) for a function elementwise in its array arguments, called once
    per distinct row (objects by identity, numbers by value) and spread back: repeated layers
    hold the same region objects. Returns an array, or a list when fn returns one."""
    n = len(arrays[0])
    arrays = tuple(np.asarray(a, dtype=object) if isinstance(a, list) else a for a in arrays)
    objects = [a for a in arrays if a.dtype == object]
    if any(len(set(map(id, a))) == n for a in objects):
        return fn(*arrays, **kwargs)  # one array of distinct objects: every row is distinct
    keys = [a if a.dtype == object else a.tolist() for a in arrays]
    seen: dict[tuple, int] = {}
    first: list[int] = []
    rank = np.empty(n, dtype=np.int64)
    for i in range(n):
        key = tuple(id(k[i]) if a.dtype == object else k[i] for a, k in zip(arrays, keys))
        r = seen.setdefault(key, len(first))
        if r == len(first):
            first.append(i)
        rank[i] = r
    if len(first) == n:
        return fn(*arrays, **kwargs)
    out = fn(*(a[first] for a in arrays), **kwargs)
    if isinstance(out, np.ndarray):
        return out[rank]
    return [out[k] for k in rank]


def same_objects(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Elementwise `a[i] is b[i]` of two object arrays."""
    return np.fromiter(map(id, a), np.int64, len(a)) == np.fromiter(map(id, b), np.int64, len(b))
