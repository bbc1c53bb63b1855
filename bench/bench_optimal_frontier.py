#!/usr/bin/env python3
"""How little staircase error any schedule can have at the paper schedule's print time.

Issue 14 asks `--time <paper's estimate>` for at most 0.9 x the paper's error on design_a and a
sphere. Per part this prints:

- the paper schedule: layers, staircase error E_p ("facets" measure), full estimate T_p;
- the per-layer time model `--time` uses (slicer.time_budget.ThicknessTimeModel: uniform
  slicings, here at the `--calibrate` thicknesses, each layer's seconds averaged with its
  neighbours' for the alternating infill angle, a candidate interpolated by its thickness at
  its mid-height); its error against the full estimate on other schedules is printed;
- the frontier at budgets T_p x (1.00, 1.02, 1.04, 1.06) on candidate grids of th_min / GRID:
  the least error the lower convex hull allows (slicer.schedule.optimal.LayerGraph.hull_bound,
  a Lagrangian lower bound on every schedule over those candidates, given the time model), as
  a ratio to E_p, and the full estimate of the hull vertex under the budget (is the model
  right there?); then REPRICE rounds of scaling the model by height by that schedule's real
  over predicted seconds (2 mm windows) and bounding again: the model is then right to ~0.2 %
  where the frontier is, so that bound is the one to read;
- what `--time T_p` gives through the pipeline (the paper-calibrated model with up to 4 full
  estimates), as a ratio to E_p.

It is a bound under a time model, not a proof about the estimate: no schedule's real estimate
is bounded per layer (skin follows the neighbours, the angle the parity). The budgets above
T_p say how far off the model would have to be for 0.9 to be reachable.
Times are CPU seconds; the machine is shared.
Usage: .venv/bin/python bench/bench_optimal_frontier.py [--grids 2,4,8]
       [--calibrate 0.1,0.2] [--no-pipeline] [PART ...]   (PART: STL path or "sphere")
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from host.config import load_printer  # noqa: E402
from slicer.mesh import load_stl  # noqa: E402
from slicer.pipeline import _toolpaths, slice_mesh  # noqa: E402
from slicer.report.staircase import staircase_error  # noqa: E402
from slicer.settings import SliceSettings  # noqa: E402
from slicer.time_budget import (LayerTimeModel, ThicknessTimeModel, neighbour_mean,  # noqa: E402
                                per_layer_seconds)

MODELS = Path(os.environ.get("ADAHOST_SHARED_MODELS", ROOT.parent / "shared" / "models"))
BUDGETS = (1.00, 1.02, 1.04, 1.06)
REPRICE = 2  # rounds of re-pricing the model on the real estimate of its best schedule


def load_part(name: str):
    if name == "sphere":  # the tests' sphere: trimesh icosphere, 4 subdivisions, r 10 mm
        import trimesh

        path = Path(tempfile.gettempdir()) / "bench_frontier_sphere.stl"
        trimesh.creation.icosphere(subdivisions=4, radius=10.0).export(path)
        return "sphere r10", load_stl(path)
    return Path(name).stem, load_stl(name)


def layer_seconds(result) -> tuple[np.ndarray, float]:
    return per_layer_seconds(result.moves, result.move_times, len(result.layers))


def calibrated(raw, machine, thicknesses) -> ThicknessTimeModel:
    models = []
    for t in thicknesses:
        result = slice_mesh(raw, SliceSettings(adaptive=False, layer_height=t,
                                               first_layer_height=0.2), machine)
        models.append(LayerTimeModel(result.layers, neighbour_mean(layer_seconds(result)[0])))
    return ThicknessTimeModel(thicknesses, models)


def full_estimate(mesh, layers, settings, machine) -> tuple[float, np.ndarray]:
    """The full estimate of a schedule and its per-layer seconds."""
    def plain(_name, fn, *args, **kwargs):
        return fn(*args, **kwargs)

    run = _toolpaths(mesh, layers, settings, machine, plain)
    return float(run[4].sum()), per_layer_seconds(run[2], run[4], len(layers))[0]


def repriced(seconds: np.ndarray, mids: np.ndarray, layers, predicted: np.ndarray,
             real: np.ndarray, window: float = 2.0) -> np.ndarray:
    """Candidate seconds scaled by height by real / model seconds of a sliced schedule's
    `layers` (model seconds `predicted`, full-estimate seconds `real`, each averaged with its
    neighbours), summed over `window` mm about each height."""
    z = np.array([layer.slice_z for layer in layers])
    order = np.argsort(z)
    zs = z[order]
    cum_real = np.r_[0.0, np.cumsum(neighbour_mean(real)[order])]
    cum_model = np.r_[0.0, np.cumsum(predicted[order])]
    lo = np.searchsorted(zs, zs - window / 2)
    hi = np.searchsorted(zs, zs + window / 2, side="right")
    ratio = (cum_real[hi] - cum_real[lo]) / np.maximum(cum_model[hi] - cum_model[lo], 1e-12)
    return seconds * np.interp(mids, zs, ratio)


def bench(name: str, raw, machine, grids, thicknesses, pipeline: bool) -> None:
    from slicer.schedule import candidates
    from slicer.schedule.adaptive import paper_layers
    from slicer.schedule.build import schedule_portions
    from slicer.schedule.optimal import LayerGraph

    start = time.process_time()
    paper = slice_mesh(raw, SliceSettings(), machine)
    mesh = paper.mesh
    e_p, t_p = staircase_error(mesh, paper.layers).total, paper.stats.time_s
    overhead = layer_seconds(paper)[1]
    print(f"\n{name}: paper {len(paper.layers)} layers, staircase {e_p:.2f} mm³, "
          f"estimate {t_p:.0f} s")
    model = calibrated(raw, machine, thicknesses)
    checks = {"paper": paper}
    for label, settings in (("uniform 0.15", SliceSettings(adaptive=False, layer_height=0.15,
                                                           first_layer_height=0.2)),
                            ("optimal, paper's count", SliceSettings(strategy="optimal"))):
        checks[label] = slice_mesh(raw, settings, machine)
    errors = ", ".join(f"{label} {model.total(r.layers) + overhead - r.stats.time_s:+.0f} s "
                       f"({(model.total(r.layers) + overhead) / r.stats.time_s - 1:+.2%})"
                       for label, r in checks.items())
    print(f"  time model (uniform {', '.join(f'{t:g}' for t in thicknesses)} mm, neighbour "
          f"means) against the full estimate: {errors}")
    settings = SliceSettings(strategy="optimal")
    portions, probes, *_ = schedule_portions(mesh, settings)
    reference = paper_layers(portions, probes)
    default_grid = candidates.GRID
    try:
        for grid in grids:
            candidates.GRID = grid
            graph = LayerGraph(mesh, portions, probes, reference)
            mids = 0.5 * (graph.z[graph.i] + graph.z[graph.j])
            seconds = model(mids, graph.z[graph.j] - graph.z[graph.i])
            row = []
            for factor in BUDGETS:
                budget = factor * t_p - overhead
                bound = graph.hull_bound(seconds, budget)
                row.append(f"x{factor:.2f}: {bound / e_p:.3f}")
            best = graph.at_budget(seconds, t_p - overhead)
            real, real_layers = full_estimate(mesh, graph.layers(best), paper.settings, machine)
            print(f"  grid th_min/{grid:<2} ({len(graph.z)} nodes): hull bound / E_p at T_p "
                  + "  ".join(row) + f"; the best path at T_p: {best.error / e_p:.3f}, "
                  f"model {best.resource + overhead:.0f} s, full estimate {real:.0f} s "
                  f"({real / t_p - 1:+.2%})")
            for round_ in range(1, REPRICE + 1):
                # the model re-priced by height on the real estimate of its own best schedule:
                # accurate where the frontier is, so the bound there is the one to trust
                seconds = repriced(seconds, mids, graph.layers(best), seconds[best.edges],
                                   real_layers)
                bound = graph.hull_bound(seconds, t_p - overhead)
                best = graph.at_budget(seconds, t_p - overhead)
                real, real_layers = full_estimate(mesh, graph.layers(best), paper.settings,
                                                  machine)
                print(f"    re-priced on it ({round_}): hull bound / E_p at T_p {bound / e_p:.3f}; "
                      f"best path {best.error / e_p:.3f}, model {best.resource + overhead:.0f} s,"
                      f" full estimate {real:.0f} s ({real / t_p - 1:+.2%})")
    finally:
        candidates.GRID = default_grid
    if pipeline:
        timed = slice_mesh(raw, SliceSettings(strategy="optimal", target_time_s=t_p), machine)
        fit = timed.time_fit
        print(f"  --time {t_p:.0f} s (pipeline): staircase / E_p "
              f"{staircase_error(timed.mesh, timed.layers).total / e_p:.3f}, estimate "
              f"{timed.stats.time_s:.0f} s, {len(timed.layers)} layers, "
              f"{fit.attempts} tries kept")
    print(f"  ({time.process_time() - start:.0f} s CPU)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("parts", nargs="*")
    parser.add_argument("--grids", default="2,4,8")
    parser.add_argument("--calibrate", default="0.1,0.2")
    parser.add_argument("--no-pipeline", action="store_true")
    args = parser.parse_args()
    parts = args.parts or ["sphere", str(MODELS / "design_a.stl")]
    machine = load_printer("generic_marlin").machine
    grids = [int(g) for g in args.grids.split(",")]
    thicknesses = sorted(float(t) for t in args.calibrate.split(","))
    for part in parts:
        name, raw = load_part(part)
        bench(name, raw, machine, grids, thicknesses, not args.no_pipeline)


if __name__ == "__main__":
    main()
