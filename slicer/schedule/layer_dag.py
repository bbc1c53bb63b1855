"""Shortest paths through the optimal strategy's layer graph, for many prices in one pass.

The graph (slicer.schedule.optimal) is a DAG in height order: an edge is a layer from a lower
candidate boundary to a higher one, never thinner than about th_min. Its shortest path is a
dynamic programme over the nodes bottom to top, and it vectorises in two directions:

- across prices: the optimal strategy's Lagrangian search asks the same graph for the best
  path at several prices per layer or per second; each price is a column, so a pass answers
  all of them (a pass costs about as much for 16 prices as for 1: the loop's cost is numpy's
  call overhead, not arithmetic);
- across a block of nodes none of which is another's predecessor (every edge is about th_min
  long, so a block is the nodes of a ~th_min slab): the loop runs once per block, about
  height / th_min times, each step one gather, one add and one min over padded predecessors.

This replaces scipy's Dijkstra, whose first `import scipy.sparse.csgraph` alone cost ~0.3 s CPU,
several times the whole schedule of 3DBenchy.
"""
from __future__ import annotations

from bisect import bisect_left

import numpy as np


class LayerDag:
    """Edges (i[k], j[k]) with i < j, nodes 0..n-1 in topological (height) order; node 0 is
    the source, node n-1 the target."""

    def __init__(self, n: int, i: np.ndarray, j: np.ndarray):
        self.n = n
        self.src = np.asarray(i)
        edges = len(self.src)
        order = np.lexsort((i, j))  # by target, then source
        target = np.asarray(j)[order]
        indeg = np.bincount(target, minlength=n)
        width = max(int(indeg.max(initial=0)), 1)
        slot = np.arange(edges) - (np.cumsum(indeg) - indeg)[target]
        # padded incoming lists: the missing ones are edge `edges` (weight inf) from node n
        # (distance inf), so no mask is needed in the loop
        self.in_edge = np.full((n, width), edges, dtype=np.intp)
        self.in_edge[target, slot] = order
        self.in_node = np.full((n, width), n, dtype=np.intp)
        self.in_node[target, slot] = self.src[order]
        latest = np.where(self.in_node < n, self.in_node, -1).max(axis=1)
        self.blocks = [(block, self.in_node[block]) for block in _blocks(latest)]
        self._src_list = self.src.tolist()
        self._work = None

    def padded(self, values: np.ndarray, missing: float) -> np.ndarray:
        """A per-edge array laid out as the padded incoming lists (n, width)."""
        return np.append(values, missing)[self.in_edge]

    def shortest(self, cost: np.ndarray, resource: np.ndarray, prices: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
        """(distance from node 0, last edge of a shortest path) per node and price, for edge
        weights cost + price x resource given padded (`padded`: cost with inf for the missing
        edges, resource with 0); unreachable nodes have distance inf."""
        # one (n, width, prices) buffer holds the weights, then in each block's rows the sums
        # with the predecessors' distances: the predecessors are recovered from the very sums
        # the loop took its minimum of, without gathering them again
        count = len(prices)
        sums, dist, steps = self._buffers(count)
        if dist.shape[1] > count:  # spare columns of a wider earlier pass: the last price again
            prices = np.concatenate((prices, np.repeat(prices[-1:], dist.shape[1] - count)))
        np.multiply(resource[:, :, None], prices[None, None, :], out=sums)
        sums += cost[:, :, None]
        dist.fill(np.inf)
        dist[0] = 0.0
        take, add, least = dist.take, np.add, np.minimum.reduce
        for rows, nodes, out in steps:
            add(rows, take(nodes, 0), rows)
            least(rows, 1, None, out)
        slot = sums.argmin(axis=1)
        last = np.take_along_axis(self.in_edge, slot, axis=1)
        return dist[:-1, :count].copy(), last[:, :count]

    def _buffers(self, columns: int) -> tuple[np.ndarray, np.ndarray, list]:
        """The DP's work buffers for at least `columns` prices and each block's views into them
        (kept between passes: a fresh buffer costs its page faults, a view per block ~0.3 us;
        a pass with fewer prices than the last computes spare columns instead)."""
        if self._work is None or not 0 < columns <= self._work[1].shape[1]:
            sums = np.empty(self.in_edge.shape + (columns,))
            dist = np.empty((self.n + 1, columns))
            self._work = sums, dist, [(sums[block], nodes, dist[block])
                                      for block, nodes in self.blocks]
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


def _blocks(latest: np.ndarray) -> list[slice]:
    """Consecutive runs of nodes 1.. whose predecessors all lie before the run's first node.

    A run from `start` ends at the first later node with a predecessor at or above `start`:
    the first node where the running maximum of the latest predecessors reaches `start` (no
    node up to `start` has one there, every predecessor being below its node), one bisect
    per run instead of a Python step per node."""
    reach = np.maximum.accumulate(latest).tolist() if len(latest) else []
    out, start, n = [], 1, len(latest)
    while start < n:
        end = bisect_left(reach, start, start + 1)
        out.append(slice(start, end))
        start = end
    return out
