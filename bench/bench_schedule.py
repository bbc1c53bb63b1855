#!/usr/bin/env python3
"""The layer schedule on every shared model: layer counts, cost, staircase error.

Per model and strategy (uniform, paper, cusp, combined): the layer count; the schedule's cost
on a freshly placed mesh whose facet table is built (slice_sections builds and shares it, so
this is what the schedule adds to a slicing), best of 3, and again on the same mesh (every
per-mesh table cached), as a share of slicing the part with uniform layers through the whole
pipeline (the paper's Table 3: +2 %); the first schedule in a fresh process ("cold", see
below) as a share of the first uniform slicing in a fresh process; the whole pipeline's time with that schedule
(more layers cost more walls and infill, not only the schedule) and the estimated print time;
the staircase error (slicer.report.staircase: volume between the part and its layer prisms) by the
"facets" method and the "exact" reference, their ratio, and each against uniform.
Times are CPU seconds of this process and of the workers it forks (slicer.forks; the machine
is shared, wall time would count others).

"cold" is what the schedule adds to a first slicing: a fresh process that has imported what
every slicing imports anyway (slicer.pipeline's modules) and has loaded the mesh and built its
facet table (the sections build it); the schedule's own lazy imports, first numpy calls and
per-mesh tables are counted. (numpy.ma is not imported first any more: since 2bcb125 no
slicing imports it, nor does any schedule, so one that did would pay its ~15 ms here.) The modules' bytecode is cached, as an installed
package has it (a private PYTHONPYCACHEPREFIX, filled by one run not counted; this
environment sets PYTHONDONTWRITEBYTECODE, under which every cold run also compiled them:
--cold-compile measures that way). Best of 2 fresh processes.
Usage: .venv/bin/python bench/bench_schedule.py [--no-slice] [--no-exact] [--samples N]
       [--strategies uniform,paper,optimal] [--cold-compile] [STL ...]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from host.config import load_printer  # noqa: E402
from slicer.intersect import facet_table  # noqa: E402
from slicer.mesh import load_stl, orient, place_on_bed  # noqa: E402
from slicer.schedule import build_schedule  # noqa: E402
from slicer.settings import SliceSettings  # noqa: E402
from slicer.report.staircase import staircase_error  # noqa: E402

MODELS = ROOT.parent / "shared" / "models"
STRATEGIES = ("uniform", "paper", "cusp", "combined", "optimal")
REPEATS = 3


def settings_for(strategy: str) -> SliceSettings:
    return SliceSettings(adaptive=strategy != "uniform",
                         strategy=strategy if strategy != "uniform" else "paper")


def cpu_seconds() -> float:
    """CPU seconds of this process and of its children that have ended (the slicing forks
    workers, slicer.forks: process_time alone would leave their share out; os.times counts
    in clock ticks, so this process's own share comes from process_time)."""
    t = os.times()
    return time.process_time() + t.children_user + t.children_system


def cpu(fn):
    start = cpu_seconds()
    value = fn()
    return cpu_seconds() - start, value


def schedule_cost(raw, machine, settings):
    """(best cost on a fresh mesh with its facet table built, best cost again, the layers)."""
    fresh = again = float("inf")
    layers = None
    for _ in range(REPEATS):
        mesh = place_on_bed(orient(raw), machine)
        facet_table(mesh)
        seconds, layers = cpu(lambda: build_schedule(mesh, settings))
        fresh = min(fresh, seconds)
        again = min(again, cpu(lambda: build_schedule(mesh, settings))[0])
    return fresh, again, layers


COLD = """
import sys, time
import slicer.pipeline  # what every slicing imports: the schedule's own imports are the rest
from host.config import load_printer
from slicer.intersect import facet_table
from slicer.mesh import load_stl, orient, place_on_bed
from slicer.schedule import build_schedule
from slicer.settings import SliceSettings
strategy = sys.argv[2]
mesh = place_on_bed(orient(load_stl(sys.argv[1])), load_printer("generic_marlin").machine)
facet_table(mesh)
settings = SliceSettings(adaptive=strategy != "uniform",
                         strategy=strategy if strategy != "uniform" else "paper")
start = time.process_time()
build_schedule(mesh, settings)
print(time.process_time() - start)
"""

COLD_SLICE = """
import os, sys, time
from host.config import load_printer
from slicer.mesh import load_stl
from slicer.settings import SliceSettings
machine = load_printer("generic_marlin").machine
raw = load_stl(sys.argv[1])
def cpu():
    t = os.times()  # with the forked workers' CPU (slicer.forks)
    return time.process_time() + t.children_user + t.children_system
start = cpu()
from slicer.pipeline import slice_mesh
slice_mesh(raw, SliceSettings(adaptive=False), machine)
print(cpu() - start)
"""


def _fresh(script: str, *args: str, compile_each: bool = False, runs: int = 2) -> float:
    """Least CPU seconds a script prints over `runs` fresh processes (see the module docstring:
    bytecode cached unless `compile_each`)."""
    import subprocess
    import tempfile

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    if not compile_each:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = str(Path(tempfile.gettempdir()) / "bench_schedule_pyc")
        runs += 1  # the first fills the cache

    def once() -> float:
        done = subprocess.run([sys.executable, "-c", script, *args], capture_output=True,
                              text=True, check=True, env=env)
        return float(done.stdout.split()[-1])

    times = [once() for _ in range(runs)]
    return min(times if compile_each else times[1:])


def cold_cost(path: Path, strategy: str, compile_each: bool = False) -> float:
    """CPU seconds of the first schedule in a fresh process (see the module docstring)."""
    return _fresh(COLD, str(path), strategy, compile_each=compile_each)


def cold_slice(path: Path, compile_each: bool = False) -> float:
    """CPU seconds of the first uniform slicing in a fresh process, its lazy imports included."""
    return _fresh(COLD_SLICE, str(path), compile_each=compile_each)


def slice_seconds(mesh, settings, machine):
    """Full pipeline CPU time and estimated print time for the part sliced with `settings`."""
    from slicer.pipeline import slice_mesh

    seconds, result = cpu(lambda: slice_mesh(mesh, settings, machine))
    return seconds, result.stats.time_s


def hms(seconds: float) -> str:
    h, rest = divmod(int(round(seconds)), 3600)
    return f"{h}h{rest // 60:02d}m"


def bench(path: Path, machine, do_slice: bool, do_exact: bool, samples: int,
          strategies=STRATEGIES, compile_each: bool = False) -> None:
    raw = load_stl(path)
    mesh = place_on_bed(orient(raw), machine)
    print(f"\n{path.stem}: {mesh.facet_count} facets, {mesh.extents[2]:.2f} mm tall")
    base_slice = None
    if do_slice:
        base_slice, base_print = min(slice_seconds(raw, settings_for("uniform"), machine)
                                     for _ in range(2))
        first_slice = cold_slice(path, compile_each)
        print(f"  uniform slicing (whole pipeline): {base_slice:.2f} s CPU, "
              f"estimated print {hms(base_print)}; in a fresh process {first_slice:.2f} s")
    print(f"  {'strategy':<9} {'layers':>6} {'sched ms':>8} {'% slice':>7} {'again ms':>8} "
          f"{'cold ms':>7} {'cold %':>6} "
          f"{'slice s':>7} {'print':>6} {'facets':>8} {'exact':>8} {'f/e':>5} "
          f"{'f/unif':>6} {'e/unif':>6}")
    base = {}
    timing = {}
    for strategy in strategies:
        settings = settings_for(strategy)
        fresh, again, layers = schedule_cost(raw, machine, settings)
        share = f"{100 * fresh / base_slice:6.2f}%" if base_slice else f"{'-':>7}"
        cold = cold_cost(path, strategy, compile_each)
        cold_share = f"{100 * cold / first_slice:5.2f}%" if base_slice else f"{'-':>6}"
        printed, sliced = "-", "-"
        if do_slice and strategy != "uniform":
            whole, printing = slice_seconds(raw, settings, machine)
            printed, sliced = hms(printing), f"{whole:.2f}"
        elif do_slice:
            printed, sliced = hms(base_print), f"{base_slice:.2f}"
        t_facets, facets = cpu(lambda: staircase_error(mesh, layers, "facets").total)
        t_exact, exact = cpu(lambda: staircase_error(mesh, layers, "exact", samples).total) \
            if do_exact else (float("nan"), float("nan"))
        timing[strategy] = (t_facets, t_exact)
        if strategy == "uniform":
            base = {"facets": facets, "exact": exact}
        print(f"  {strategy:<9} {len(layers):>6} {1e3 * fresh:>8.1f} {share} {1e3 * again:>8.1f} "
              f"{1e3 * cold:>7.1f} {cold_share} "
              f"{sliced:>7} {printed:>6} {facets:>8.2f} {exact:>8.2f} {facets / exact:>5.3f} "
              f"{facets / base['facets']:>6.2f} {exact / base['exact']:>6.2f}")
    t_f, t_e = timing["uniform"]
    print(f"  staircase mm³; on the uniform layers 'facets' took {t_f:.2f} s, "
          f"'exact' ({samples} samples a layer) {t_e:.2f} s CPU")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("stls", nargs="*", type=Path)
    parser.add_argument("--no-slice", action="store_true",
                        help="skip the full-pipeline slicing (no %% of slice, no print time)")
    parser.add_argument("--no-exact", action="store_true",
                        help="skip the exact staircase (symmetric differences, the slow one)")
    parser.add_argument("--samples", type=int, default=4,
                        help="section heights per layer for the exact staircase (default 4)")
    parser.add_argument("--strategies", default=",".join(STRATEGIES),
                        help="comma-separated, uniform first (default: all)")
    parser.add_argument("--cold-compile", action="store_true",
                        help="cold runs compile every module (no bytecode cache)")
    args = parser.parse_args()
    paths = args.stls or sorted(MODELS.glob("*.stl"))
    if not paths:
        print(f"no models: {MODELS} is absent; pass STL paths")
        return
    machine = load_printer("generic_marlin").machine
    for path in paths:
        bench(path, machine, not args.no_slice, not args.no_exact, args.samples,
              args.strategies.split(","), args.cold_compile)


if __name__ == "__main__":
    main()
