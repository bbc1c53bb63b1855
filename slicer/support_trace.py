"""The polygons of raster masks (slicer/support_raster.py), all layers at once: the pixels'
boundary edges, directed with the region on their left and merged along straight runs, are
chained into rings (at a corner where two regions touch diagonally the ring turns left, so
pixels that share only a corner are separate, as 4-connected regions are), the staircases are
simplified away, and each hole goes to the smallest outline of its layer around it."""
from __future__ import annotations

import numpy as np
import shapely

from slicer.support_geometry import empty_regions
from slicer.support_raster import Grid

# directions of a boundary edge: +x, +y, -x, -y (the region on the left)
_STEP = np.array([[1, 0], [0, 1], [-1, 0], [0, -1]])
# per byte value: how many bits are set, and where its run of their positions starts in _BITS
_BIT_COUNT = np.array([bin(v).count("1") for v in range(256)])
_BITS = np.array([b for v in range(256) for b in range(8) if v >> b & 1], dtype=np.int64)
_FIRST_BIT = np.r_[0, np.cumsum(_BIT_COUNT)[:-1]]


def traced(stack: np.ndarray, grid: Grid, simplify_px: float = 0.75) -> np.ndarray:
    """Per layer the MultiPolygon of the pixel squares of a Stack, simplified by `simplify_px`
    pixels."""
    n = grid.layers
    out = empty_regions(n)
    # only the box of what is set, and the bytes of layers with something, are scanned
    planes = np.flatnonzero(stack.reshape(len(stack), -1).any(axis=1))
    if len(planes) == 0:
        return out
    k0, k1 = planes[0], planes[-1] + 1
    seen = np.bitwise_or.reduce(stack[k0:k1], axis=0)
    rows, cols = np.flatnonzero(seen.any(axis=1)), np.flatnonzero(seen.any(axis=0))
    start, direction, length = _runs(stack[k0:k1, rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1])
    start += np.array([8 * k0, rows[0], cols[0]])
    nxt = _successors(start, direction, length, (n, grid.rows, grid.cols))
    ring, order = _rings(nxt)
    start, ring = start[order], ring[order]
    layer = start[:, 0]
    # corner (X, Y) of the padded grid is at x0 + (X - 1.5) p
    xy = np.stack([grid.x0 + (start[:, 2] - 1.5) * grid.pixel,
                   grid.y0 + (start[:, 1] - 1.5) * grid.pixel], axis=1)
    rings = shapely.linearrings(xy, indices=ring)
    ring_layer = layer[np.r_[0, np.flatnonzero(ring[1:] != ring[:-1]) + 1]]
    polys = shapely.polygons(rings)
    signed = _signed_areas(xy, ring)
    outer = signed > 0
    shells, shell_layer = polys[outer], ring_layer[outer]
    holes, hole_layer = rings[~outer], ring_layer[~outer]
    owner = _owners(shells, shell_layer, holes, hole_layer, xy, ring, ~outer)
    holes = holes[owner >= 0]
    owner = owner[owner >= 0]
    order = np.argsort(np.r_[np.arange(len(shells)), owner], kind="stable")
    parts = np.r_[shapely.get_exterior_ring(shells), holes][order]
    built = shapely.polygons(parts, indices=np.r_[np.arange(len(shells)), owner][order])
    fast = shapely.simplify(built, simplify_px * grid.pixel, preserve_topology=False)
    bad = ~shapely.is_valid(fast)
    if bad.any():  # a ring simplified across itself: those the careful way
        fast[bad] = shapely.simplify(built[bad], simplify_px * grid.pixel)
    built = fast
    if len(built) == 0:
        return out
    return shapely.multipolygons(built, indices=shell_layer, out=out)


def _runs(stack: np.ndarray):
    """Boundary edges merged along straight runs: each run's start corner (layer, Y, X) in the
    padded grid (pixel (r, c) is the square [c + 1, c + 2] x [r + 1, r + 2]), direction and
    length in pixels."""
    pad = np.pad(stack, ((0, 0), (1, 1), (1, 1)))
    starts, dirs, lengths = [], [], []
    # horizontal edges at y = k + 1 between padded rows k and k + 1
    layer, k, c, inside = _edges(pad, pad[:, 1:, :] ^ pad[:, :-1, :], 1)
    for sign, sel in ((0, inside), (2, ~inside)):  # the region above: the edge runs +x
        ll, yy, xx = _sorted(layer[sel], k[sel] + 1, c[sel])
        s, d = _merged(ll, yy, xx)
        x = xx[s] if sign == 0 else xx[s] + d  # -x runs start at their right end
        starts.append(np.stack([ll[s], yy[s], x], axis=1))
        dirs.append(np.full(len(s), sign))
        lengths.append(d)
    # vertical edges at x = k + 1 between padded columns k and k + 1
    layer, r, k, inside = _edges(pad, pad[:, :, 1:] ^ pad[:, :, :-1], 2)
    for sign, sel in ((3, inside), (1, ~inside)):  # the region on the right: the edge runs -y
        ll, xx, yy = _sorted(layer[sel], k[sel] + 1, r[sel])
        s, d = _merged(ll, xx, yy)
        y = yy[s] if sign == 1 else yy[s] + d
        starts.append(np.stack([ll[s], y, xx[s]], axis=1))
        dirs.append(np.full(len(s), sign))
        lengths.append(d)
    return np.concatenate(starts), np.concatenate(dirs), np.concatenate(lengths)


