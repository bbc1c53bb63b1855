"""The optimal strategy: the layer boundaries with the least staircase error for a budget.

The error is the project's one staircase measure (slicer.report.staircase, "facets"), priced
per candidate layer by slicer.schedule.staircase_cost. The schedule is a path through a graph:

- nodes are candidate boundaries (slicer.schedule.candidates), per portion between feature heights (so every flat face and
  region limit stays on a boundary) a grid of th_min / GRID steps from the portion's bottom and
  from its top, the equal splits of the portion, and any reference boundaries given (the
  paper's schedule: so the optimum over the candidates is never worse than it);
- an edge is an allowed layer: inside one portion, thickness within the portion's [th_min,
  th_max] (to SLACK), passing the tolerance regions' criteria there (as the paper checks them:
  area deviation and cusp, a layer of th_min passes as the paper keeps it), under the cusp
  target if one is set; a fixed first layer is the only edge out of the bed.

Least error for a budget on a resource (layer count, or estimated time per layer) is a shortest
path with Lagrangian prices: weight = error + price x resource, solved for several prices per
pass by slicer.schedule.layer_dag (a numpy DP over the height-ordered DAG). The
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
from typing import NamedTuple

import numpy as np

from slicer.errors import SliceError
from slicer.layers import Layer
from slicer.schedule.adaptive import TOL, Portion
from slicer.schedule.candidates import allowed, candidates, edges, with_reference
from slicer.schedule.count_price import count_price
from slicer.schedule.price_search import (SPREAD, Solution, aimed_prices, narrowed,
                                          straddled)
from slicer.schedule.probe import Probes
from slicer.schedule.staircase_cost import layer_costs, slope_area

_MAX_STEPS = 60  # price search passes; each finds a new hull vertex, so far fewer are used
FIRST = SPREAD - 2  # prices about the first guess (half an octave apart), with 0 and "big"
NEAR = 10  # prices about a layer count's estimated price (see LayerGraph._ends)
_NEAR = np.geomspace(0.91, 1.03, NEAR)


class Budget(NamedTuple):  # not a frozen dataclass: see tolerance.Criteria
    """What the schedule may spend; None everywhere means "as many layers as `reference`"."""

    layers: int | None = None
    time_s: float | None = None  # with a layer_time model: seconds the layers may take
    max_cusp: float | None = None  # mm: every layer's cusp (t x steepest |n_z|) under this
    max_error: float | None = None  # mm³: the fewest layers whose staircase error is below


class LayerGraph:
    """The candidate boundaries and allowed layers of a part, each layer priced."""

    def __init__(self, mesh, portions: list[Portion], probes: Probes,
                 reference: list[Layer] = (), merged: list[tuple[float, float]] = (),
                 max_cusp: float | None = None):
        self.portions = portions
        z, owner, ends = candidates(portions, [layer.top for layer in reference])
        self.z = z
        i, j = edges(portions, z, owner, ends)
        i, j, is_reference = with_reference(z, i, j, reference)
        in_regions, under_cusp = allowed(portions, probes, z, owner, i, j, max_cusp)
        keep = (in_regions | is_reference) & under_cusp
        self.i, self.j = i[keep], j[keep]
        self.owner = owner[self.i]
        g = slope_area(mesh).at(z)
        self._g, self._node_owner = g, owner  # for count_price's first guess
        self.cost = layer_costs(g, z, self.i, self.j, merged)
        self.thick = z[self.j] - z[self.i]
        self.keys = self.i * len(z) + self.j  # sorted: by i, then j
        counts = np.bincount(self.i, minlength=len(z))
        self.indptr = np.concatenate([[0], np.cumsum(counts)])
        # "fewest layers among equal errors", and no zero weight (csgraph drops those)
        self._tie = 1e-9 * max(float(self.cost.max(initial=0.0)), 1e-9)
        self._dag = None  # built on the first solve
        self._pending: list[Solution] = []  # the last pass's solutions (traced when asked)
        self._padded_for = self._padded_resource = self._padded_cost = None
        kept_reference = is_reference[keep]
        # the reference's error and edges: the price search's first guess
        self.reference_edges = np.flatnonzero(kept_reference) if len(reference) else None

    def solve(self, price: float, resource: np.ndarray) -> Solution:
        """The least error + price x resource path from the bottom to the top."""
        return self.solve_many([price], resource)[0]

    def solve_many(self, prices, resource: np.ndarray) -> list[Solution]:
        """`solve` at each price, in one pass over the graph (slicer.schedule.layer_dag)."""
        if self._dag is None:
            from slicer.schedule.layer_dag import LayerDag

            self._dag = LayerDag(len(self.z), self.i, self.j)
            self._padded_cost = self._dag.padded(self.cost + self._tie, np.inf)
        if self._padded_for is not resource:  # the search asks one resource many times
            unit = bool(np.all(resource == 1.0))  # the layer count: weights cost + price
            self._padded_for = resource
            self._padded_resource = None if unit else self._dag.padded(resource, 0.0)
        prices = np.asarray(prices, dtype=float)
        for earlier in self._pending:  # the pass reuses the buffers they would be traced from
            earlier.edges
        dist, last_of = self._dag.shortest(self._padded_cost, self._padded_resource, prices)
        if not np.isfinite(dist[-1, 0]):
            raise SliceError("no schedule meets the limits: the thickness range, tolerance "
                             "regions or cusp target leave a stretch of the part unlayered")
        path = self._dag.path
        self._pending = [Solution(price, self.cost, resource, self._nodes_of,
                                  trace=lambda k=k: path(last_of(k)))
                         for k, price in enumerate(prices.tolist())]
        return self._pending

    def _nodes_of(self, edges: np.ndarray) -> np.ndarray:
        return np.concatenate((self.i[edges[:1]], self.j[edges]))

    def _path(self, nodes: np.ndarray, resource: np.ndarray) -> Solution | None:
        edge = self._edge_of(nodes[:-1], nodes[1:])
        if edge is None:
            return None
        solution = Solution(0.0, self.cost, resource, self._nodes_of, edges=edge)
        solution._nodes = nodes
        return solution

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
        edges = solution.edges
        reasons = [p.fixed or "optimal" for p in self.portions]
        return [Layer(bottom, top, reasons[k]) for bottom, top, k in
                zip(self.z[self.i[edges]].tolist(), self.z[self.j[edges]].tolist(),
                    self.owner[edges].tolist())]

    def at_budget(self, resource: np.ndarray, budget: float, counting: bool = False
                  ) -> Solution:
        """The least error with resource <= budget (the fewest resource if none fits);
        `counting`: the resource is the layer count (Monge: exact counts by splicing)."""
        def fits(s: Solution) -> bool:
            return s.resource <= budget * (1 + TOL)

        guess = self._guess(resource, budget=budget)
        near = count_price(self.z, self._g, self._node_owner, self.portions,
                           budget) if counting else None
        lo, hi, others = self._ends(resource, guess, near)  # least error / least resource
        inside = straddled(others, fits)
        if inside is not None:  # the ends' paths are not needed: not traced
            lo, hi = inside
        else:
            if fits(lo):
                return lo
            if not fits(hi):
                return hi
            lo, hi = narrowed(lo, hi, others, fits)
        exact = (lambda s: abs(s.resource - budget) < 0.5) if counting else None
        lo, hi = self._search(resource, lo, hi, fits, exact, aim=("resource", budget))
        if counting and hi.resource < budget - 0.5:  # a count inside a hull segment
            return self.spliced(hi, lo, int(round(budget)), resource) or hi
        if not counting:
            return self.best_splice(hi, lo, resource, budget) or hi
        return hi

    def hull_bound(self, resource: np.ndarray, budget: float) -> float:
        """The least error any path of these candidates can have with resource <= budget, as
        far as the lower convex hull of (resource, error) says: the hull between the two
        vertices either side of the budget, a lower bound (Lagrangian duality: for any price
        p, error >= min(error + p resource) - p budget) that the best path may not reach."""
        def fits(s: Solution) -> bool:
            return s.resource <= budget * (1 + TOL)

        lo, hi, others = self._ends(resource, self._guess(resource, budget=budget))
        if fits(lo):
            return lo.error
        if not fits(hi):
            return float("inf")
        lo, hi = self._search(resource, *narrowed(lo, hi, others, fits), fits,
                              aim=("resource", budget))
        if lo.resource - hi.resource <= 0:
            return hi.error
        share = (lo.resource - budget) / (lo.resource - hi.resource)
        return lo.error + share * (hi.error - lo.error)

    def best_splice(self, fewer: Solution, more: Solution, resource: np.ndarray,
                    budget: float) -> Solution | None:
        """The least-error path within the budget made of `fewer` with one stretch of `more`
        put in (or `more` from some height to the top), joined by allowed layers.

        For a resource that is not the layer count (time), the price search stops at two hull
        neighbours on either side of the budget; these splices fill the gap (not proven
        optimal there: the time per layer is not Monge). A stretch of `more` can be as short
        or as long as the budget needs, so the gap fills in fine steps."""
        p, q = fewer.nodes, more.nodes
        a, c, ka = self._joins(p, q)  # fewer's node a to more's node c
        d, f, kb = self._joins(q, p)  # more's node d back to fewer's node f
        if not len(a):
            return None
        err_p = np.concatenate(([0.0], np.cumsum(self.cost[fewer.edges])))  # along fewer to node i
        res_p = np.concatenate(([0.0], np.cumsum(resource[fewer.edges])))
        err_q = np.concatenate(([0.0], np.cumsum(self.cost[more.edges])))
        res_q = np.concatenate(([0.0], np.cumsum(resource[more.edges])))
        # more to its top: d = its last node, no join back
        d = np.concatenate((d, [len(q) - 1]))
        f = np.concatenate((f, [len(p) - 1]))
        kb_cost = np.concatenate((self.cost[kb], [0.0]))
        kb_res = np.concatenate((resource[kb], [0.0]))
        shape = (len(a), len(d))
        err = ((err_p[a] + self.cost[ka] - err_q[c])[:, None]
               + (err_q[d] + kb_cost + err_p[-1] - err_p[f])[None, :])
        res = ((res_p[a] + resource[ka] - res_q[c])[:, None]
               + (res_q[d] + kb_res + res_p[-1] - res_p[f])[None, :])
        ok = (c[:, None] <= d[None, :]) & (res <= budget * (1 + TOL))
        if not ok.any():
            return None
        best = np.unravel_index(np.argmin(np.where(ok, err, np.inf)), shape)
        if err[best] >= fewer.error:
            return None
        i, j = best
        nodes = np.concatenate([p[: a[i] + 1], q[c[i]: d[j] + 1], p[f[j]:]]
                               if j < len(d) - 1 else [p[: a[i] + 1], q[c[i]:]])
        return self._path(nodes, resource)

    def _joins(self, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Allowed layers from path p's nodes to path q's (as in `spliced`: p_a to q_b+1 for
        each layer of q inside p's layer a): (index in p, index in q, edge)."""
        zp, zq = self.z[p], self.z[q]
        a = np.clip(np.searchsorted(zp, zq[:-1], side="right") - 1, 0, len(p) - 2)
        c = np.arange(1, len(q))
        ok = (zq[1:] <= zp[a + 1]) & (q[1:] != p[a])
        a, c = a[ok], c[ok]
        want = p[a] * len(self.z) + q[c]
        k = np.minimum(np.searchsorted(self.keys, want), max(len(self.keys) - 1, 0))
        ok = self.keys[k] == want
        return a[ok], c[ok], k[ok]

    def fewest_within(self, resource: np.ndarray, max_error: float) -> Solution:
        """The least resource whose error is at most max_error (the least error if none)."""
        def too_coarse(s: Solution) -> bool:
            return s.error > max_error

        lo, hi, others = self._ends(resource, self._guess(resource, error=max_error))
        if too_coarse(lo) or not too_coarse(hi):
            return lo if too_coarse(lo) else hi
        lo, hi = narrowed(lo, hi, others, too_coarse)
        return self._search(resource, lo, hi, too_coarse, aim=("error", max_error))[0]

    def _big_price(self, resource: np.ndarray) -> float:
        """A price at which one unit of resource outweighs any error a path can have."""
        return 2.0 * float(self.cost.sum()) / max(float(resource[resource > 0].min(initial=1)),
                                                 1e-12) + 1.0

    def _guess(self, resource: np.ndarray, budget: float | None = None,
               error: float | None = None) -> float | None:
        """The price where the search starts: with error ~ 1 / resource about the reference
        schedule (staircase error goes as layer thickness), the slope -dE/dR at the budget."""
        if self.reference_edges is None or not len(self.reference_edges):
            return None
        ref_error = float(self.cost[self.reference_edges].sum())
        ref_resource = float(resource[self.reference_edges].sum())
        if not ref_error > 0 or not ref_resource > 0:
            return None
        if error is not None:
            return error ** 2 / (ref_error * ref_resource) if error > 0 else None
        return ref_error * ref_resource / budget ** 2 if budget and budget > 0 else None

    def _ends(self, resource: np.ndarray, guess: float | None, near: float | None = None
              ) -> tuple[Solution, Solution, list[Solution]]:
        """The solutions at price 0 (least error) and at a price beyond any error (least
        resource), and, in the same pass, at prices about the guess (or spread over all), or
        closely about `near`, a layer count's estimated price (slicer.schedule.count_price:
        its windows lie at 0.93-1.02 of it, so a pass of NEAR prices 1.3 % apart over
        0.91-1.03 of it usually holds the count and ends the search)."""
        big = self._big_price(resource)
        if near is not None and 0 < near < big:
            spread = near * _NEAR
        elif guess is not None and 0 < guess < big:
            spread = guess * 2.0 ** ((np.arange(FIRST) - (FIRST - 1) / 2) / 2)
        else:
            spread = np.geomspace(big * 1e-12, big, SPREAD)[1:-1]
        sols = self.solve_many(np.concatenate(([0.0, big], spread)), resource)
        return sols[0], sols[1], sols[2:]

    def _search(self, resource, lo: Solution, hi: Solution,
                goes_high: Callable[[Solution], bool],
                done: Callable[[Solution], bool] | None = None,
                aim: tuple[str, float] | None = None) -> tuple[Solution, Solution]:
        """Walk the hull between lo (more resource) and hi (less): each pass solves at the
        price where both cost the same (a solution on the far side of it is a new vertex; none
        means they are neighbours) and, in the same pass, at prices about where the budget
        `aim` (attribute, value) lies, interpolated log-log between lo's and hi's; the nearest
        solutions on either side become lo and hi. `done(hi)` ends it early."""
        for _ in range(_MAX_STEPS):
            if lo.resource - hi.resource <= 1e-12 * max(lo.resource, 1.0):
                break
            if done is not None and done(hi):
                break
            price = (hi.error - lo.error) / (lo.resource - hi.resource)
            sols = self.solve_many(np.concatenate(([price], aimed_prices(lo, hi, price, aim))), resource)
            mid = sols[0]
            bound = hi.error + price * hi.resource
            value = mid.error + price * mid.resource
            if value >= bound - 1e-9 * max(abs(bound), 1e-9) - self._tie * (mid.count + 1):
                break  # lo and hi are neighbours on the hull
            lo, hi = narrowed(lo, hi, sols, goes_high)
        return lo, hi


def optimal_layers(mesh, portions: list[Portion], probes: Probes, budget: Budget,
                   reference: list[Layer] = (), merged: list[tuple[float, float]] = (),
                   layer_time: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None
                   ) -> tuple[list[Layer], LayerGraph]:
    """The least-error schedule for `budget` over the portions (see the module docstring).

    `reference` is a schedule whose boundaries become candidates, and whose layer count is the
    budget when none is given; `merged` the (z, area) of flat faces that have no boundary of
    their own; `layer_time(mid_heights, thicknesses)` the seconds each layer takes (for a time
    budget).
    """
    graph = LayerGraph(mesh, portions, probes, reference, merged, budget.max_cusp)
    ones = np.ones(len(graph.cost))
    if budget.time_s is not None:
        if layer_time is None:
            raise SliceError("a time budget needs the estimate's per-layer time model")
        bottom, top = graph.z[graph.i], graph.z[graph.j]
        seconds = np.asarray(layer_time(0.5 * (bottom + top), top - bottom), float)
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
