"""The dashboard's "before printing" figures for an upload, computed in a child process.

For an STL: slice it with the printer's profile and the chosen preset and overrides (exactly
what the job would run), and report layers, print time, filament and the paper's costs as
`adahost estimate` does, plus the layer-thickness plot `adahost preview --thickness` draws
(the paper's Figure 10, as SVG so it stays sharp on a phone). For G-code: the same figures
read from the file, without a plot. A child for the same reasons as slice_job: slicing is
CPU-bound and must not hold the daemon's GIL against the printers' streams.

The child prints one JSON object on success, or one line on stderr and exits 1.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from host.daemon.errors import BadRequest

TIMEOUT_S = 600.0


def estimate_in_subprocess(source: Path, kind: str, profile: str, preset: str,
                           overrides: list[str], plot: Path | None) -> dict[str, Any]:
    args = [sys.executable, "-m", "host.daemon.estimate_job", str(source), kind, profile,
            preset, str(plot or ""), *overrides]
    try:
        proc = subprocess.run(args, capture_output=True, text=True, timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        raise BadRequest(f"the estimate took longer than {TIMEOUT_S:g} s") from None
    if proc.returncode != 0:
        lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
        raise BadRequest(lines[-1] if lines else f"the estimate exited with {proc.returncode}")
    return json.loads(proc.stdout)


def _estimate(source: Path, kind: str, profile_name: str, preset_name: str, plot: str,
              overrides: list[str]) -> dict[str, Any]:
    from host.estimate_columns import (estimate_column, gcode_column, thickness_figure,
                                       thickness_text)
    from host.config import apply_overrides, load_preset, load_printer

    profile = load_printer(profile_name)
    settings = apply_overrides(load_preset(preset_name), overrides)
    if kind == "gcode":
        return {"kind": kind, "estimate": gcode_column(source, profile.machine, settings),
                "plot": None}
    from slicer.report.cost import filament_from_length
    from slicer.pipeline import slice_file

    result = slice_file(source, settings, profile.machine)
    filament = filament_from_length(result.stats.filament_mm, profile.machine.filament_diameter,
                                    settings.material_density)
    column = estimate_column(len(result.layers), thickness_text(result.layers),
                             float(result.move_times.sum()), filament, settings,
                             {"strategy": settings.strategy if settings.adaptive else "uniform"})
    if plot:
        thickness_figure(result.mesh, settings, Path(plot), source.name)
    return {"kind": kind, "estimate": column, "plot": bool(plot)}


def _main(argv: list[str]) -> int:
    source, kind, profile, preset, plot, *overrides = argv
    os.nice(10)  # the printers' streams come first
    try:
        out = _estimate(Path(source), kind, profile, preset, plot, overrides)
    except Exception as exc:  # the dashboard shows this line
        text = str(exc).strip().splitlines()
        print(text[0] if text else type(exc).__name__, file=sys.stderr)
        return 1
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(_main(sys.argv[1:]))
