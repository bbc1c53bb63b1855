"""Shortest paths through the optimal strategy's layer graph, for many prices in one pass.

The graph (slicer.schedule.optimal) is a DAG in height order: an edge is a layer from a lower
candidate boundary to a higher one, never thinner than about th_min. Its shortest path is a
dynamic programme over the nodes bottom to top, and it vectorises in three directions:

- across prices: the optimal strategy's Lagrangian search asks the same graph for the best
  path at several prices per layer or per second; each price is a column, so a pass answers
  all of them (a pass costs about as much for 16 prices as for 1: the loop's cost is numpy's
  call overhead, not arithmetic);
- across a block of nodes none of which is another's predecessor (every edge is about th_min
  long, so a block is the nodes of a ~th_min slab): the loop runs once per block, each step
  one gather, one add and one min over padded predecessors;
- across segments: a node no layer spans (a flat face's height, the first layer's top: every
  path goes through it) cuts the DAG, and the shortest path is the shortest paths of the
  pieces joined. Each segment is solved from its own bottom (distance 0 there), all segments
  in the same steps (step s solves the s-th block of every segment), and a segment's
  distances are offset by the sum of the ones below it afterwards. The loop then runs as many
  times as the tallest segment has blocks, not the whole part: a part with many flat faces
  (cura_testModel: 474 blocks, its tallest segment 141) takes a fraction of the steps.

Each DP row is a node's incoming minimum; a cut node has two rows, its minimum from the
segment below and a source row (0) for the segment above. Rows go in step order so each step
works on one contiguous slice of the buffers (views, no fancy-index copies).

This replaces scipy's Dijkstra, whose first `import scipy.sparse.csgraph` alone cost ~0.3 s CPU,
several times the whole schedule of 3DBenchy.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np


class LayerDag:
    """Edges (i[k], j[k]) with i < j, nodes 0..n-1 in topological (height) order; node 0 is
    the source, node n-1 the target."""

    def __init__(self, n: int, i: np.ndarray, j: np.ndarray):
        self.n = n
        i, j = np.asarray(i), np.asarray(j)
        self.src = i
        edges = len(i)
        self.bounds = _cuts(n, i, j)  # segment k: nodes bounds[k] .. bounds[k + 1]
        segments = len(self.bounds) - 1
        order = np.argsort(j, kind="stable")  # by target, then source (edges come by source)
        target = j[order]
        indeg = np.bincount(target, minlength=n)
        width = max(int(indeg.max(initial=0)), 1)
        ends = np.cumsum(indeg)
        slot = np.arange(edges) - (ends - indeg)[target]
        # each node's latest predecessor: the last of its incoming edges
        latest = np.full(n, -1)
        has = indeg > 0
        latest[has] = i[order][ends[has] - 1]
        starts = _block_starts(latest, self.bounds)
        # a node's step: its block's index within its segment; rows in (step, node) order
        block = np.cumsum(np.bincount(starts, minlength=n)[1:]) - 1  # nodes 1..n-1
        first = block[self.bounds[:-1]]  # each segment's first block (node bounds[k] + 1)
        segment_of = np.searchsorted(self.bounds, np.arange(1, n), side="left") - 1
        step_of = block - first[segment_of]
        by_step = np.argsort(step_of, kind="stable") + 1
        steps = int(step_of.max(initial=-1)) + 1
        sizes = np.bincount(step_of, minlength=steps)
        # dist rows: segments' sources (0), computed rows, the missing row (inf)
        self._sources = segments
        computed = np.zeros(n, dtype=np.intp)  # node -> its computed row (node 0: unused)
        computed[by_step] = np.arange(n - 1)
        self._computed = computed
        missing = segments + n - 1
        out_row = segments + computed  # a node as a predecessor: its own row...
        out_row[self.bounds[:-1]] = np.arange(segments)  # ...a segment's bottom: its source
        self._missing = missing
        # padded incoming lists by computed row: the missing ones are edge `edges` (weight
        # inf) from the missing row (distance inf), so no mask is needed in the loop
        rows = computed[target]
        self.in_edge = np.full((n - 1, width), edges, dtype=np.intp)
        self.in_edge[rows, slot] = order
        self.in_row = np.full((n - 1, width), missing, dtype=np.intp)
        self.in_row[rows, slot] = out_row[i[order]]
        bounds = np.cumsum(sizes).tolist()
        self.steps = [(a, b, self.in_row[a:b]) for a, b in zip([0] + bounds[:-1], bounds)]
        self._segment_of = segment_of  # of nodes 1..n-1
        self._tops = computed[self.bounds[1:]]
        self._src_list = i.tolist()
        self._rows = np.arange(n - 1)
        self._work = None

    def padded(self, values: np.ndarray, missing: float) -> np.ndarray:
        """A per-edge array laid out as the padded incoming lists (rows, width)."""
        return np.append(values, missing)[self.in_edge]

    def shortest(self, cost: np.ndarray, resource: np.ndarray | None, prices: np.ndarray
                 ) -> tuple[np.ndarray, Callable[[int], np.ndarray]]:
        """(distance from node 0 per node and price, k -> each node's last edge on a shortest
        path at price k: valid until the next pass reuses the buffers), for edge
        weights cost + price x resource given padded (`padded`: cost with inf for the missing
        edges, resource with 0; None: 1 for every edge, the layer count, whose weights are
        cost + price, the very floats of cost + price x 1); unreachable nodes have distance
        inf."""
        # one (rows, width, prices) buffer holds the weights, then in each step's rows the
        # sums with the predecessors' distances: the predecessors are recovered from the very
        # sums the loop took its minimum of, without gathering them again
        count = len(prices)
        sums, dist, steps = self._buffers(count)
        if dist.shape[1] > count:  # spare columns of a wider earlier pass: the last price again
            prices = np.concatenate((prices, np.repeat(prices[-1:], dist.shape[1] - count)))
        if resource is None:
            np.add(cost[:, :, None], prices[None, None, :], out=sums)
        else:
            np.multiply(resource[:, :, None], prices[None, None, :], out=sums)
            sums += cost[:, :, None]
        take, add, least = dist.take, np.add, np.minimum.reduce
        for rows, preds, out in steps:
            add(rows, take(preds, 0), rows)
            least(rows, 1, None, out)
        local = dist[self._sources + self._computed[1:], :count]  # nodes 1..n-1
        below = np.cumsum(dist[self._sources + self._tops, :count], axis=0)  # to each top
        offset = np.concatenate((np.zeros((1, count)), below[:-1]))
        total = np.empty((self.n, count))
        total[0] = 0.0
        total[1:] = local + offset[self._segment_of]
        return total, lambda k: self._last_of(sums, k)

    def _last_of(self, sums: np.ndarray, k: int) -> np.ndarray:
        """Each node's last edge on a shortest path at price k, from the sums the pass took
        its minima of: the first slot that reached the minimum. Per price, as asked: a search
        traces few of a pass's prices (one price's argmin is ~1/30 of all of them: the
        middle-axis argmin over every price copies the whole buffer)."""
        rows = self.in_edge[self._rows, sums[:, :, k].argmin(axis=1)]
        last = np.empty(self.n, dtype=np.intp)
        last[0] = len(self.src)
        last[1:] = rows[self._computed[1:]]
        return last

    def _buffers(self, columns: int) -> tuple[np.ndarray, np.ndarray, list]:
        """The DP's work buffers for at least `columns` prices and each step's views into them
        (kept between passes: a fresh buffer costs its page faults, a view per step ~0.3 us;
        a pass with fewer prices than the last computes spare columns instead)."""
        if self._work is None or not 0 < columns <= self._work[1].shape[1]:
            sums = np.empty(self.in_edge.shape + (columns,))
            dist = np.empty((self._missing + 1, columns))
            dist[: self._sources] = 0.0
            dist[self._missing] = np.inf
            first = self._sources
            self._work = sums, dist, [(sums[a:b], preds, dist[first + a: first + b])
                                      for a, b, preds in self.steps]
        return self._work

    def path(self, last: np.ndarray) -> np.ndarray:
        """The edges of the shortest path to the target, bottom to top, from one column of
        `shortest`'s last edges."""
        back = last.tolist()
        src = self._src_list
        node, edges = self.n - 1, []
        while node != 0:
            edge = back[node]
            edges.append(edge)
            node = src[edge]
        return np.array(edges[::-1], dtype=np.intp)