def _edges(pad: np.ndarray, diff: np.ndarray, axis: int):
    """The set bits of a packed difference along `axis`: (layer, row, col, whether the pixel
    after the edge is inside)."""
    at = np.flatnonzero(diff)
    value = diff.ravel()[at]
    count = _BIT_COUNT[value]
    byte = np.repeat(np.arange(len(at)), count)
    within = np.arange(len(byte)) - np.repeat(np.cumsum(count) - count, count)
    bit = _BITS[_FIRST_BIT[value[byte]] + within]
    at = at[byte]
    _, rows, cols = diff.shape
    kb, rest = np.divmod(at, rows * cols)
    r, c = np.divmod(rest, cols)
    after = pad.ravel()[(kb * pad.shape[1] + r + (axis == 1)) * pad.shape[2] + c + (axis == 2)]
    return kb * 8 + bit, r, c, ((after >> bit) & 1).astype(bool)


def _sorted(layer, line, pos):
    order = np.lexsort((pos, line, layer))
    return layer[order], line[order], pos[order]


def _merged(layer, line, pos):
    """Runs of consecutive `pos` on one (layer, line), the input sorted by them: the index of
    each run's first edge and the run's length."""
    if len(pos) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    brk = np.r_[True, (layer[1:] != layer[:-1]) | (line[1:] != line[:-1])
                | (pos[1:] != pos[:-1] + 1)]
    first = np.flatnonzero(brk)
    length = np.diff(np.r_[first, len(pos)])
    return first, length


def _successors(start, direction, length, shape):
    """For each run the run that starts where it ends; at a corner with two (regions touching
    diagonally) the one turning left."""
    _, rows, cols = shape
    span = (rows + 3) * (cols + 3)
    key = start[:, 0] * span + start[:, 1] * (cols + 3) + start[:, 2]
    end = start[:, 1:] + _STEP[direction][:, ::-1] * length[:, None]
    end_key = start[:, 0] * span + end[:, 0] * (cols + 3) + end[:, 1]
    order = np.lexsort((direction, key))
    sorted_key = key[order]
    lo = np.searchsorted(sorted_key, end_key, "left")
    hi = np.searchsorted(sorted_key, end_key, "right")
    nxt = order[np.minimum(lo, len(order) - 1)]
    two = np.flatnonzero(hi - lo == 2)
    if len(two):
        other = order[lo[two] + 1]
        left = (direction[two] + 1) % 4
        nxt[two] = np.where(direction[other] == left, other, nxt[two])
    return nxt


def _rings(nxt: np.ndarray):
    """The cycles of the permutation `nxt`: each element's ring number and the elements in
    ring order."""
    n = len(nxt)
    low = np.arange(n)
    jump = nxt.copy()
    steps = 1
    while steps < n:  # low: the smallest index on each cycle (done once nothing changes)
        lower = np.minimum(low, low[jump])
        if (lower == low).all():
            break
        low, jump = lower, jump[jump]
        steps *= 2
    # distance from the cycle's smallest element, by doubling along a path that ends there
    link = np.where(nxt == low, -1, nxt)  # the last element links to nothing
    rank = np.where(link >= 0, 1, 0)
    jump = link.copy()
    while (jump >= 0).any():
        on = jump >= 0
        rank[on] += rank[jump[on]]
        jump[on] = jump[jump[on]]
    _, ring = np.unique(low, return_inverse=True)
    return ring, np.lexsort((-rank, ring))


def _signed_areas(xy: np.ndarray, ring: np.ndarray) -> np.ndarray:
    """Shoelace area of each ring (its points consecutive, not closed), positive
    counter-clockwise."""
    first = np.r_[0, np.flatnonzero(ring[1:] != ring[:-1]) + 1]
    following = np.arange(1, len(xy) + 1)
    last = np.r_[first[1:], len(xy)] - 1
    following[last] = first
    cross = xy[:, 0] * xy[following, 1] - xy[following, 0] * xy[:, 1]
    return 0.5 * np.add.reduceat(cross, first)


def _owners(shells, shell_layer, holes, hole_layer, xy, ring, is_hole_ring):
    """For each hole the smallest shell of its layer around a point just inside the region
    beside it."""
    if len(holes) == 0:
        return np.zeros(0, dtype=np.int64)
    first = np.r_[0, np.flatnonzero(ring[1:] != ring[:-1]) + 1][is_hole_ring]
    # a hole runs clockwise with the region on its left: a point a hair left of its first edge
    a, b = xy[first], xy[first + 1]
    mid = 0.5 * (a + b)
    d = b - a
    d /= np.linalg.norm(d, axis=1)[:, None]
    probe = mid + 1e-3 * np.stack([-d[:, 1], d[:, 0]], axis=1)
    tree = shapely.STRtree(shells)
    point, shell = tree.query(shapely.points(probe), predicate="within")
    same = shell_layer[shell] == hole_layer[point]
    point, shell = point[same], shell[same]
    size = shapely.area(shells)[shell]
    order = np.lexsort((size, point))
    point, shell = point[order], shell[order]
    firsts = np.r_[True, point[1:] != point[:-1]]
    owner = np.full(len(holes), -1)
    owner[point[firsts]] = shell[firsts]
    return owner
