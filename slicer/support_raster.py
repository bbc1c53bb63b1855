"""Support planned on a raster: every layer's masks as bits, the layers packed 8 to a byte.

Support is a means, not an exact output: it needs to stand under each overhang, keep its gap to
the part, and come off. Planned with polygons it costs GEOS most where it is least useful (the
columns under a gentle slope nearly coincide layer after layer, long slivers with thousands of
holes, and every overlay with them is GEOS's worst case). On a grid of square pixels (PIXEL_MM,
well under the xy gap and a line width) each step is a bitwise operation on all the layers at
once: a pixel is in a region when its centre is. A Stack is a (bytes, rows, cols) uint8 array;
bit b of byte k of pixel (r, c) is layer 8k + b (numpy's little bit order).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

# mm per pixel: under a third of a line width and half the xy gap
PIXEL_MM = 0.125
# pixels of one stack at most (memory on a Raspberry Pi): coarser pixels beyond it
MAX_PIXELS = 60_000_000


@dataclass(frozen=True)
class Grid:
    """Pixel (r, c) is the square of side `pixel` whose centre is (x0 + c p, y0 + r p)."""

    x0: float
    y0: float
    pixel: float
    rows: int
    cols: int
    layers: int

    @property
    def nbytes(self) -> int:
        return (self.layers + 7) // 8

    def empty(self) -> np.ndarray:
        return np.zeros((self.nbytes, self.rows, self.cols), dtype=np.uint8)


def grid_around(bounds: np.ndarray, margin: float, layers: int) -> Grid:
    """A grid over the box of `bounds` ((N, 4) xmin, ymin, xmax, ymax) grown by `margin`."""
    x0, y0 = np.nanmin(bounds[:, 0]) - margin, np.nanmin(bounds[:, 1]) - margin
    x1, y1 = np.nanmax(bounds[:, 2]) + margin, np.nanmax(bounds[:, 3]) + margin
    pixel = max(PIXEL_MM, math.sqrt((x1 - x0) * (y1 - y0) * layers / MAX_PIXELS))
    return Grid(float(x0), float(y0), pixel, int(math.ceil((y1 - y0) / pixel)) + 1,
                int(math.ceil((x1 - x0) / pixel)) + 1, layers)


def rasterize(geoms: np.ndarray, grid: Grid, at: np.ndarray | None = None) -> np.ndarray:
    """The Stack of the pixels whose centres lie inside `geoms` (one geometry per layer, or
    per layer `at`), even-odd: each edge toggles the pixels of the rows it crosses from the
    crossing rightwards, all layers at once."""
    out = grid.empty()
    layer_of = np.arange(len(geoms)) if at is None else np.asarray(at)
    polys, geom = shapely.get_parts(geoms, return_index=True)
    is_poly = shapely.get_type_id(polys) == 3
    polys, geom = polys[is_poly], geom[is_poly]
    if len(polys) == 0:
        return out
    rings, poly = shapely.get_rings(polys, return_index=True)
    xy, ring = shapely.get_coordinates(rings, return_index=True)
    layer = layer_of[geom[poly[ring]]]
    u = (xy[:, 0] - grid.x0) / grid.pixel
    v = (xy[:, 1] - grid.y0) / grid.pixel
    e = np.flatnonzero(ring[1:] == ring[:-1])  # rings repeat their first point at the end
    va, vb = v[e], v[e + 1]
    lo = np.clip(np.ceil(np.minimum(va, vb)), 0, grid.rows).astype(np.int64)
    hi = np.clip(np.ceil(np.maximum(va, vb)), 0, grid.rows).astype(np.int64)
    counts = hi - lo
    edge = np.repeat(np.arange(len(e)), counts)
    if len(edge) == 0:
        return out
    row = np.repeat(lo, counts) + (np.arange(len(edge)) - np.repeat(np.cumsum(counts) - counts,
                                                                    counts))
    ea = e[edge]
    t = (row - v[ea]) / (v[ea + 1] - v[ea])
    col = np.clip(np.ceil(u[ea] + t * (u[ea + 1] - u[ea])), 0, grid.cols).astype(np.int64)
    lay = layer[ea]
    # one toggle per (row, col, layer): two at one place cancel
    key = ((lay >> 3) * grid.rows + row) * (grid.cols + 1) + col
    key = key * 8 + (lay & 7)
    key = np.sort(key)
    first = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    odd = np.diff(np.r_[first, len(key)]) % 2 == 1
    key = key[first[odd]]
    byte, bit = np.divmod(key, 8)
    value = (1 << bit).astype(np.uint8)
    starts = np.flatnonzero(np.r_[True, byte[1:] != byte[:-1]])
    toggles = np.zeros((grid.nbytes * grid.rows * (grid.cols + 1)), dtype=np.uint8)
    toggles[byte[starts]] = np.bitwise_or.reduceat(value, starts)
    toggles = toggles.reshape(grid.nbytes, grid.rows, grid.cols + 1)
    return np.bitwise_xor.accumulate(toggles, axis=2)[:, :, :grid.cols]


def layer_mask(grid: Grid) -> np.ndarray:
    """The bytes of one pixel with every layer's bit set (the padding bits clear)."""
    bits = np.zeros(grid.nbytes * 8, dtype=bool)
    bits[:grid.layers] = True
    return np.packbits(bits, bitorder="little")[:, None, None]


