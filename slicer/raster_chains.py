"""Raster chains: the segments of a raster set (infill, skin, bridge or support lines) grouped
into back-and-forth chains, for every set of the job in one pass.

A chain is the k-th segment of consecutive scan lines where they overlap along the line; the
toolpath (slicer/toolpath.py `order_raster`) prints each chain back and forth and visits the
chains nearest entry first. Only that visiting order depends on where the nozzle is, so the
chains of all layers are found here at once, before the toolpath's walk from layer to layer:
a few whole-job numpy passes instead of some thirty small calls per set. The two projections
onto each set's scan direction stay one matmul per set, the very call a set on its own makes,
so the numbers (and the G-code) are the same to the bit.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

SAME_LINE = 1e-3  # mm; raster segments this close in offset lie on one scan line


@dataclass(frozen=True)
class Chains:
    """One raster set's chains."""

    segs: np.ndarray  # (M, 2, 2) the segments, each pointing along the scan direction
    seq: np.ndarray  # segment indices in chain order, each chain in scan-line order
    bounds: np.ndarray  # chain i is seq[bounds[i]:bounds[i + 1]]
    # (C, 4, 2) entry and exit point of each chain for its 4 ways of printing it: option 0/1
    # in scan-line order, first segment printed from its end 0/1; option 2/3 in reverse
    # order, last segment printed from its end 0/1 (segments alternate direction)
    entries: np.ndarray
    exits: np.ndarray


def raster_chains(sets: Sequence[np.ndarray]) -> list[Chains | None]:
    """The chains of each (M, 2, 2) segment set (None for an empty one)."""
    arrays = [np.asarray(s, dtype=float).reshape(-1, 2, 2) for s in sets]
    full = [i for i, a in enumerate(arrays) if len(a)]
    out: list[Chains | None] = [None] * len(arrays)
    if not full:
        return out
    sizes = np.array([len(arrays[i]) for i in full])
    start = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    segs, seq, bounds = _chains(np.concatenate([arrays[i] for i in full]), sizes, start)
    entries, exits = _chain_ends(segs, seq, bounds)
    # the sets lie one after another in seq, and a chain never spans two
    first_chain = np.searchsorted(bounds, start)
    last_chain = np.searchsorted(bounds, start + sizes)
    for k, i in enumerate(full):
        a, b = int(start[k]), int(start[k] + sizes[k])
        c0, c1 = int(first_chain[k]), int(last_chain[k])
        out[i] = Chains(segs[a:b], seq[a:b] - a, bounds[c0:c1 + 1] - a, entries[c0:c1],
                        exits[c0:c1])
    return out


def _chains(segs: np.ndarray, sizes: np.ndarray, start: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every set's segments pointing along its scan direction, all segment indices in chain
    order (set by set) and where each chain starts in that order (plus a final entry)."""
    n_sets = len(sizes)
    group = np.repeat(np.arange(n_sets), sizes)
    d = segs[:, 1] - segs[:, 0]
    length = np.hypot(d[:, 0], d[:, 1])
    longest = np.maximum.reduceat(length, start)
    hits = np.flatnonzero(length == longest[group])
    first_hit = np.ones(len(hits), bool)
    np.not_equal(group[hits[1:]], group[hits[:-1]], out=first_hit[1:])
    # each set's scan direction: its first longest segment's (np.argmax)
    u = d[hits[first_hit]] / np.maximum(longest, 1e-12)[:, None]
    normal = np.column_stack([-u[:, 1], u[:, 0]])
    ends = [(int(a), int(a + n)) for a, n in zip(start, sizes)]
    along = np.concatenate([segs[a:b] @ u[k] for k, (a, b) in enumerate(ends)])
    backwards = along[:, 0] > along[:, 1]
    segs = np.where(backwards[:, None, None], segs[:, ::-1], segs)
    low_end = np.minimum(along[:, 0], along[:, 1])
    high_end = np.maximum(along[:, 0], along[:, 1])
    middle = 0.5 * (segs[:, 0] + segs[:, 1])
    offset = np.concatenate([middle[a:b] @ normal[k] for k, (a, b) in enumerate(ends)])

    by_line = np.lexsort((low_end, offset, group))
    line_offset, line_group = offset[by_line], group[by_line]
    new_line = ((np.diff(line_offset) > SAME_LINE)
                | (line_group[1:] != line_group[:-1]))  # a set's first segment starts a line
    line = np.concatenate([[0], np.cumsum(new_line)])
    line_first = np.concatenate([[0], np.flatnonzero(new_line) + 1])
    column = np.arange(len(segs)) - line_first[line]
    spacing = _usual_gaps(line_offset[line_first], line_group[line_first], n_sets)

    by_chain = np.lexsort((line, column, group[by_line]))
    seq = by_line[by_chain]
    ln, col, lo, hi, off, grp = (line[by_chain], column[by_chain], low_end[seq],
                                 high_end[seq], offset[seq], group[seq])
    cut = ((col[1:] != col[:-1]) | (ln[1:] != ln[:-1] + 1) | (lo[1:] > hi[:-1])
           | (hi[1:] < lo[:-1]) | (off[1:] - off[:-1] > 2 * spacing[grp[1:]] + SAME_LINE)
           | (grp[1:] != grp[:-1]))
    return segs, seq, np.concatenate([[0], np.flatnonzero(cut) + 1, [len(seq)]])


def _usual_gaps(first_offsets: np.ndarray, line_group: np.ndarray, n_sets: int) -> np.ndarray:
    """Each set's usual line spacing: the upper median of the gaps between its consecutive
    scan lines (0 for a set of one line)."""
    same = line_group[1:] == line_group[:-1]
    gaps = np.diff(first_offsets)[same]
    gap_group = line_group[1:][same]
    ranked = gaps[np.lexsort((gaps, gap_group))]
    counts = np.bincount(gap_group, minlength=n_sets)
    at = np.cumsum(counts) - counts + counts // 2
    return np.where(counts > 0, ranked[np.minimum(at, max(len(ranked) - 1, 0))]
                    if len(ranked) else 0.0, 0.0)


def _chain_ends(segs: np.ndarray, seq: np.ndarray, bounds: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Entry and exit point of each chain for its 4 ways of printing it (see `Chains`)."""
    first = seq[bounds[:-1]]
    last = seq[bounds[1:] - 1]
    even = (np.diff(bounds) % 2 == 0)[:, None]  # the final segment runs backwards
    entries = np.stack([segs[first, 0], segs[first, 1], segs[last, 0], segs[last, 1]], axis=1)
    # a segment entered at end j leaves at end 1 - j; with an even count the final one flips
    exits = np.stack([np.where(even, segs[last, 0], segs[last, 1]),
                      np.where(even, segs[last, 1], segs[last, 0]),
                      np.where(even, segs[first, 0], segs[first, 1]),
                      np.where(even, segs[first, 1], segs[first, 0])], axis=1)
    return entries, exits
