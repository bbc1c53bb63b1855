"""The figures of an estimate, shared by `adahost estimate` and the dashboard's upload form
(host.daemon.estimate_job), so both show the same numbers for the same file: one column of
layers, print time, filament and the paper's costs per schedule or G-code file, and the
paper's Figure 10 (uniform beside adaptive layer thickness with the part's silhouette).

Heavy imports stay inside the functions: the CLI imports this module to build `--help`.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any


def hms(seconds: float) -> str:
    s = round(seconds)
    return f"{s // 3600} h {s % 3600 // 60:02d} min {s % 60:02d} s"


def thickness_text(layers) -> str:
    """The layers' thickness as one figure, or the range `lo-hi` when they differ."""
    t = [layer.thickness for layer in layers]
    lo, hi = f"{min(t):.3g}", f"{max(t):.3g}"
    return lo if lo == hi else f"{lo}-{hi}"


def estimate_column(layers: int, thickness: str, seconds: float, filament, settings,
                    extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """One column: counts, time, filament (slicer.report.cost.Filament) and costs."""
    from slicer.report.cost import part_cost

    cost = part_cost(seconds, filament.grams, settings)
    column = {"layers": layers, "layer_height_mm": thickness, "print_time_s": seconds,
              "print_time": hms(seconds), "filament_m": filament.length_m,
              "filament_cm3": filament.volume_cm3, "filament_g": filament.grams,
              "machine_cost_per_hour": cost.machine_per_hour, "Cr": cost.material,
              "Cm": cost.machine, "Cp": cost.printing, "Cl": cost.labour, "Ct": cost.total}
    column.update(extra or {})
    return column


def gcode_column(part: Path, machine, settings) -> dict[str, Any]:
    """The column of a G-code file: its moves timed by slicer.estimate's motion model."""
    from slicer.estimate import plan_moves
    from slicer.gcode_reader import read_moves
    from slicer.report.cost import filament_used

    moves, meta = read_moves(part)
    plan = plan_moves(moves, machine, stops=meta.stops)
    seconds = plan.total + meta.dwell_s
    filament = filament_used(moves, machine.filament_diameter, settings.material_density)
    layers = meta.layers or len(set(moves["layer"][moves["layer"] >= 0].tolist()))
    dz = sorted({round(float(z), 4) for z in moves["z"][moves["layer"] >= 0]})
    steps = [b - a for a, b in zip(dz, dz[1:]) if b - a > 1e-6]
    thickness = (f"{min(steps):.3g}-{max(steps):.3g}" if steps and max(steps) - min(steps) > 1e-6
                 else f"{steps[0]:.3g}" if steps else "-")
    extra = {"dwell": hms(meta.dwell_s), "heat_waits": meta.heat_waits,
             "header_time": hms(meta.header_time_s) if meta.header_time_s else "-",
             "moves": int(len(moves)), "arcs": meta.arcs}
    return estimate_column(layers, thickness, seconds, filament, settings, extra)


def thickness_figure(mesh, settings, path: Path, title: str) -> None:
    """The paper's Figure 10 (slicer.report.layer_plot): uniform beside adaptive with the silhouette."""
    import numpy as np

    from host.config import apply_overrides
    from slicer.contours import section_areas
    from slicer.report.layer_plot import save_figure_10
    from slicer.schedule import build_schedule

    uniform = build_schedule(mesh, apply_overrides(settings, adaptive=False))
    strategy = settings.strategy if settings.strategy != "uniform" else "paper"
    adaptive = build_schedule(mesh, apply_overrides(settings, adaptive=True, strategy=strategy))
    z = np.linspace(mesh.bounds[0, 2], mesh.bounds[1, 2], 400)[1:-1]
    save_figure_10(path, uniform, adaptive, z, section_areas(mesh, z), title=title,
                   adaptive_label=f"adaptive ({strategy})")
