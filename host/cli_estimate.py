"""`adahost estimate`, `adahost inspect` and `adahost preview`: know a print before printing it.

estimate: layers, print time (the motion model of slicer.estimate), filament, and the paper's
costs, uniform and adaptive side by side (its Tables 5 and 8 for your part), and the optimal
strategy's schedule at the paper's layer count beside them; a .gcode gets one column. inspect:
the predicted staircase and feature-height errors of the same schedules
(slicer.report.accuracy). preview: PNGs of chosen layers' toolpaths and the layer thickness plot.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from host.estimate_columns import (estimate_column, gcode_column, hms, thickness_figure,
                                   thickness_text)
from host.slice_options import (AdaptiveOpt, AxisOpt, LayerHeightOpt, OrientOpt, PresetOpt,
                                ProfileOpt, RegionOpt, RotateOpt, SetOpt, StrategyOpt, SupportOpt)

JsonOpt = Annotated[bool, typer.Option("--json", help="Print JSON for scripts instead of a table.")]
GCODE_SUFFIXES = (".gcode", ".gco", ".g", ".nc")


def _resolve(profile, preset, layer_height, axis, rotate, adaptive, strategy, regions, sets,
             support=None):
    """The printer and the (uniform, adaptive) settings pair from the common options."""
    from host.config import apply_overrides
    from host.slice_options import resolve_settings

    printer, settings = resolve_settings(profile, preset, layer_height, axis, rotate, adaptive,
                                         strategy, regions, sets, support=support)
    uniform = apply_overrides(settings, adaptive=False)
    adaptive_strategy = settings.strategy if settings.strategy != "uniform" else "paper"
    adaptive_settings = apply_overrides(settings, adaptive=True, strategy=adaptive_strategy)
    return printer, uniform, adaptive_settings


def _oriented(part: Path, mesh, machine, uniform, adaptive_settings, how: str | None):
    """(uniform, adaptive, choice): both schedules turned to the orientation --orient auto
    chooses for the adaptive settings (the ones printed), choice None without --orient."""
    from host.slice_options import oriented_settings

    turned, choice = oriented_settings(part, adaptive_settings, machine, how, mesh=mesh)
    if choice is None:
        return uniform, adaptive_settings, None
    update = {"axis": turned.axis, "rotate_deg": turned.rotate_deg}
    return uniform.model_copy(update=update), turned, choice


def _optimal_beside(adaptive_settings):
    """The optimal schedule to show beside the others (at the paper's layer count), unless the
    adaptive column is the optimal one already."""
    if adaptive_settings.strategy == "optimal":
        return None
    from host.config import apply_overrides

    return apply_overrides(adaptive_settings, strategy="optimal")


_ROWS = (("layers", "layers", "{}"), ("layer height (mm)", "layer_height_mm", "{}"),
         ("print time", "print_time", "{}"), ("filament (m)", "filament_m", "{:.2f}"),
         ("filament (g)", "filament_g", "{:.2f}"),
         ("  of it support (g)", "support_g", "{:.2f}"),
         ("  support print time", "support_time", "{}"),
         ("machine cost / h (Cmh)", "machine_cost_per_hour", "{:.3f}"),
         ("material (Cr)", "Cr", "{:.3f}"), ("machine (Cm)", "Cm", "{:.3f}"),
         ("printing (Cp = Cr + Cm)", "Cp", "{:.3f}"), ("labour (Cl)", "Cl", "{:.3f}"),
         ("total (Ct = Cp + Cl)", "Ct", "{:.3f}"),
         ("file's own estimate", "header_time", "{}"), ("dwell (G4) included", "dwell", "{}"),
         ("heat-up waits (not timed)", "heat_waits", "{}"))


def _table(title: str, columns: dict[str, dict[str, Any]]) -> str:
    names = list(columns)
    body = []
    for label, key, fmt in _ROWS:
        if not any(key in c for c in columns.values()):
            continue
        cells = [fmt.format(c[key]) if key in c else "-" for c in columns.values()]
        body.append((label, cells))
    width = max(len(label) for label, _ in body)
    cell_w = [max(len(n), *(len(cells[i]) for _, cells in body)) for i, n in enumerate(names)]
    lines = [title, " " * width + "  " + "  ".join(n.rjust(w) for n, w in zip(names, cell_w))]
    lines += [label.ljust(width) + "  " + "  ".join(c.rjust(w) for c, w in zip(cells, cell_w))
              for label, cells in body]
    return "\n".join(lines)


def estimate(part: Annotated[Path, typer.Argument(help="An STL to slice, or a G-code file.")],
             profile: ProfileOpt = "generic_marlin", preset: PresetOpt = "paper",
             layer_height: LayerHeightOpt = None, axis: AxisOpt = None, rotate: RotateOpt = None,
             adaptive: AdaptiveOpt = None, strategy: StrategyOpt = None,
             region: RegionOpt = None, set_: SetOpt = None, support: SupportOpt = None,
             orient_how: OrientOpt = None, as_json: JsonOpt = False) -> None:
    """Print time, filament and cost: uniform and adaptive side by side (one column for G-code)."""
    from host.slice_options import check_orient, orientation_summary

    printer, uniform, adaptive_settings = _resolve(profile, preset, layer_height, axis, rotate,
                                                   adaptive, strategy, region, set_, support)
    check_orient(orient_how, part)
    choice = None
    if part.suffix.lower() in GCODE_SUFFIXES:
        columns = {"G-code": gcode_column(part, printer.machine, adaptive_settings)}
    else:
        columns, choice = _stl_columns(part, printer.machine, uniform, adaptive_settings,
                                       orient_how)
    if as_json:
        out = {"part": str(part), "printer": printer.id, "currency": "USD", "columns": columns}
        if choice is not None:
            out["orientation"] = orientation_summary(choice)
        json.dump(out, sys.stdout, indent=2)
        print()
        return
    cur = "USD"
    print(_table(f"{part.name} on {printer.name} ({printer.id}); costs in {cur}", columns))
    if choice is not None:
        print(choice.describe())


def _stl_columns(part: Path, machine, uniform, adaptive_settings, how: str | None = None):
    """The uniform, adaptive (and optimal) columns, and the --orient auto choice (or None)."""
    from slicer.report.cost import filament_from_length
    from slicer.mesh import load_stl
    from slicer.pipeline import slice_mesh

    mesh = load_stl(part)
    uniform, adaptive_settings, choice = _oriented(part, mesh, machine, uniform,
                                                   adaptive_settings, how)
    columns = {}
    optimal = _optimal_beside(adaptive_settings)
    pairs = [("uniform", uniform), ("adaptive", adaptive_settings)]
    for label, settings in pairs + ([("optimal", optimal)] if optimal else []):
        result = slice_mesh(mesh, settings, machine)
        filament = filament_from_length(result.stats.filament_mm, machine.filament_diameter,
                                        settings.material_density)
        extra = None
        if settings.support != "off":
            from slicer.supports import support_usage

            used = support_usage(result.moves, result.move_times, machine, settings)
            extra = {"support_cm3": used.volume_cm3, "support_g": used.grams,
                     "support_time_s": used.seconds, "support_time": hms(used.seconds)}
        columns[label] = estimate_column(len(result.layers), thickness_text(result.layers),
                                         float(result.move_times.sum()), filament, settings,
                                         extra)
    return columns, choice


def inspect(part: Annotated[Path, typer.Argument(help="The STL to judge.")],
            profile: ProfileOpt = "generic_marlin", preset: PresetOpt = "paper",
            layer_height: LayerHeightOpt = None, axis: AxisOpt = None, rotate: RotateOpt = None,
            adaptive: AdaptiveOpt = None, strategy: StrategyOpt = None,
            region: RegionOpt = None, set_: SetOpt = None, support: SupportOpt = None,
            orient_how: OrientOpt = None,
            plot: Annotated[Optional[Path], typer.Option(
                "--plot", help="Write the accuracy plot to this PNG.")] = None,
            exact: Annotated[bool, typer.Option(
                "--exact", help="Also measure the staircase volume by slicer.report.staircase's exact "
                "method (symmetric differences of the sections, ~20x slower) as a check.")] = False,
            as_json: JsonOpt = False) -> None:
    """Predicted dimensional accuracy of the uniform and adaptive schedules, before printing."""
    from slicer.report.accuracy import compare
    from slicer.mesh import load_stl, orient, place_on_bed
    from slicer.schedule import build_schedule

    from host.slice_options import check_orient, orientation_summary

    printer, uniform, adaptive_settings = _resolve(profile, preset, layer_height, axis, rotate,
                                                   adaptive, strategy, region, set_, support)
    check_orient(orient_how, part)
    raw = load_stl(part)
    uniform, adaptive_settings, choice = _oriented(part, raw, printer.machine, uniform,
                                                   adaptive_settings, orient_how)
    mesh = place_on_bed(orient(raw, uniform.axis, uniform.rotate_deg), printer.machine)
    schedules = {"uniform": build_schedule(mesh, uniform),
                 "adaptive": build_schedule(mesh, adaptive_settings)}
    optimal = _optimal_beside(adaptive_settings)
    if optimal is not None:
        schedules["optimal"] = build_schedule(mesh, optimal)
    reports = compare(mesh, schedules)
    support = None
    if uniform.support != "off":
        from slicer.orient import support_volume

        support, _ = support_volume(raw, uniform, printer.machine, uniform.axis,
                                    uniform.rotate_deg)
    sections = None
    if exact:
        from slicer.report.staircase import staircase_error

        sections = {label: staircase_error(mesh, layers, method="exact").total
                    for label, layers in schedules.items()}
    if plot is not None:
        from slicer.report.preview import plot_accuracy

        plot_accuracy(reports, plot, title=f"{part.name}: predicted staircase and feature errors")
    if as_json:
        summaries = [r.summary() for r in reports]
        for summary in summaries:
            if sections:
                summary["volume_sections_mm3"] = sections[summary["label"]]
        out = {"part": str(part), "reports": summaries}
        if support is not None:
            out["support_mm3"] = support
        if choice is not None:
            out["orientation"] = orientation_summary(choice)
        json.dump(out, sys.stdout, indent=2)
        print()
        return
    print(_accuracy_table(part.name, reports, sections))
    if choice is not None:
        print(choice.describe())
    if support is not None:
        print(f"support region ({uniform.support}, planned at {uniform.layer_height:g} mm layers): "
              f"{support:.0f} mm³")
    if plot is not None:
        print(f"plot written to {plot}")


def _accuracy_table(name: str, reports, sections: dict[str, float] | None = None) -> str:
    rows = [("layers", lambda r: f"{r.layer_count}"),
            ("staircase volume (mm³)", lambda r: f"{r.volume_mm3:.2f}"),
            ("  per mm of height (mm³/mm)", lambda r: f"{r.volume_per_mm:.3f}")]
    if sections:
        rows.append(("  from the sections (mm³)", lambda r: f"{sections[r.label]:.2f}"))
    rows += [("cusp height max (mm)", lambda r: f"{r.cusp_max:.4f}"),
             ("cusp height mean (mm)", lambda r: f"{r.cusp_mean:.4f}"),
             ("feature height error max (mm)", lambda r: f"{r.feature_error_max:.4f}")]
    for k in range(3):
        rows.append((f"worst Z range {k + 1} (mm: mm³/mm)", lambda r, k=k: (
            f"{r.worst[k].z0:.1f}-{r.worst[k].z1:.1f}: {r.worst[k].volume_per_mm:.2f}"
            if k < len(r.worst) else "-")))
    cells = [[fn(r) for r in reports] for _, fn in rows]
    width = max(len(label) for label, _ in rows)
    cw = [max(len(r.label), *(len(c[i]) for c in cells)) for i, r in enumerate(reports)]
    out = [f"{name}: predicted accuracy (mid-layer sections)",
           " " * width + "  " + "  ".join(r.label.rjust(w) for r, w in zip(reports, cw))]
    out += [label.ljust(width) + "  " + "  ".join(c.rjust(w) for c, w in zip(row, cw))
            for (label, _), row in zip(rows, cells)]
    features = reports[0].features
    if features:
        out += ["", "horizontal features (z, area) and their height error (mm):"]
        for i, f in enumerate(features):
            errs = "  ".join(f"{r.label} {r.features[i].error:+.3f}" for r in reports)
            out.append(f"  z {f.z:8.3f}  {f.area:9.1f} mm²  {errs}")
    return "\n".join(out)


def preview(part: Annotated[Path, typer.Argument(help="An STL to slice, or a G-code file.")],
            output: Annotated[Path, typer.Option("--output", "-o",
                                                 help="PNG for the toolpaths.")] = Path(
                "preview.png"),
            layers: Annotated[str, typer.Option(
                "--layers", help="Layers to draw: indices, percentages, 'last'; e.g. "
                "0,25%,50%,last.")] = "0,25%,50%,last",
            thickness: Annotated[Optional[Path], typer.Option(
                "--thickness", help="Also write the layer thickness plot to this PNG.")] = None,
            travel: Annotated[bool, typer.Option("--travel/--no-travel",
                                                 help="Draw travel moves.")] = True,
            profile: ProfileOpt = "generic_marlin", preset: PresetOpt = "paper",
            layer_height: LayerHeightOpt = None, axis: AxisOpt = None, rotate: RotateOpt = None,
            adaptive: AdaptiveOpt = None, strategy: StrategyOpt = None,
            region: RegionOpt = None, set_: SetOpt = None, support: SupportOpt = None,
            orient_how: OrientOpt = None) -> None:
    """PNG previews: chosen layers' walls, skin, infill and travel; the layer thickness plot."""
    from host.errors import BadInput
    from host.slice_options import check_orient, oriented_settings, resolve_settings
    from slicer.report.preview import pick_layers, plot_toolpaths

    printer, settings = resolve_settings(profile, preset, layer_height, axis, rotate, adaptive,
                                         strategy, region, set_, support=support)
    check_orient(orient_how, part)
    if part.suffix.lower() in GCODE_SUFFIXES:
        from slicer.gcode_reader import read_moves

        moves, _ = read_moves(part)
        count = int(moves["layer"].max()) + 1 if len(moves) else 0
        heights = None
        schedule = result = None
    else:
        from slicer.pipeline import slice_file

        settings, choice = oriented_settings(part, settings, printer.machine, orient_how)
        if choice is not None:
            print(choice.describe())
        result = slice_file(part, settings, printer.machine)
        moves, count = result.moves, len(result.layers)
        heights = {i: layer.top for i, layer in enumerate(result.layers)}
        schedule = result.layers
    if count == 0:
        raise BadInput(f"{part}: no layers to preview")
    try:
        chosen = pick_layers(layers, count)
    except ValueError as exc:
        raise BadInput(f"--layers: {exc}") from None
    plot_toolpaths(moves, chosen, output, heights, title=part.name, travel=travel)
    print(f"toolpaths of layers {', '.join(map(str, chosen))} written to {output}")
    if thickness is not None:
        if schedule is None:
            raise BadInput("--thickness needs an STL (a G-code file has no schedule)")
        thickness_figure(result.mesh, settings, thickness, part.name)
        print(f"layer thickness plot written to {thickness}")


def register(app: typer.Typer) -> None:
    app.command("estimate")(estimate)
    app.command("inspect")(inspect)
    app.command("preview")(preview)
