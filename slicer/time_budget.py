"""The optimal strategy's time budget: the least staircase error that prints in a given time.

The estimate (slicer.estimate) needs toolpaths, so it cannot price the thousands of candidate
layers the optimal schedule weighs. A per-layer time model stands in for it, measured on the
real toolpath: the part is sliced with uniform layers at two thicknesses
(`calibration_thicknesses`: th_max and half of it, at least th_min), and a candidate layer costs what the calibration layers at its
mid-height cost, interpolated by its thickness between the two (clamped outside them). Why:

- line speed does not depend on thickness, but the E axis does: a thicker line moves more
  filament per mm, and the E axis's feed-rate and acceleration limits cut the move's speed
  (design_a's big section: a 0.2 mm layer takes 2-3 % longer than a 0.1 mm one at the same
  height; the small ones near its top 15 %). The paper's own layers, the former calibration,
  sample one thickness per height, so a schedule thicker or thinner there was mispriced:
  its best schedule at the paper's time came out 3.5 % over in the full estimate.
- the infill angle alternates layer by layer, and one angle can take 20 % longer than the other
  (37.8 s against 45.0 s on neighbouring layers of design_a): each calibration layer's seconds
  are averaged 1:2:1 with its neighbours' (the fixed first layer apart), so a candidate is
  priced at the mean of both angles, which is what a run of layers costs.

Where it is still off: skin is solid over a fixed depth in mm but follows the neighbours'
regions, and corners slow down the same on every layer; bench/bench_optimal_frontier.py prints
the model against the full estimate (within ~1 % on the schedules chosen; -2.9 % on design_a's
uniform 0.15 mm). So the model's total is checked: the chosen schedule is sliced and estimated
in full, and if that exceeds the budget the model's budget is cut by the overshoot (times
`MARGIN`) and the schedule is chosen again, up to `ATTEMPTS` times (a schedule well under the
budget gets a try with more; between a try over and one under, the next budget is their
secant). Of the schedules that fit, the one with the least error wins, the paper's schedule
included: so with the paper's time as the budget the answer is never worse than the paper's.
What the model predicted and what the estimate said are both reported (`TimeFit`).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from slicer.layers import Layer

ATTEMPTS = 4
MARGIN = 1.1  # cut the model's budget by 10 % more than the overshoot, so the next try fits
SLACK = 0.003  # a schedule this close under the budget is not worth another slicing


@dataclass(frozen=True)
class Estimated:
    """What slicing a schedule gave: per-layer seconds, the rest (start/end), the total, and
    whatever the slicer wants to keep of the run (so the final slicing is not repeated)."""

    layer_seconds: np.ndarray
    overhead: float
    total: float
    run: object = None


@dataclass(frozen=True)
class TimeFit:
    layers: list[Layer]
    estimated: Estimated  # the full estimate of `layers`
    predicted: float  # seconds the per-layer model gave `layers`
    budget: float
    attempts: int

    @property
    def met(self) -> bool:
        return self.estimated.total <= self.budget * (1 + 1e-9)


class LayerTimeModel:
    """Seconds a layer at height z takes: the calibration layer's at that height (whatever
    the thickness asked)."""

    def __init__(self, layers: list[Layer], seconds: np.ndarray):
        self.tops = np.array([layer.top for layer in layers])
        self.seconds = np.asarray(seconds, dtype=float)

    def __call__(self, mid_heights: np.ndarray, thicknesses: np.ndarray | None = None
                 ) -> np.ndarray:
        k = np.clip(np.searchsorted(self.tops, mid_heights), 0, len(self.tops) - 1)
        return self.seconds[k]

    def total(self, layers: list[Layer]) -> float:
        return float(self(*_mid_and_thickness(layers)).sum())


class ThicknessTimeModel:
    """Seconds of a layer at mid-height z and thickness t: between the calibrations at
    thicknesses `thicknesses` (ascending), linear in t, clamped outside them."""

    def __init__(self, thicknesses: list[float], models: list[LayerTimeModel]):
        self.thicknesses = np.asarray(thicknesses, dtype=float)
        self.models = models

    def __call__(self, mid_heights: np.ndarray, thicknesses: np.ndarray) -> np.ndarray:
        values = np.stack([m(mid_heights) for m in self.models])
        if len(self.models) == 1:
            return values[0]
        t = self.thicknesses
        k = np.clip(np.searchsorted(t, thicknesses) - 1, 0, len(t) - 2)
        w = np.clip((thicknesses - t[k]) / (t[k + 1] - t[k]), 0.0, 1.0)
        rows = np.arange(len(values[0]))
        return values[k, rows] * (1 - w) + values[k + 1, rows] * w

    def total(self, layers: list[Layer]) -> float:
        return float(self(*_mid_and_thickness(layers)).sum())


def _mid_and_thickness(layers: list[Layer]) -> tuple[np.ndarray, np.ndarray]:
    return (np.array([layer.slice_z for layer in layers]),
            np.array([layer.top - layer.bottom for layer in layers]))


def neighbour_mean(seconds: np.ndarray) -> np.ndarray:
    """Each layer's seconds averaged 1:2:1 with its neighbours' (both infill angles in every
    figure), the first layer (fixed, printed slower) left as it is."""
    out = np.array(seconds, dtype=float)
    rest = out[1:]
    if len(rest) >= 2:
        padded = np.r_[rest[0], rest, rest[-1]]
        out[1:] = 0.25 * padded[:-2] + 0.5 * padded[1:-1] + 0.25 * padded[2:]
    return out


def calibration_thicknesses(th_min: float, th_max: float) -> list[float]:
    """The uniform layer heights the time model is measured on."""
    return sorted({max(th_min, th_max / 2), th_max})


def per_layer_seconds(moves: np.ndarray, times: np.ndarray, layer_count: int
                      ) -> tuple[np.ndarray, float]:
    """Seconds of each layer's moves, and of the rest (start and end sequence, layer -1)."""
    layer = moves["layer"]
    inside = layer >= 0
    seconds = np.bincount(layer[inside], weights=times[inside], minlength=layer_count)
    return seconds[:layer_count], float(times[~inside].sum())


