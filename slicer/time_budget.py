"""The optimal strategy's time budget: the least staircase error that prints in a given time.

The estimate (slicer.estimate) needs toolpaths, so it cannot price the thousands of candidate
layers the optimal schedule weighs. A per-layer time model stands in for it: the part is sliced
once with the paper's schedule, and a candidate layer is taken to cost what the calibration layer
at its mid-height cost. The printer lays lines at the print speed whatever the layer's thickness
(extrusion scales with thickness, speed does not), so a layer's time is set by its section: walls,
skin or sparse infill, travel. Start and end moves are a constant.

Where it is off: skin is solid over a fixed depth in mm, so a thinner layer near a top or bottom
surface is a skin layer as the calibration layer there was, but the skin band's edge moves by up
to a layer; corners slow down the same on every layer. The model's total is checked: the chosen
schedule is sliced and estimated in full, and if that exceeds the budget the model's budget is cut
by the overshoot (times `MARGIN`) and the schedule is chosen again, up to `ATTEMPTS` times (a
schedule well under the budget gets a try with more; between a try over and one under, the next
budget is their secant). Of
the schedules that fit, the one with the least error wins, the calibration schedule included: so
with the paper's time as the budget the answer is never worse than the paper's schedule.
(Measuring the model again on the schedule just sliced was tried: its thicker layers sample the
time coarser, and it did worse on design_a.) What
the model predicted and what the estimate said are both reported (`TimeFit`), so its accuracy is
visible on every run.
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
    """Seconds a layer at height z takes: the calibration layer's at that height."""

    def __init__(self, layers: list[Layer], seconds: np.ndarray):
        self.tops = np.array([layer.top for layer in layers])
        self.seconds = np.asarray(seconds, dtype=float)

    def __call__(self, mid_heights: np.ndarray) -> np.ndarray:
        k = np.clip(np.searchsorted(self.tops, mid_heights), 0, len(self.tops) - 1)
        return self.seconds[k]

    def total(self, layers: list[Layer]) -> float:
        return float(self(np.array([layer.slice_z for layer in layers])).sum())


def per_layer_seconds(moves: np.ndarray, times: np.ndarray, layer_count: int
                      ) -> tuple[np.ndarray, float]:
    """Seconds of each layer's moves, and of the rest (start and end sequence, layer -1)."""
    layer = moves["layer"]
    inside = layer >= 0
    seconds = np.bincount(layer[inside], weights=times[inside], minlength=layer_count)
    return seconds[:layer_count], float(times[~inside].sum())


def fit_time_budget(schedule: Callable[[float, LayerTimeModel], list[Layer]],
                    calibration: list[Layer], estimate: Callable[[list[Layer]], Estimated],
                    error: Callable[[list[Layer]], float], budget: float) -> TimeFit:
    """The least-error schedule whose full estimate fits `budget` seconds.

    `schedule(model_budget, model)` chooses layers for a budget on the model's per-layer
    seconds, `calibration` is the schedule the model is measured on (itself a candidate: when
    it fits and nothing chosen beats it, it is the answer), `estimate` slices and estimates a
    schedule in full, `error` is its staircase error.
    """
    measured = estimate(calibration)
    model = LayerTimeModel(calibration, measured.layer_seconds)
    fits = [TimeFit(calibration, measured, model.total(calibration) + measured.overhead,
                    budget, 0)]
    model_budget = budget - measured.overhead
    tried: list[tuple[float, float]] = []  # (model budget, full estimate)
    for attempt in range(1, ATTEMPTS + 1):
        layers = schedule(model_budget, model)
        done = estimate(layers)
        fits.append(TimeFit(layers, done, model.total(layers) + measured.overhead, budget,
                            attempt))
        tried.append((model_budget, done.total))
        if fits[-1].met and budget - done.total <= SLACK * budget:
            break
        model_budget = _next_budget(tried, budget)
    met = [fit for fit in fits if fit.met]
    if not met:
        return min(fits, key=lambda fit: fit.estimated.total)
    return min(met, key=lambda fit: (error(fit.layers), -fit.attempts))


def _next_budget(tried: list[tuple[float, float]], budget: float) -> float:
    """The next model budget: between the nearest tries over and under the budget (secant),
    else the last one moved by its miss (cut by MARGIN when over)."""
    over = [t for t in tried if t[1] > budget]
    under = [t for t in tried if t[1] <= budget]
    if over and under:
        (b0, a0), (b1, a1) = max(under), min(over)
        if a1 > a0 and b1 > b0:
            return b0 + (b1 - b0) * (budget - a0) / (a1 - a0) * 0.98
    b, a = tried[-1]
    return b - (MARGIN if a > budget else 0.9) * (a - budget)
