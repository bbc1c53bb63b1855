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

import numpy as np

from slicer.layers import Layer
from slicer.schedule.adaptive import SLACK, SLOPE_EPS, TOL, Portion, failure_cause
from slicer.schedule.probe import Probes

GRID = 2  # candidate boundaries every th_min / GRID
SAME = 1e-7  # mm: candidates closer than this are one


def candidates(portions: list[Portion], extra: list[float]
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sorted candidate heights, each one's portion (the top node: -1), and per portion the
    index of its top node."""
    extra = np.sort(np.asarray(extra, dtype=float))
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
    keys = np.concatenate([i * n + j, ref_keys])  # i * n + j: sorted by i, then j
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
