"""The trade-off between accuracy and print time: staircase error against estimated time.

Every fixed strategy is one point, sliced and estimated in full: uniform 0.1 / 0.15 / 0.2 mm,
paper, cusp, combined. The optimal strategy is a curve: the lower hull of (time, error) its
shortest paths reach as the price of a second goes from nothing to everything, timed by the
per-layer model measured on the uniform 0.1 and 0.2 mm slicings (slicer.time_budget's
ThicknessTimeModel), so the curve's times are the model's, not full estimates; the chosen schedule (the one `adahost layers` was asked for) is
sliced and estimated in full and marked.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

UNIFORM_HEIGHTS = (0.1, 0.15, 0.2)
FIXED = ("paper", "cusp", "combined")
CURVE_PRICES = 32


@dataclass(frozen=True)
class Point:
    name: str
    layers: int
    time_s: float
    error_mm3: float
    error_pct: float
    estimated: bool  # a full estimate (True) or the per-layer model's time (False)


def pareto(raw_mesh, settings, machine, chosen_name: str = "chosen") -> dict:
    """{"points": fixed strategies, "optimal": the curve, "chosen": the asked-for schedule}."""
    from slicer.pipeline import slice_mesh
    from slicer.report.staircase import staircase_error
    from slicer.schedule.adaptive import paper_layers
    from slicer.schedule.build import schedule_portions
    from slicer.schedule.optimal import LayerGraph
    from slicer.time_budget import (LayerTimeModel, ThicknessTimeModel, neighbour_mean,
                                    per_layer_seconds)

    def point(name, result) -> Point:
        err = staircase_error(result.mesh, result.layers).total
        return Point(name, len(result.layers), result.stats.time_s, err,
                     100 * err / abs(float(result.mesh.volume)), True)

    base = settings.model_copy(update={"target_layers": None, "target_time_s": None,
                                       "target_cusp": None, "target_error_pct": None})
    points, paper, calibrations = [], None, {}
    for h in UNIFORM_HEIGHTS:
        result = slice_mesh(raw_mesh, base.model_copy(update={"adaptive": False,
                                                              "layer_height": h}), machine)
        points.append(point(f"uniform {h:g}", result))
        if h in (min(UNIFORM_HEIGHTS), max(UNIFORM_HEIGHTS)):
            seconds, _ = per_layer_seconds(result.moves, result.move_times, len(result.layers))
            calibrations[h] = LayerTimeModel(result.layers, neighbour_mean(seconds))
    for name in FIXED:
        result = slice_mesh(raw_mesh, base.model_copy(update={"adaptive": True,
                                                              "strategy": name}), machine)
        points.append(point(name, result))
        if name == "paper":
            paper = result
    _, overhead = per_layer_seconds(paper.moves, paper.move_times, len(paper.layers))
    model = ThicknessTimeModel(sorted(calibrations), [calibrations[h]
                                                      for h in sorted(calibrations)])
    mesh = paper.mesh
    portions, probes, *_ = schedule_portions(mesh, base.model_copy(
        update={"adaptive": True, "strategy": "optimal"}))
    graph = LayerGraph(mesh, portions, probes, reference=paper_layers(portions, probes))
    bottom, top = graph.z[graph.i], graph.z[graph.j]
    layer_s = model(0.5 * (bottom + top), top - bottom)
    big = graph._big_price(layer_s)
    curve, seen = [], set()
    for s in graph.solve_many(np.r_[0.0, np.geomspace(big * 1e-9, big, CURVE_PRICES - 1)],
                              layer_s):
        if s.count not in seen:
            seen.add(s.count)
            curve.append(Point("optimal", s.count, s.resource + overhead, s.error,
                               100 * s.error / abs(float(mesh.volume)), False))
    curve.sort(key=lambda p: p.time_s)
    chosen = point(chosen_name, slice_mesh(raw_mesh, settings, machine))
    return {"points": [asdict(p) for p in points], "optimal": [asdict(p) for p in curve],
            "chosen": asdict(chosen)}


def save_pareto(path, data: dict, title: str):
    """Error against time: the fixed strategies as points, the optimal curve, the chosen one."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.5, 5), dpi=110)
    ax = fig.add_subplot(111)
    curve = data["optimal"]
    ax.plot([p["time_s"] / 60 for p in curve], [p["error_mm3"] for p in curve], "-o", ms=3,
            color="tab:green", label="optimal (model times)")
    for p in data["points"]:
        ax.scatter(p["time_s"] / 60, p["error_mm3"], s=30, zorder=3)
        ax.annotate(f"{p['name']} ({p['layers']})", (p["time_s"] / 60, p["error_mm3"]),
                    textcoords="offset points", xytext=(5, 4), fontsize=8)
    c = data["chosen"]
    ax.scatter(c["time_s"] / 60, c["error_mm3"], marker="*", s=160, color="red", zorder=4,
               label=f"{c['name']} ({c['layers']} layers)")
    ax.set_xlabel("estimated print time (min)")
    ax.set_ylabel("staircase error (mm³)")
    ax.set_yscale("log")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    return path