def _cuts(n: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """0, the nodes no edge spans (i < c < j: every path goes through them) and n - 1."""
    spans = np.cumsum(np.bincount(i + 1, minlength=n + 1) - np.bincount(j, minlength=n + 1))
    inner = np.flatnonzero(spans[1: n - 1] == 0) + 1
    return np.concatenate(([0], inner, [n - 1])) if n > 1 else np.zeros(1, dtype=np.intp)


def _block_starts(latest: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """The first nodes of the DP's blocks, in order: per segment (its nodes bounds[k] + 1 ..
    bounds[k + 1]), maximal consecutive runs of nodes whose predecessors all lie before the
    run's first node (`latest`: each node's latest predecessor, -1 for none).

    A run from `start` ends at the first later node with a predecessor at or above `start`:
    the first node where the running maximum of the latest predecessors reaches `start` (no
    node up to `start` has one there, every predecessor being below its node), or at its
    segment's end. That "next start" is known for every node at once (one searchsorted), and
    the chain of starts from node 1 is followed by pointer doubling: ~log2(n) numpy steps
    instead of a Python step per block."""
    n = len(latest)
    if n < 2:
        return np.zeros(0, dtype=np.intp)
    reach = np.maximum.accumulate(latest)
    nodes = np.arange(n + 1)
    stop = np.repeat(np.asarray(bounds[1:]) + 1, np.diff(bounds))  # nodes 1..n-1
    jump = np.empty(n + 1, dtype=np.intp)
    jump[1:n] = np.minimum(np.maximum(np.searchsorted(reach, nodes[1:n], side="left"),
                                      nodes[2:n + 1]), stop)
    jump[0], jump[n] = 1, n
    chain = np.zeros(n + 1, dtype=bool)
    chain[1] = True
    while True:  # after k rounds the chain holds the first 2^k starts
        more = jump[chain]
        if chain[more].all():
            break
        chain[more] = True
        jump = jump[jump]
    return np.flatnonzero(chain[:n])
