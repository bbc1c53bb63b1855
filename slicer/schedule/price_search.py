"""The optimal strategy's price search, its pieces: a solution (one price's shortest path,
traced when first asked) and how a pass's solutions tighten the bracket about a budget.

slicer.schedule.optimal walks the lower convex hull of (resource, error) with Lagrangian
prices; each pass of the DP (slicer.schedule.layer_dag) answers several prices, and these
choose the next pass's prices (`aimed_prices`) and the new bracket (`narrowed`).
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

SPREAD = 8  # prices per pass of the search (one pass costs about the same for 1 or 16)


class Solution:
    """A path bottom to top: its edges, error (mm³), resource (layer count or seconds), layer
    count and the Lagrangian price it is optimal at (error per unit of resource). A pass of
    the DP solves many prices; a solution's path is traced, and its totals summed, only when
    first asked (the search brackets its budget by bisection over the prices: few are)."""

    def __init__(self, price: float, cost: np.ndarray, resource: np.ndarray,
                 nodes_of: Callable[[np.ndarray], np.ndarray],
                 edges: np.ndarray | None = None,
                 trace: Callable[[], np.ndarray] | None = None):
        self.price = price
        self._cost, self._resource_of, self._nodes_of = cost, resource, nodes_of
        self._edges, self._trace = edges, trace
        self._error = self._resource = self._nodes = None

    @property
    def edges(self) -> np.ndarray:
        if self._edges is None:
            self._edges, self._trace = self._trace(), None
        return self._edges

    @property
    def error(self) -> float:
        if self._error is None:
            self._error = float(self._cost[self.edges].sum())
        return self._error

    @property
    def resource(self) -> float:
        if self._resource is None:
            self._resource = float(self._resource_of[self.edges].sum())
        return self._resource

    @property
    def count(self) -> int:
        return len(self.edges)

    @property
    def nodes(self) -> np.ndarray:  # node indices bottom to top
        if self._nodes is None:
            self._nodes = self._nodes_of(self.edges)
        return self._nodes


def aimed_prices(lo: Solution, hi: Solution, tie: float, aim: tuple[str, float] | None
           ) -> np.ndarray:
    """SPREAD - 1 prices strictly between lo's and hi's, clustered where the aimed value
    is expected (log price linear in its log between the two), else spread evenly."""
    low = lo.price if lo.price > 0 else tie * 1e-3
    high = min(hi.price, tie * 1e3)
    if not high > low:
        return np.zeros(0)
    centre = np.sqrt(low * high)
    if aim is not None:
        centre = _interpolated(lo, hi, aim, centre, tie)
        centre = min(max(centre, low), high)
    # about the centre, over a tenth of the bracket (at most +-5 %): the search's later
    # passes have the tie price to make progress with, these are to land on the budget
    width = min(0.1 * np.log(high / low), 0.05)
    prices = centre * np.exp(width * np.linspace(-1, 1, SPREAD - 1))
    return prices[(prices > low) & (prices < high)]


def _interpolated(lo: Solution, hi: Solution, aim: tuple[str, float], default: float,
                  tie: float) -> float:
    """The price where the aimed value is expected: price ~ value^-k through lo and hi when
    both prices make a plausible k (staircase error ~ 1 / layers: k = 2 for the resource,
    k = 2 for the error too), else k = 2 from the one nearer the target (the other may be
    the price beyond any error, or 0)."""
    name, target = aim
    a, b = getattr(lo, name), getattr(hi, name)
    if not min(a, b, target) > 0 or a == b:
        return default
    if lo.price > 0 and hi.price > 0:
        k = np.log(hi.price / lo.price) / abs(np.log(a / b))
        if 0.5 <= k <= 8:
            t = np.log(target / a) / np.log(b / a)
            return lo.price * (hi.price / lo.price) ** t
    usable = [s for s in (lo, hi) if tie * 1e-3 < s.price < tie * 1e3]
    if not usable:
        return default
    near = min(usable, key=lambda s: abs(np.log(target / getattr(s, name))))
    value = getattr(near, name)
    sign = 1.0 if name == "resource" else -1.0  # more resource, lower price; more error, higher
    return near.price * (value / target) ** (2.0 * sign)


def narrowed(lo: Solution, hi: Solution, sols: list[Solution],
              goes_high: Callable[[Solution], bool]) -> tuple[Solution, Solution]:
    """The bracket (lo, hi) tightened by other hull solutions: the high side's one with the
    most resource, the low side's with the least (of equals, the first in `sols`).

    A higher price never buys more resource (optimal at p1 < p2: (p1 - p2)(R1 - R2) <= 0), so
    by price the solutions go from the low side to the high side once: the two either side of
    that turn, found by bisection, are the ones, and only they (and their equals) are traced."""
    ranked = sorted(range(len(sols)), key=lambda k: sols[k].price)
    a, b = 0, len(ranked)
    while a < b:
        m = (a + b) // 2
        if goes_high(sols[ranked[m]]):
            b = m
        else:
            a = m + 1
    if a < len(ranked):  # the high side's most resource: its lowest prices
        group = _equals(sols, ranked[a:])
        if sols[group].resource > hi.resource:
            hi = sols[group]
    if a > 0:  # the low side's least resource: its highest prices
        group = _equals(sols, ranked[a - 1::-1])
        if sols[group].resource < lo.resource:
            lo = sols[group]
    return lo, hi


def straddled(sols: list[Solution], goes_high: Callable[[Solution], bool]
              ) -> tuple[Solution, Solution] | None:
    """(low side, high side) as `narrowed` picks them from `sols` (in ascending price order)
    when the budget lies between their prices, else None: a search that starts with the
    price-0 and "big" ends and a pass about the budget's estimated price need not trace the
    ends (two of the ~8 paths traced) when the pass already brackets the budget. Where the
    pass's low (high) side has the very resource of the price-0 ("big") end, `narrowed` would
    keep that end: another path of the same resource, equal error where it is the count."""
    a, b = 0, len(sols)
    while a < b:
        m = (a + b) // 2
        if goes_high(sols[m]):
            b = m
        else:
            a = m + 1
    if a == 0 or a == len(sols):
        return None
    low = a - 1  # of equals, the first in `sols` (narrowed's _equals); on the high side sols[a]
    while low > 0 and sols[low - 1].resource == sols[a - 1].resource:
        low -= 1
    return sols[low], sols[a]


def _equals(sols: list[Solution], run: list[int]) -> int:
    """The first index (in `sols`) of the solutions at the head of `run` with its first one's
    resource."""
    value = sols[run[0]].resource
    first = run[0]
    for k in run[1:]:
        if sols[k].resource != value:
            break
        first = min(first, k)
    return first
