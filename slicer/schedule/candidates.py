"""The optimal strategy's graph: its candidate boundaries and allowed layers.

Nodes are candidate boundaries, per portion between feature heights (so every flat face and
region limit stays on a boundary): a grid of th_min / GRID steps from the portion's bottom, the
equal splits of the portion into the fewest th_max layers and one more, and any reference
boundaries given (the paper's schedule: so the optimum over the candidates is never worse than
it). An edge is an allowed layer: inside one portion, thickness within the portion's [th_min,
th_max] (to SLACK), passing the tolerance regions' criteria there as the paper checks them, under
the cusp target if one is set; a fixed first layer is the only edge out of the bed.
"""
from __future__ import annotations

import math

import numpy as np

from slicer.layers import Layer
from slicer.schedule.adaptive import SLACK, SLOPE_EPS, TOL, Portion, failure_cause
from slicer.schedule.probe import Probes

GRID = 2  # candidate boundaries every th_min / GRID
SAME = 1e-7  # mm: candidates closer than this are one
FEW = 4  # portions up to which the candidates are made portion by portion


def candidates(portions: list[Portion], extra: list[float]
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sorted candidate heights, each one's portion (the top node: -1), and per portion the
    index of its top node.

    Every portion's candidates at once (the same floats as portion by portion: per portion
    its grid step x k, its length x k / n for the two splits, the extra heights minus its
    bottom; sorted, trimmed, put on its bottom, de-duplicated): a loop of ~15 numpy calls per
    portion was most of this on parts with many flat faces (3DBenchy: 36 portions)."""
    extra = np.sort(np.asarray(extra, dtype=float))
    if len(portions) <= FEW:
        return _candidates_each(portions, extra)
    count = len(portions)
    lo = np.array([p.lo for p in portions])
    free = np.array([not p.fixed for p in portions])
    length = [p.hi - p.lo for p in portions]
    step = [p.limits.th_min / GRID for p in portions]
    grid = [int(math.floor(w / h + TOL)) if f else 0 for w, h, f in zip(length, step, free)]
    n0 = [max(1, int(math.ceil(w / p.limits.th_max - TOL))) if f else 1
          for w, p, f in zip(length, portions, free)]
    length, step = np.array(length), np.array(step)
    n0 = np.array(n0)
    grid = np.array(grid)
    # the extra heights strictly inside each free portion
    first = np.searchsorted(extra, lo, side="right")
    last = np.searchsorted(extra, np.array([p.hi for p in portions]), side="left")
    inside = np.where(free, np.maximum(last - first, 0), 0)
    owner_g, k_g = _ragged(grid, 1)
    owner_a, k_a = _ragged(np.where(free, n0 - 1, 0), 1)  # n0 layers' splits: k / n0
    owner_b, k_b = _ragged(np.where(free, n0, 0), 1)  # n0 + 1 layers' splits
    owner_x, k_x = _ragged(inside, 0)
    values = np.concatenate((step[owner_g] * k_g, length[owner_a] * k_a / n0[owner_a],
                             length[owner_b] * k_b / (n0[owner_b] + 1),
                             extra[first[owner_x] + k_x] - lo[owner_x]))
    owner = np.concatenate((owner_g, owner_a, owner_b, owner_x))
    keep = (values > SAME) & (values < length[owner] - SAME)
    owner = owner[keep]
    values = values[keep] + lo[owner]  # inside (lo, hi) of its portion: sorted by portion too
    order = np.argsort(values, kind="stable")
    values, owner = values[order], owner[order]
    if len(values):
        distinct = np.concatenate(([True], (np.diff(values) > SAME) | (np.diff(owner) != 0)))
        values, owner = values[distinct], owner[distinct]
    inner = np.bincount(owner, minlength=count)
    ends = np.cumsum(inner + 1)  # the next portion's first node is this one's top
    z = np.empty(ends[-1] + 1)
    z[ends - inner - 1] = lo
    z[(ends - inner)[owner] + np.arange(len(owner)) - (np.cumsum(inner) - inner)[owner]] = values
    z[-1] = portions[-1].hi
    owners = np.append(np.repeat(np.arange(count), inner + 1), -1)
    return z, owners, ends


def _candidates_each(portions: list[Portion], extra: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`candidates` portion by portion (~15 numpy calls each: the cheaper way for few)."""
    zs, owners, ends = [], [], []
    count = 0
    for k, p in enumerate(portions):
        if p.fixed:
            inner = np.zeros(0)
        else:
            lim = p.limits
            length = p.hi - p.lo
            step = lim.th_min / GRID
            grid = step * np.arange(1, int(np.floor(length / step + TOL)) + 1)
            n0 = max(1, int(np.ceil(length / lim.th_max - TOL)))
            splits = np.concatenate([length * np.arange(1, n) / n for n in (n0, n0 + 1)])
            inside = extra[(extra > p.lo) & (extra < p.hi)] - p.lo
            inner = np.sort(np.concatenate([grid, splits, inside]))
            inner = inner[(inner > SAME) & (inner < length - SAME)] + p.lo
            if len(inner):
                inner = inner[np.concatenate(([True], np.diff(inner) > SAME))]
        zs.append(np.concatenate([[p.lo], inner]))
        owners.append(np.full(len(inner) + 1, k))
        count += len(inner) + 1
        ends.append(count)  # the next portion's first node is this one's top
    zs.append([portions[-1].hi])
    owners.append([-1])
    return np.concatenate(zs), np.concatenate(owners).astype(int), np.array(ends)


