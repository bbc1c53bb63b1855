"""Where the optimal strategy's price search should look for a layer count, before any search.

The search (slicer.schedule.optimal) finds the schedule of N layers as the shortest path at a
price per layer inside a narrow window (1-2.5 % wide on the shared models); a pass of the DP
answers several prices at once, so a first pass whose prices straddle that window closely
ends the search there instead of in a second pass. This estimates the window's price from a
continuous model of the staircase error, with the G(z) the candidate layers are priced from:

a layer of thickness t where the sloped surface's projection grows at g = dG/dz (mm^2 per mm)
costs about t^2 g / 4 (slicer.schedule.staircase_cost: (b - a)(G(b) - G(a)) / 4), i.e.
t g / 4 per mm of height; at a price p per layer, t g / 4 + p / t per mm is least at
t = 2 sqrt(p / g), clamped to the portion's [th_min, th_max]. A portion then takes the
integral of 1 / t layers (rounded up, and at least its fewest th_max layers; a fixed first
layer is one), so the count falls as p grows. The p of the budget is found on a log grid of
prices, all evaluated at once, then on a finer grid inside the bracket (numpy's per-call cost
is the price of a bisection step here, not the arithmetic).
Measured against the exact windows: 0.93-1.02 of the estimate on the shared models and the
test parts, where the guess from the paper's schedule (error ~ 1 / count) is 0.5-6x off.
"""
from __future__ import annotations

import numpy as np

from slicer.schedule.adaptive import TOL, Portion

GRID = 16  # prices per round (log-spaced), ROUNDS rounds: a bracket of 1e8 ends 0.5 % wide
ROUNDS = 3
_STEPS = np.linspace(0.0, 1.0, GRID)


def count_price(z: np.ndarray, g: np.ndarray, owner: np.ndarray, portions: list[Portion],
                budget: float) -> float | None:
    """The price per layer at which the continuous model gives `budget` layers, over the
    candidate heights z (sorted, owner: each one's portion, the top one -1) with g = G(z);
    None when no price in the model's range gives it."""
    if len(z) < 2 or not portions:
        return None
    dz = np.diff(z)
    part = owner[:-1]  # the gap above each candidate lies in that candidate's portion
    starts = np.flatnonzero(np.concatenate(([True], part[1:] != part[:-1])))
    if len(starts) != len(portions) or not np.all(dz > 0):
        return None
    th_min = np.array([p.limits.th_min for p in portions])[part]
    th_max = np.array([p.limits.th_max for p in portions])[part]
    fixed = np.array([p.fixed is not None for p in portions])
    fewest = np.array([max(1.0, np.ceil((p.hi - p.lo) / p.limits.th_max - TOL))
                       for p in portions])
    density = np.maximum(np.diff(g), 0.0) / dz
    sloped = density[density > 0]
    if not len(sloped):
        return None
    with np.errstate(divide="ignore"):
        scale = 2.0 / np.sqrt(density)  # t = sqrt(p) x scale, inf where flat

    def counts(prices: np.ndarray) -> np.ndarray:
        t = np.sqrt(prices)[:, None] * scale[None, :]
        np.maximum(t, th_min, out=t)
        np.minimum(t, th_max, out=t)
        np.divide(dz, t, out=t)
        layers = np.maximum(np.ceil(np.add.reduceat(t, starts, axis=1) - TOL), fewest)
        return np.where(fixed, 1.0, layers).sum(axis=1)

    # at the low end every layer is th_min thick (the most layers), at the high end th_max
    low = float(sloped.min()) * float(th_min.min()) ** 2 / 8
    high = float(sloped.max()) * float(th_max.max()) ** 2 / 2
    ends = counts(np.array([low, high]))
    if not ends[1] <= budget < ends[0]:
        return None
    for _ in range(ROUNDS):
        prices = low * (high / low) ** _STEPS  # log-spaced (np.geomspace: ~10x the calls)
        over = counts(prices) > budget  # True up to the budget's price, then False
        k = int(np.count_nonzero(over))  # prices[k - 1] gives more layers, prices[k] not
        low, high = prices[max(k - 1, 0)], prices[min(k, GRID - 1)]
    return float(np.sqrt(low * high))
