"""`adahost slice part.stl -o part.gcode`: slice an STL to a G-code file.

A progress bar over the stages on stderr (when it is a terminal), then a summary table, or one
JSON object with `--json`. Errors are left to host/cli.py main(), which prints one line and
picks the exit code.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from host.slice_options import (DEFAULT_PRESET, DEFAULT_PROFILE, AdaptiveOpt, AxisOpt,
                                JobsOpt, LayerHeightOpt, PresetOpt, ProfileOpt, RegionOpt, RotateOpt,
                                OrientOpt, SetOpt, StrategyOpt, SupportOpt, orientation_summary,
                                oriented_settings,
                                resolve_settings)
from host.slice_options import (LayersBudgetOpt, MaxCuspOpt, MaxErrorOpt, TimeBudgetOpt,
                                budget_notes, budget_sets)

# the share of the bar the G-code text takes after the slicing stages
_GCODE_SHARE = 0.15


def register(app: typer.Typer) -> None:
    app.command("slice", help="Slice an STL to Marlin G-code (adaptive layers by default).")(
        slice_command)


def slice_command(
    stl: Annotated[Path, typer.Argument(help="The part to slice (ASCII or binary STL).",
                                        show_default=False)],
    output: Annotated[Optional[Path], typer.Option(
        "--output", "-o", help="Where the G-code goes (default: next to the STL, .gcode).",
        show_default=False)] = None,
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
    orient: OrientOpt = None,
    layers: LayersBudgetOpt = None,
    time_budget: TimeBudgetOpt = None,
    max_cusp: MaxCuspOpt = None,
    max_error: MaxErrorOpt = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object for scripts "
                                          "instead of the table.")] = False,
    jobs: JobsOpt = None,
) -> None:
    from host.files import check_output, check_part, write_gcode_file
    from host.job import interrupted_while_slicing
    from slicer.pipeline import slice_file

    check_part(stl, gcode_ok=False, any_suffix=True)
    sets = list(set_ or ()) + budget_sets(layers, time_budget, max_cusp, max_error)
    printer, settings = resolve_settings(profile, preset, layer_height, axis, rotate, adaptive,
                                         strategy, region, sets, support=support)
    settings, choice = oriented_settings(stl, settings, printer.machine, orient)
    out = output if output is not None else stl.with_suffix(".gcode")
    check_output(out, "--output")
    bar = _StageBar(enabled=not as_json and sys.stderr.isatty())
    try:
        with bar:
            result = slice_file(stl, settings, printer.machine, progress=bar.stage, jobs=jobs)
            lines = write_gcode_file(result, out, progress=bar.writing)
    except KeyboardInterrupt:
        raise interrupted_while_slicing(stl, bar.stage_name, "no G-code was written"
                                        ) from None
    summary = _summary(result, printer, out, lines)
    if choice is not None:
        summary["orientation"] = orientation_summary(choice)
    for warning in result.warnings:  # what will not print, said once each, also with --json
        print(f"adahost: warning: {warning}", file=sys.stderr)
    for note in budget_notes(settings, len(result.layers)):
        print(f"adahost: note: {note}", file=sys.stderr)
    if as_json:
        print(json.dumps(summary))
    else:
        _print_table(summary)


class _StageBar:
    """A rich progress bar over the stages; does nothing when disabled."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.progress = None
        self.task = None
        self.stage_name = "load"

    def __enter__(self) -> "_StageBar":
        if self.enabled:
            from rich.console import Console
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

            self.progress = Progress(TextColumn("{task.description:<10}"), BarColumn(),
                                     TextColumn("{task.percentage:>3.0f}%"), TimeElapsedColumn(),
                                     console=Console(stderr=True), transient=True)
            self.progress.start()
            self.task = self.progress.add_task("load", total=1.0)
        return self

    def __exit__(self, *exc) -> None:
        if self.progress is not None:
            self.progress.stop()

    def stage(self, name: str, fraction: float) -> None:
        self.stage_name = name
        if self.progress is not None:
            self.progress.update(self.task, description=name,
                                 completed=fraction * (1 - _GCODE_SHARE))

    def writing(self, fraction: float) -> None:
        self.stage_name = "gcode"
        if self.progress is not None:
            self.progress.update(self.task, description="gcode",
                                 completed=1 - _GCODE_SHARE + fraction * _GCODE_SHARE)


def _summary(result, printer, out: Path, lines: int) -> dict:
    s, stats = result.settings, result.stats
    return {
        "output": str(out),
        "source": result.source,
        "printer": printer.id,
        "schedule": s.strategy if s.adaptive else "uniform",
        "layers": stats.layer_count,
        "thickness_min_mm": round(stats.thickness_min, 4),
        "thickness_max_mm": round(stats.thickness_max, 4),
        "time_s": round(stats.time_s, 1),
        "filament_m": round(stats.filament_mm / 1000, 4),
        "filament_mm3": round(stats.filament_mm3, 1),
        "filament_g": round(stats.filament_g, 2),
        "bounds_min": [round(v, 3) for v in stats.bounds_min],
        "bounds_max": [round(v, 3) for v in stats.bounds_max],
        "moves": stats.move_count,
        "gcode_lines": lines,
        "facets": result.mesh.facet_count,
        "repairs": list(result.mesh.repairs),
        "warnings": list(result.warnings),
        "timings_s": {k: round(v, 4) for k, v in result.timings.items()},
        **_time_fit(result.time_fit),
    }


def _time_fit(fit) -> dict:
    """With --time: the budget, whether the full estimate met it, and the model's guess."""
    if fit is None:
        return {}
    return {"time_budget_s": round(fit.budget, 1), "time_budget_met": fit.met,
            "time_model_s": round(fit.predicted, 1), "time_attempts": fit.attempts}


def _hms(seconds: float) -> str:
    m, s = divmod(int(round(seconds)), 60)
    h, m = divmod(m, 60)
    return f"{h}h {m:02d}m {s:02d}s" if h else f"{m}m {s:02d}s"


def _print_table(summary: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"sliced {summary['source']}", show_header=False)
    table.add_column(style="bold")
    table.add_column()
    thick = (f"{summary['thickness_min_mm']:g}-{summary['thickness_max_mm']:g} mm"
             f" ({summary['schedule']})")
    rows = [("layers", str(summary["layers"])), ("thickness", thick),
            ("print time", _hms(summary["time_s"])),
            ("filament", f"{summary['filament_m']:.2f} m, {summary['filament_g']:.1f} g"),
            ("printer", summary["printer"]),
            ("lines", f"{summary['gcode_lines']:,}"),
            ("slicing", f"{sum(summary['timings_s'].values()):.2f} s")]
    if summary["repairs"]:
        rows.insert(0, ("repaired", "; ".join(summary["repairs"])))
    if summary["warnings"]:
        rows.insert(0, ("not printed", f"{len(summary['warnings'])} thin wall(s), see above"))
    if "time_budget_s" in summary:
        met = "met" if summary["time_budget_met"] else "NOT met: the fastest schedule tried"
        rows.insert(3, ("time budget", f"{_hms(summary['time_budget_s'])}, {met}; the "
                        f"per-layer model said {_hms(summary['time_model_s'])}"))
    if "orientation" in summary:
        o = summary["orientation"]
        rows.insert(0, ("orientation", f"axis {o['axis']}, rotate {o['rotate_deg']:g} deg "
                        f"(--orient auto: least support, {o['support_mm3']:.0f} mm3)"))
    for key, value in rows:
        table.add_row(key, value)
    Console().print(table)
    print(f"G-code written to {summary['output']}")  # plain print: a path is never cut short