def _ragged(counts: np.ndarray, start: int) -> tuple[np.ndarray, np.ndarray]:
    """For runs of `counts[k]` items: each item's run k and its index in it, from `start`."""
    total = int(counts.sum())
    owner = np.repeat(np.arange(len(counts)), counts)
    return owner, np.arange(total) - (np.cumsum(counts) - counts)[owner] + start


def edges(portions: list[Portion], z: np.ndarray, owner: np.ndarray, ends: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray]:
    """Every (i, j) layer of allowed thickness inside one portion, sorted by i then j."""
    nodes = np.flatnonzero(owner >= 0)
    p = owner[nodes]
    th_min = np.array([q.limits.th_min for q in portions])[p]
    th_max = np.array([q.limits.th_max for q in portions])[p]
    fixed = np.array([q.fixed is not None for q in portions])[p]
    zi = z[nodes]
    first = np.searchsorted(z, zi + th_min * (1 - TOL) - SLACK, side="left")
    last = np.minimum(np.searchsorted(z, zi + th_max * (1 + TOL) + SLACK, side="right"),
                      ends[p] + 1)
    first = np.where(fixed, ends[p], first)  # a fixed layer spans its portion
    last = np.where(fixed, ends[p] + 1, last)
    counts = np.maximum(last - first, 0)
    i = np.repeat(nodes, counts)
    j = np.repeat(first, counts) + np.arange(len(i)) - np.repeat(np.cumsum(counts) - counts,
                                                                 counts)
    return i, j


def with_reference(z: np.ndarray, i: np.ndarray, j: np.ndarray, reference: list[Layer]
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The reference schedule's layers as edges too (so it stays a feasible path), and which
    edges they are."""
    n = len(z)
    if not len(reference):
        return i, j, np.zeros(len(i), dtype=bool)
    bottoms = np.array([layer.bottom for layer in reference])
    tops = np.array([layer.top for layer in reference])
    b = np.clip(np.searchsorted(z, bottoms - SAME), 0, n - 1)
    t = np.clip(np.searchsorted(z, tops - SAME), 0, n - 1)
    ok = (np.abs(z[b] - bottoms) <= SAME) & (np.abs(z[t] - tops) <= SAME) & (t > b)
    ref_keys = np.sort(b[ok] * n + t[ok])
    generated = i * n + j  # sorted by i, then j: strictly increasing
    at = np.minimum(np.searchsorted(generated, ref_keys), max(len(generated) - 1, 0))
    if len(generated) and np.array_equal(generated[at], ref_keys):
        # every reference layer is a generated one (the usual case: its boundaries are
        # candidates and its thickness is allowed): flag them, no merge
        is_ref = np.zeros(len(i), dtype=bool)
        is_ref[at] = True
        return i, j, is_ref
    keys = np.concatenate([generated, ref_keys])
    order = np.argsort(keys, kind="stable")
    keys, is_ref = keys[order], order >= len(i)
    first = np.concatenate(([True], np.diff(keys) > 0))
    # a duplicate key is a generated edge followed by the same reference edge
    is_ref = np.logical_or.reduceat(is_ref, np.flatnonzero(first))
    keys = keys[first]
    return keys // n, keys % n, is_ref


def allowed(portions: list[Portion], probes: Probes, z: np.ndarray, owner: np.ndarray,
             i: np.ndarray, j: np.ndarray, max_cusp: float | None
             ) -> tuple[np.ndarray, np.ndarray]:
    """Edges that pass the regions' criteria, and the cusp target. A layer that cannot be
    halved without going under th_min passes both, as the paper keeps a failing layer it
    cannot halve; a fixed first layer always does."""
    p = owner[i]
    bottom, top = z[i], z[j]
    th_min = np.array([q.limits.th_min for q in portions])[p]
    fixed = np.array([q.fixed is not None for q in portions])[p]
    free = fixed | (top - bottom < 2 * th_min * (1 - TOL))
    in_regions = np.ones(len(i), dtype=bool)
    regional = [q._replace(limits=q.limits._replace(criteria=tuple(
        c for c in q.limits.criteria if c.region is not None))) for q in portions]
    if any(q.limits.criteria for q in regional):
        in_regions = failure_cause(regional, probes, bottom, top, p) == ""
    under_cusp = np.ones(len(i), dtype=bool)
    if max_cusp is not None:
        slope = probes[None].max_slope(bottom + SLOPE_EPS, top - SLOPE_EPS)
        under_cusp = (top - bottom) * slope <= max_cusp * (1 + TOL)
    return in_regions | free, under_cusp | free