def layer_bits(keep: np.ndarray, grid: Grid) -> np.ndarray:
    """The (bytes, 1, 1) mask of the layers where `keep` (bool per layer) is true."""
    bits = np.zeros(grid.nbytes * 8, dtype=bool)
    bits[:grid.layers] = keep
    return np.packbits(bits, bitorder="little")[:, None, None]


def layer_counts(stack: np.ndarray, grid: Grid) -> np.ndarray:
    """The pixels set on each layer."""
    out = np.zeros(grid.nbytes * 8)
    for bit in range(8):
        out[bit::8] = np.count_nonzero(stack & np.uint8(1 << bit), axis=(1, 2))
    return out[:grid.layers]


def unpacked(stack: np.ndarray, grid: Grid) -> np.ndarray:
    """(layers, rows, cols) bool."""
    out = np.empty((stack.shape[0], 8) + stack.shape[1:], dtype=np.uint8)
    for bit in range(8):
        np.bitwise_and(stack >> bit, 1, out=out[:, bit])
    return out.reshape((-1,) + stack.shape[1:])[:grid.layers].view(bool)


def packed(masks: np.ndarray) -> np.ndarray:
    """The Stack of (layers, rows, cols) bool masks."""
    n = len(masks)
    bits = masks.view(np.uint8)
    out = np.zeros(((n + 7) // 8,) + masks.shape[1:], dtype=np.uint8)
    for bit in range(8):
        plane = bits[bit::8]
        out[:len(plane)] |= plane << bit
    return out


def _spread(stack: np.ndarray, reach: int, axis: int) -> np.ndarray:
    """OR of `stack` shifted by -reach..reach pixels along `axis` (1 rows, 2 cols), by
    doubling: the OR over a window of w, then of 2w, from two of w."""
    if reach <= 0:
        return stack
    size = 2 * reach + 1
    n = stack.shape[axis]
    pad = [(0, 0)] * stack.ndim
    pad[axis] = (reach, reach)
    run = np.pad(stack, pad)  # run[i] will be the OR of the input's [i - reach, i - reach + w)
    width = 1
    while width < size:
        step = min(width, size - width)
        head = [slice(None)] * stack.ndim
        tail = [slice(None)] * stack.ndim
        head[axis] = slice(0, run.shape[axis] - step)
        tail[axis] = slice(step, None)
        run = run[tuple(head)] | run[tuple(tail)]
        width += step
    keep = [slice(None)] * stack.ndim
    keep[axis] = slice(0, n)
    return run[tuple(keep)]


def grown(stack: np.ndarray, radius_px: float) -> np.ndarray:
    """Every layer dilated by a disc of `radius_px` pixels: the union of the boxes
    (a, h) with a = floor(sqrt(r^2 - h^2)), which is the digital disc."""
    if radius_px < 1:
        return stack
    out = None
    r = int(math.floor(radius_px))
    half = {}
    for h in range(r + 1):
        half[int(math.floor(math.sqrt(radius_px ** 2 - h ** 2)))] = h  # widest a: tallest h
    across = {}
    for a, h in sorted(half.items()):
        if a not in across:
            across[a] = _spread(stack, a, 2)
        box = _spread(across[a], h, 1)
        out = box if out is None else out | box
    return out


def shrunk(stack: np.ndarray, radius_px: float, grid: Grid) -> np.ndarray:
    """Every layer eroded by a disc of `radius_px` pixels (outside the grid is empty)."""
    full = layer_mask(grid)
    return ~grown(~stack & full, radius_px) & full


def layers_shifted(stack: np.ndarray, k: int, grid: Grid) -> np.ndarray:
    """Layer j of the result is layer j + k of `stack` (|k| < 8; empty past the ends): the
    bits move within each byte and carry across to the next."""
    if k == 0:
        return stack
    assert abs(k) < 8
    if k > 0:  # (uint8 shifts drop the bits pushed out)
        out = stack >> k
        out[:-1] |= stack[1:] << (8 - k)
    else:
        out = stack << -k
        out[1:] |= stack[:-1] >> (8 + k)
    return out & layer_mask(grid)
