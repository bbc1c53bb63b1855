"""The optimal strategy: the layer boundaries with the least staircase error for a budget.

The error is the project's one staircase measure (slicer.report.staircase, "facets"), priced
per candidate layer by slicer.schedule.staircase_cost. The schedule is a path through a graph:

- nodes are candidate boundaries, per portion between feature heights (so every flat face and
  region limit stays on a boundary) a grid of th_min / GRID steps from the portion's bottom and
  from its top, the equal splits of the portion, and any reference boundaries given (the
  paper's schedule: so the optimum over the candidates is never worse than it);
- an edge is an allowed layer: inside one portion, thickness within the portion's [th_min,
  th_max] (to SLACK), passing the tolerance regions' criteria there (as the paper checks them:
  area deviation and cusp, a layer of th_min passes as the paper keeps it), under the cusp
  target if one is set; a fixed first layer is the only edge out of the bed.

Least error for a budget on a resource (layer count, or estimated time per layer) is a shortest
path with Lagrangian prices: weight = error + price x resource, solved by scipy's Dijkstra. The
price is searched over the lower convex hull of (resource, error) (each step the price at which
the two bracketing solutions cost the same, so every step finds a new hull vertex or proves
there is none between them). For the layer count the cost is Monge (see staircase_cost), the
best error is convex in the count and the search is exact at every count on the hull; a count
strictly inside a hull segment (ties, e.g. a symmetric part) gets the hull vertex below it, at
most the segment's slope worse. Exactness on the candidate set is what the tests prove against
brute force; the candidate grid bounds how far that is from the continuous optimum.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from slicer.errors import SliceError
from slicer.layers import Layer
from slicer.schedule.adaptive import SLACK, SLOPE_EPS, TOL, Portion, failure_cause
from slicer.schedule.probe import Probes
from slicer.schedule.staircase_cost import layer_costs, slope_area

GRID = 2  # candidate boundaries every th_min / GRID
_SAME = 1e-7  # mm: candidates closer than this are one
_MAX_STEPS = 60  # price search steps; each finds a new hull vertex, so far fewer are used


@dataclass(frozen=True)
class Budget:
    """What the schedule may spend; None everywhere means "as many layers as `reference`"."""

    layers: int | None = None
    time_s: float | None = None  # with a layer_time model: seconds the layers may take
    max_cusp: float | None = None  # mm: every layer's cusp (t x steepest |n_z|) under this
    max_error: float | None = None  # mm³: the fewest layers whose staircase error is below


@dataclass(frozen=True)
class Solution:
    nodes: np.ndarray  # node indices bottom to top
    edges: np.ndarray  # edge indices
    error: float  # mm³
    resource: float  # layer count or seconds

    @property
    def count(self) -> int:
        return len(self.edges)


class LayerGraph:
    """The candidate boundaries and allowed layers of a part, each layer priced."""

    def __init__(self, mesh, portions: list[Portion], probes: Probes,
                 reference: list[Layer] = (), merged: list[tuple[float, float]] = (),
                 max_cusp: float | None = None):
        self.portions = portions
        z, owner, ends = _candidates(portions, [layer.top for layer in reference])
        self.z = z
        i, j = _edges(portions, z, owner, ends)
        i, j, is_reference = _with_reference(z, i, j, reference)
        in_regions, under_cusp = _allowed(portions, probes, z, owner, i, j, max_cusp)
        keep = (in_regions | is_reference) & under_cusp
        self.i, self.j = i[keep], j[keep]
        self.owner = owner[self.i]
        g = slope_area(mesh).at(z)
        self.cost = layer_costs(g, z, self.i, self.j, merged)
        self.thick = z[self.j] - z[self.i]
        self.keys = self.i * len(z) + self.j  # sorted: by i, then j
        counts = np.bincount(self.i, minlength=len(z))
        self.indptr = np.concatenate([[0], np.cumsum(counts)])
        # "fewest layers among equal errors", and no zero weight (csgraph drops those)
        self._tie = 1e-9 * max(float(self.cost.max(initial=0.0)), 1e-9)

    def solve(self, price: float, resource: np.ndarray) -> Solution:
        """The least error + price x resource path from the bottom to the top."""
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import dijkstra

        n = len(self.z)
        weight = self.cost + price * resource + self._tie
        graph = csr_matrix((weight, self.j, self.indptr), shape=(n, n))
        dist, pred = dijkstra(graph, directed=True, indices=0, return_predecessors=True)
        if not np.isfinite(dist[-1]):
            raise SliceError("no schedule meets the limits: the thickness range, tolerance "
                             "regions or cusp target leave a stretch of the part unlayered")
        nodes = [n - 1]
        while nodes[-1] != 0:
            nodes.append(int(pred[nodes[-1]]))
        return self._path(np.array(nodes[::-1]), resource)

    def _path(self, nodes: np.ndarray, resource: np.ndarray) -> Solution | None:
        edge = self._edge_of(nodes[:-1], nodes[1:])
        if edge is None:
            return None
        return Solution(nodes, edge, float(self.cost[edge].sum()), float(resource[edge].sum()))

    def _edge_of(self, a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
        """The edge index of each (a, b) step; None if one is not an allowed layer."""
        want = a * len(self.z) + b
        k = np.minimum(np.searchsorted(self.keys, want), len(self.keys) - 1)
        return k if np.array_equal(self.keys[k], want) else None

    def spliced(self, fewer: Solution, more: Solution, count: int,
                resource: np.ndarray) -> Solution | None:
        """A path of exactly `count` layers as good as both, when `fewer` and `more` are
        optimal at one price (neighbours on the hull, count between theirs).

        Monge exchange: a layer (q_b, q_b+1) of `more` inside a layer (p_a, p_a+1) of `fewer`
        (p_a <= q_b < q_b+1 <= p_a+1) uncrosses into (p_a, q_b+1) and (q_b, p_a+1) at no extra
        cost, so fewer[..a] + more[b+1..] is optimal too, with a + 1 + (k_more - b - 1) layers.
        """
        p, q = fewer.nodes, more.nodes
        zp, zq = self.z[p], self.z[q]
        a = np.searchsorted(zp, zq[:-1], side="right") - 1  # fewer's layer holding q_b
        a = np.clip(a, 0, len(p) - 2)
        b = np.arange(len(q) - 1)
        nested = (zq[1:] <= zp[a + 1]) & ~((p[a] == q[:-1]) & (p[a + 1] == q[1:]))
        counts = a + 1 + (len(q) - 1) - (b + 1)
        for k in np.flatnonzero(nested & (counts == count)):
            path = self._path(np.concatenate([p[: a[k] + 1], q[b[k] + 1:]]), resource)
            if path is not None:
                return path
        return None

    def layers(self, solution: Solution) -> list[Layer]:
        out = []
        for e in solution.edges:
            p = self.portions[self.owner[e]]
            out.append(Layer(float(self.z[self.i[e]]), float(self.z[self.j[e]]),
                             p.fixed or "optimal"))
        return out

    def at_budget(self, resource: np.ndarray, budget: float, counting: bool = False
                  ) -> Solution:
        """The least error with resource <= budget (the fewest resource if none fits);
        `counting`: the resource is the layer count (Monge: exact counts by splicing)."""
        lo = self.solve(0.0, resource)  # least error, most resource
        if lo.resource <= budget * (1 + TOL):
            return lo
        hi = self.solve(self._big_price(resource), resource)  # least resource
        if hi.resource > budget * (1 + TOL):
            return hi
        lo, hi = self._search(resource, lo, hi, lambda s: s.resource <= budget * (1 + TOL))
        if counting and hi.resource < budget - 0.5:  # a count inside a hull segment
            return self.spliced(hi, lo, int(round(budget)), resource) or hi
        if not counting:
            return self.best_splice(hi, lo, resource, budget) or hi
        return hi

    def best_splice(self, fewer: Solution, more: Solution, resource: np.ndarray,
                    budget: float) -> Solution | None:
        """The least-error path made of `fewer` up to one of its boundaries and `more` from a
        later one of its boundaries, joined by one allowed layer, within the budget.

        For a resource that is not the layer count (time), the price search stops at two hull
        neighbours on either side of the budget; the splices between them fill the gap (not
        proven optimal there: the time per layer is not Monge)."""
        p, q = fewer.nodes, more.nodes
        zp, zq = self.z[p], self.z[q]
        # junctions as in `spliced`: p_a to q_b+1 for every layer of `more` inside p's layer a
        a = np.clip(np.searchsorted(zp, zq[:-1], side="right") - 1, 0, len(p) - 2)
        c = np.arange(1, len(q))
        ok = (zq[1:] <= zp[a + 1]) & (q[1:] != p[a])
        a, c = a[ok], c[ok]
        if not len(a):
            return None
        want = p[a] * len(self.z) + q[c]
        k = np.minimum(np.searchsorted(self.keys, want), len(self.keys) - 1)
        ok = self.keys[k] == want
        a, c, k = a[ok], c[ok], k[ok]
        err_p = np.r_[0.0, np.cumsum(self.cost[fewer.edges])]
        res_p = np.r_[0.0, np.cumsum(resource[fewer.edges])]
        err_q = np.r_[np.cumsum(self.cost[more.edges][::-1])[::-1], 0.0]
        res_q = np.r_[np.cumsum(resource[more.edges][::-1])[::-1], 0.0]
        total_res = res_p[a] + resource[k] + res_q[c]
        total_err = err_p[a] + self.cost[k] + err_q[c]
        fits = np.flatnonzero(total_res <= budget * (1 + TOL))
        if not len(fits):
            return None
        best = fits[np.argmin(total_err[fits])]
        if total_err[best] >= fewer.error:
            return None
        return self._path(np.concatenate([p[: a[best] + 1], q[c[best]:]]), resource)

    def fewest_within(self, resource: np.ndarray, max_error: float) -> Solution:
        """The least resource whose error is at most max_error (the least error if none)."""
        lo = self.solve(0.0, resource)
        if lo.error > max_error:
            return lo
        hi = self.solve(self._big_price(resource), resource)
        if hi.error <= max_error:
            return hi
        return self._search(resource, lo, hi, lambda s: s.error > max_error)[0]

    def _big_price(self, resource: np.ndarray) -> float:
        """A price at which one unit of resource outweighs any error a path can have."""
        return 2.0 * float(self.cost.sum()) / max(float(resource[resource > 0].min(initial=1)),
                                                 1e-12) + 1.0

    def _search(self, resource, lo: Solution, hi: Solution,
                goes_high: Callable[[Solution], bool]) -> tuple[Solution, Solution]:
        """Walk the hull between lo (more resource) and hi (less): each step solves at the
        price where both cost the same; a solution on the far side of it is a new vertex."""
        for _ in range(_MAX_STEPS):
            if lo.resource - hi.resource <= 1e-12 * max(lo.resource, 1.0):
                break
            price = (hi.error - lo.error) / (lo.resource - hi.resource)
            mid = self.solve(price, resource)
            bound = hi.error + price * hi.resource
            value = mid.error + price * mid.resource
            if value >= bound - 1e-9 * max(abs(bound), 1e-9) - self._tie * (mid.count + 1):
                break  # lo and hi are neighbours on the hull
            if goes_high(mid):
                hi = mid
            else:
                lo = mid
        return lo, hi


def optimal_layers(mesh, portions: list[Portion], probes: Probes, budget: Budget,
                   reference: list[Layer] = (), merged: list[tuple[float, float]] = (),
                   layer_time: Callable[[np.ndarray], np.ndarray] | None = None
                   ) -> tuple[list[Layer], LayerGraph]:
    """The least-error schedule for `budget` over the portions (see the module docstring).

    `reference` is a schedule whose boundaries become candidates, and whose layer count is the
    budget when none is given; `merged` the (z, area) of flat faces that have no boundary of
    their own; `layer_time(mid_heights)` the seconds a layer at each height takes (for a time
    budget).
    """
    graph = LayerGraph(mesh, portions, probes, reference, merged, budget.max_cusp)
    ones = np.ones(len(graph.cost))
    if budget.time_s is not None:
        if layer_time is None:
            raise SliceError("a time budget needs the estimate's per-layer time model")
        seconds = np.asarray(layer_time(0.5 * (graph.z[graph.i] + graph.z[graph.j])), float)
        solution = graph.at_budget(seconds, budget.time_s)
    elif budget.max_error is not None:
        solution = graph.fewest_within(ones, budget.max_error)
    elif budget.layers is not None:
        solution = graph.at_budget(ones, float(budget.layers), counting=True)
    elif budget.max_cusp is not None:
        solution = graph.solve(graph._big_price(ones), ones)  # fewest layers under the cusp
    else:
        solution = graph.at_budget(ones, float(max(len(reference), 1)), counting=True)
    return graph.layers(solution), graph


def _candidates(portions: list[Portion], extra: list[float]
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
            inner = inner[(inner > _SAME) & (inner < length - _SAME)] + p.lo
            if len(inner):
                inner = inner[np.r_[True, np.diff(inner) > _SAME]]
        zs.append(np.concatenate([[p.lo], inner]))
        owners.append(np.full(len(inner) + 1, k))
        count += len(inner) + 1
        ends.append(count)  # the next portion's first node is this one's top
    zs.append([portions[-1].hi])
    owners.append([-1])
    return np.concatenate(zs), np.concatenate(owners).astype(int), np.array(ends)


def _edges(portions: list[Portion], z: np.ndarray, owner: np.ndarray, ends: np.ndarray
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


def _with_reference(z: np.ndarray, i: np.ndarray, j: np.ndarray, reference: list[Layer]
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The reference schedule's layers as edges too (so it stays a feasible path), and which
    edges they are."""
    n = len(z)
    if not len(reference):
        return i, j, np.zeros(len(i), dtype=bool)
    bottoms = np.array([layer.bottom for layer in reference])
    tops = np.array([layer.top for layer in reference])
    b = np.clip(np.searchsorted(z, bottoms - _SAME), 0, n - 1)
    t = np.clip(np.searchsorted(z, tops - _SAME), 0, n - 1)
    ok = (np.abs(z[b] - bottoms) <= _SAME) & (np.abs(z[t] - tops) <= _SAME) & (t > b)
    ref_keys = np.sort(b[ok] * n + t[ok])
    keys = np.concatenate([i * n + j, ref_keys])  # i * n + j: sorted by i, then j
    order = np.argsort(keys, kind="stable")
    keys, is_ref = keys[order], order >= len(i)
    first = np.r_[True, np.diff(keys) > 0]
    # a duplicate key is a generated edge followed by the same reference edge
    is_ref = np.logical_or.reduceat(is_ref, np.flatnonzero(first))
    keys = keys[first]
    return keys // n, keys % n, is_ref


def _allowed(portions: list[Portion], probes: Probes, z: np.ndarray, owner: np.ndarray,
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
    regional = [replace(q, limits=replace(q.limits, criteria=tuple(
        c for c in q.limits.criteria if c.region is not None))) for q in portions]
    if any(q.limits.criteria for q in regional):
        in_regions = failure_cause(regional, probes, bottom, top, p) == ""
    under_cusp = np.ones(len(i), dtype=bool)
    if max_cusp is not None:
        slope = probes[None].max_slope(bottom + SLOPE_EPS, top - SLOPE_EPS)
        under_cusp = (top - bottom) * slope <= max_cusp * (1 + TOL)
    return in_regions | free, under_cusp | free
