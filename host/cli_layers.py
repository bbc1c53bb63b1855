"""`adahost layers part.stl`: the layer schedule, without slicing the rest.

Prints the layer count, min/max/mean thickness and the count per reason, beside the uniform
schedule of the same part; `--plot layers.png` draws the paper's Figure 10, `--json` prints one
object for scripts (with every layer when `--all` is given too).
"""
from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Annotated, Optional

import typer

from host.slice_options import (DEFAULT_PRESET, DEFAULT_PROFILE, AdaptiveOpt, AxisOpt,
                                LayerHeightOpt, PresetOpt, ProfileOpt, RegionOpt, RotateOpt,
                                SetOpt, StrategyOpt, resolve_settings)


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
    plot: Annotated[Optional[Path], typer.Option(
        "--plot", metavar="PNG", help="Draw Figure 10 (thickness against Z, uniform beside "
        "adaptive, with the part's silhouette) to this file.", show_default=False)] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    all_layers: Annotated[bool, typer.Option(
        "--all", help="With --json: every layer too.")] = False,
) -> None:
    from slicer.mesh import load_stl, orient, place_on_bed
    from slicer.schedule import plan_schedule

    printer, settings = resolve_settings(profile, preset, layer_height, axis, rotate, adaptive,
                                         strategy, region, set_)
    if plot is not None:
        from host.files import check_plot_path

        plot = check_plot_path(plot, "--plot")
    mesh = place_on_bed(orient(load_stl(stl), settings.axis, settings.rotate_deg),
                        printer.machine)
    plan = plan_schedule(mesh, settings)
    uniform = plan_schedule(mesh, settings.model_copy(update={"adaptive": False}))
    summary = schedule_summary(plan, uniform.layers)
    summary["part"] = stl.name
    if all_layers:
        summary["layers"] = [[layer.bottom, layer.top, layer.reason] for layer in plan.layers]
    if plot is not None:
        summary["plot"] = str(_plot(plot, mesh, plan, uniform.layers, stl.name))
    if as_json:
        print(json.dumps(summary))
    else:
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
    if "plot" in summary:
        print(f"plot: {summary['plot']}")
