"""`adahost layers part.stl`: the layer schedule, without slicing the rest.

Prints the layer count, min/max/mean thickness and the count per reason, beside the uniform
schedule of the same part; `--plot layers.png` draws the paper's Figure 10, `--json` prints one
object for scripts (with every layer when `--all` is given too). The optimal strategy's budgets
(`--layers`, `--time`, `--max-cusp`, `--max-error`) choose its schedule; `--time` slices the
part to estimate it. `--pareto curve.png` slices every strategy and draws staircase error
against estimated time (slicer.report.pareto); with `--json` the points are in the object.
"""
from __future__ import annotations

import json
import sys
from collections import Counter
from pathlib import Path
from typing import Annotated, Optional

import typer

from host.slice_options import (DEFAULT_PRESET, DEFAULT_PROFILE, AdaptiveOpt, AxisOpt,
                                LayerHeightOpt, OrientOpt, PresetOpt, ProfileOpt, RegionOpt,
                                RotateOpt, SetOpt, StrategyOpt, SupportOpt, resolve_settings)
from host.slice_options import (LayersBudgetOpt, MaxCuspOpt, MaxErrorOpt, TimeBudgetOpt,
                                budget_sets)


def register(app: typer.Typer) -> None:
    app.command("layers", help="Show the layer schedule of an STL (and plot it with --plot).")(
        layers_command)


def layers_command(
    stl: Annotated[Path, typer.Argument(help="The part (ASCII or binary STL).",
                                        show_default=False)],
    profile: ProfileOpt = DEFAULT_PROFILE,
    preset: PresetOpt = DEFAULT_PRESET,
    layer_height: LayerHeightOpt = None,
    axis: AxisOpt = None,
    rotate: RotateOpt = None,
    adaptive: AdaptiveOpt = None,
    strategy: StrategyOpt = None,
    region: RegionOpt = None,
    set_: SetOpt = None,
    support: SupportOpt = None,
    orient_how: OrientOpt = None,
    plot: Annotated[Optional[Path], typer.Option(
        "--plot", metavar="PNG", help="Draw Figure 10 (thickness against Z, uniform beside "
        "adaptive, with the part's silhouette) to this file.", show_default=False)] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    all_layers: Annotated[bool, typer.Option(
        "--all", help="With --json: every layer too.")] = False,
    layers: LayersBudgetOpt = None,
    time_budget: TimeBudgetOpt = None,
    max_cusp: MaxCuspOpt = None,
    max_error: MaxErrorOpt = None,
    pareto: Annotated[Optional[Path], typer.Option(
        "--pareto", metavar="PNG", help="Slice every strategy and draw staircase error against "
        "estimated print time, the optimal curve and this schedule marked.",
        show_default=False)] = None,
) -> None:
    from slicer.mesh import load_stl, orient, place_on_bed
    from slicer.schedule import plan_schedule

    sets = list(set_ or ()) + budget_sets(layers, time_budget, max_cusp, max_error)
    printer, settings = resolve_settings(profile, preset, layer_height, axis, rotate, adaptive,
                                         strategy, region, sets, support=support)
    from host.files import check_plot_path
    from host.slice_options import check_orient, orientation_summary, oriented_settings

    check_orient(orient_how, stl)

    if plot is not None:
        plot = check_plot_path(plot, "--plot")
    if pareto is not None:
        pareto = check_plot_path(pareto, "--pareto")
    raw = load_stl(stl)
    settings, choice = oriented_settings(stl, settings, printer.machine, orient_how, mesh=raw)
    mesh = place_on_bed(orient(raw, settings.axis, settings.rotate_deg), printer.machine)
    timed = settings.strategy == "optimal" and settings.target_time_s is not None
    # with a time budget the schedule comes from slicing (below); the plan gives the rest
    plan = plan_schedule(mesh, settings.model_copy(update={"target_time_s": None})
                         if timed else settings)
    time_fit = None
    if timed:
        from dataclasses import replace

        from slicer.pipeline import slice_mesh

        time_fit = slice_mesh(raw, settings, printer.machine).time_fit
        plan = replace(plan, layers=time_fit.layers)
    from host.slice_options import budget_notes

    for note in budget_notes(settings, len(plan.layers)):
        print(f"adahost: note: {note}", file=sys.stderr)
    uniform = plan_schedule(mesh, settings.model_copy(update={"adaptive": False}))
    summary = schedule_summary(plan, uniform.layers)
    summary["part"] = stl.name
    if choice is not None:
        summary["orientation"] = orientation_summary(choice)
    if all_layers:
        summary["layers"] = [[layer.bottom, layer.top, layer.reason] for layer in plan.layers]
    if time_fit is not None:
        summary["time_budget"] = {"budget_s": time_fit.budget, "met": time_fit.met,
                                  "estimated_s": time_fit.estimated.total,
                                  "model_s": time_fit.predicted}
    if plot is not None:
        summary["plot"] = str(_plot(plot, mesh, plan, uniform.layers, stl.name))
    if pareto is not None:
        summary["pareto"] = _pareto(pareto, raw, settings, printer.machine, stl.name)
    if as_json:
        print(json.dumps(summary))
    else:
        if choice is not None:
            print(choice.describe())
        _print(summary, plan)


