#!/usr/bin/env python3
"""The layer schedule on every shared model: layer counts, cost, staircase error.

Per model and strategy (uniform, paper, cusp, combined): the layer count, the time to compute
the schedule (best of 3), that time as a share of slicing the part with uniform layers through
the whole pipeline, the whole pipeline's time with that schedule (the paper's Table 3 compares
these: +2 %; more layers cost more walls and infill, not only the schedule), the estimated print
time of the sliced job, and the staircase error (slicer.staircase, exact method: volume between
the part and its layer prisms, total and per mm of height) with its ratio to uniform.
Usage: .venv/bin/python bench/bench_schedule.py [--no-slice] [--method exact|area] [STL ...]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from host.config import load_printer  # noqa: E402
from slicer.mesh import load_stl, orient, place_on_bed  # noqa: E402
from slicer.schedule import build_schedule  # noqa: E402
from slicer.settings import SliceSettings  # noqa: E402
from slicer.staircase import staircase_error  # noqa: E402

MODELS = ROOT.parent / "shared" / "models"
STRATEGIES = ("uniform", "paper", "cusp", "combined")
REPEATS = 3


def settings_for(strategy: str) -> SliceSettings:
    return SliceSettings(adaptive=strategy != "uniform",
                         strategy=strategy if strategy != "uniform" else "paper")


def best_of(fn, repeats=REPEATS):
    best, value = float("inf"), None
    for _ in range(repeats):
        start = time.perf_counter()
        value = fn()
        best = min(best, time.perf_counter() - start)
    return best, value


def slice_seconds(mesh, settings, machine):
    """Full pipeline time and estimated print time for the part sliced with `settings`."""
    from slicer.pipeline import slice_mesh

    start = time.perf_counter()
    result = slice_mesh(mesh, settings, machine)
    return time.perf_counter() - start, result.stats.time_s


def hms(seconds: float) -> str:
    h, rest = divmod(int(round(seconds)), 3600)
    return f"{h}h{rest // 60:02d}m"


def bench(path: Path, machine, do_slice: bool, method: str) -> None:
    raw = load_stl(path)
    mesh = place_on_bed(orient(raw), machine)
    print(f"\n{path.stem}: {mesh.facet_count} facets, {mesh.extents[2]:.2f} mm tall")
    base_slice = base_error = None
    if do_slice:
        base_slice, base_print = slice_seconds(raw, settings_for("uniform"), machine)
        print(f"  uniform slicing (whole pipeline): {base_slice:.2f} s, "
              f"estimated print {hms(base_print)}")
    print(f"  {'strategy':<9} {'layers':>6} {'schedule s':>10} {'% of slice':>10} "
          f"{'slice s':>7} {'print':>7} {'stair mm3':>9} {'mm3/mm':>7} {'vs unif':>7}")
    for strategy in STRATEGIES:
        settings = settings_for(strategy)
        seconds, layers = best_of(lambda: build_schedule(mesh, settings))
        share = f"{100 * seconds / base_slice:9.2f}%" if base_slice else f"{'-':>10}"
        printed, sliced = "-", "-"
        if do_slice and strategy != "uniform":
            whole, printing = slice_seconds(raw, settings, machine)
            printed, sliced = hms(printing), f"{whole:.2f}"
        elif do_slice:
            printed, sliced = hms(base_print), f"{base_slice:.2f}"
        report = staircase_error(mesh, layers, method=method)
        if strategy == "uniform":
            base_error = report.total
        ratio = report.total / base_error if base_error else float("nan")
        print(f"  {strategy:<9} {len(layers):>6} {seconds:>10.3f} {share} {sliced:>7} {printed:>7} "
              f"{report.total:>9.2f} {report.per_mm:>7.3f} {ratio:>7.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("stls", nargs="*", type=Path)
    parser.add_argument("--no-slice", action="store_true",
                        help="skip the full-pipeline slicing (no % of slice, no print time)")
    parser.add_argument("--method", choices=("exact", "area"), default="exact")
    args = parser.parse_args()
    paths = args.stls or sorted(MODELS.glob("*.stl"))
    if not paths:
        print(f"no models: {MODELS} is absent; pass STL paths")
        return
    machine = load_printer("generic_marlin").machine
    for path in paths:
        bench(path, machine, not args.no_slice, args.method)


if __name__ == "__main__":
    main()