def fit_time_budget(schedule: Callable[[float, ThicknessTimeModel], list[Layer]],
                    reference: list[Layer], estimate: Callable[[list[Layer]], Estimated],
                    error: Callable[[list[Layer]], float], budget: float,
                    calibrations: list[tuple[float, list[Layer]]]) -> TimeFit:
    """The least-error schedule whose full estimate fits `budget` seconds.

    `schedule(model_budget, model)` chooses layers for a budget on the model's per-layer
    seconds, `reference` is a schedule that is a candidate itself (the paper's: when it fits
    and nothing chosen beats it, it is the answer), `estimate` slices and estimates a
    schedule in full, `error` is its staircase error, `calibrations` the (thickness, uniform
    layers) the model is measured on.
    """
    measured = estimate(reference)
    calibrations = sorted(calibrations, key=lambda c: c[0])
    model = ThicknessTimeModel([t for t, _ in calibrations], [
        LayerTimeModel(layers, neighbour_mean(estimate(layers).layer_seconds))
        for _, layers in calibrations])
    fits = [TimeFit(reference, measured, model.total(reference) + measured.overhead,
                    budget, 0)]
    model_budget = budget - measured.overhead
    # (model budget, full estimate, the model's seconds for the layers chosen)
    tried: list[tuple[float, float, float]] = []
    for attempt in range(1, ATTEMPTS + 1):
        layers = schedule(model_budget, model)
        done = estimate(layers)
        fits.append(TimeFit(layers, done, model.total(layers) + measured.overhead, budget,
                            attempt))
        tried.append((model_budget, done.total, fits[-1].predicted - measured.overhead))
        if fits[-1].met and budget - done.total <= SLACK * budget:
            break
        model_budget = _next_budget(tried, budget)
    met = [fit for fit in fits if fit.met]
    if not met:
        return min(fits, key=lambda fit: fit.estimated.total)
    return min(met, key=lambda fit: (error(fit.layers), -fit.attempts))


def _next_budget(tried: list[tuple[float, float, float]], budget: float) -> float:
    """The next model budget: between the nearest tries over and under the budget (secant),
    else the last one moved by its miss (cut by MARGIN when over), or by what the model
    missed the schedule by when that is more (the frontier moves in lumps, one layer more or
    less in a big section is 30 s on design_a, so a schedule can sit well under the model's
    budget and still be over in full)."""
    over = [t for t in tried if t[1] > budget]
    under = [t for t in tried if t[1] <= budget]
    if over and under:
        (b0, a0, _), (b1, a1, _) = max(under), min(over)
        if a1 > a0 and b1 > b0:
            return b0 + (b1 - b0) * (budget - a0) / (a1 - a0) * 0.98
    b, a, predicted = tried[-1]
    if a > budget:
        return min(b - MARGIN * (a - budget), predicted - MARGIN * (a - budget))
    return b - 0.9 * (a - budget)