def schedule_summary(plan, uniform_layers) -> dict:
    """The figures `adahost layers` prints (also for the inspector and the bench)."""
    import numpy as np

    t = np.array([layer.thickness for layer in plan.layers])
    return {
        "strategy": plan.strategy,
        "layers": len(plan.layers),
        "uniform_layers": len(uniform_layers),
        "height": plan.layers[-1].top,
        "min": float(t.min()), "max": float(t.max()), "mean": float(t.mean()),
        "reasons": dict(Counter(layer.reason for layer in plan.layers).most_common()),
        "feature_heights": [float(z) for z in plan.boundaries[1:-1]],
        "merged": [{"z": m.z, "into": m.into} for m in plan.merges],
    }


def _plot(path: Path, mesh, plan, uniform_layers, name: str) -> Path:
    import numpy as np

    from slicer.contours import section_areas
    from slicer.report.layer_plot import save_figure_10

    top = plan.layers[-1].top
    z = np.linspace(0.0, top, 600)
    z = np.clip(z, 1e-4, top - 1e-4)
    try:
        return save_figure_10(path, uniform_layers, plan.layers, z, section_areas(mesh, z),
                              title=name, adaptive_label=f"adaptive ({plan.strategy})")
    except OSError as exc:
        raise OSError(exc.errno, f"cannot write the plot: {exc.strerror}", str(path)) from None


def _pareto(path: Path, raw, settings, machine, name: str) -> dict:
    from slicer.report.pareto import pareto, save_pareto

    label = settings.strategy if settings.adaptive else f"uniform {settings.layer_height:g}"
    data = pareto(raw, settings, machine, chosen_name=f"chosen: {label}")
    try:
        save_pareto(path, data, f"{name}: staircase error against print time")
    except OSError as exc:
        raise OSError(exc.errno, f"cannot write the plot: {exc.strerror}", str(path)) from None
    data["plot"] = str(path)
    return data


def _print(summary: dict, plan) -> None:
    reasons = ", ".join(f"{k} {v}" for k, v in summary["reasons"].items())
    print(f"{summary['part']}: {summary['layers']} layers ({summary['strategy']}), "
          f"uniform {summary['uniform_layers']}, height {summary['height']:.3f} mm")
    print(f"thickness: min {summary['min']:.4f}  max {summary['max']:.4f}  "
          f"mean {summary['mean']:.4f} mm")
    print(f"reasons: {reasons}")
    heights = summary["feature_heights"]
    if heights:
        shown = ", ".join(f"{z:.3f}" for z in heights[:12]) + (" ..." if len(heights) > 12 else "")
        print(f"boundaries kept on {len(heights)} feature/region heights: {shown}")
    for m in summary["merged"]:
        print(f"merged: flat face at z={m['z']:.4f} into the boundary at {m['into']:.4f} "
              "(closer than th_min)")
    if "time_budget" in summary:
        fit = summary["time_budget"]
        print(f"time budget {fit['budget_s'] / 60:.1f} min: estimated {fit['estimated_s'] / 60:.1f}"
              f" min ({'met' if fit['met'] else 'NOT met: the fastest schedule tried'}), the "
              f"per-layer model said {fit['model_s'] / 60:.1f} min")
    if "plot" in summary:
        print(f"plot: {summary['plot']}")
    if "pareto" in summary:
        data = summary["pareto"]
        print(f"{'schedule':<22} {'layers':>6} {'time':>9} {'error mm3':>10} {'error %':>8}")
        for p in data["points"] + [data["chosen"]]:
            print(f"{p['name']:<22} {p['layers']:>6} {p['time_s'] / 60:>7.1f} m "
                  f"{p['error_mm3']:>10.3f} {p['error_pct']:>8.4f}")
        print(f"optimal curve: {len(data['optimal'])} points (model times); "
              f"pareto plot: {data['plot']}")
