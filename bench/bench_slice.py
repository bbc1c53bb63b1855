"""Time the whole slicer, stage by stage, on the shared models; uniform and adaptive.

    .venv/bin/python bench/bench_slice.py [--no-memory] [model.stl ...]

Each (model, schedule) runs in a fresh Python process so its peak RSS is its own. Per stage:
wall seconds (load, orient, schedule, sections, regions, toolpath, estimate, gcode text written
to a temporary file) and CPU seconds, then, in a second run under tracemalloc, the peak of
all traced memory while each stage runs (what earlier stages keep alive included; numpy and
Python objects, not GEOS' own C++ heap, which the RSS column includes). Also the G-code rate in lines/s, both for the file writer (blocks) and for the
line-by-line generator the streamer uses. Ends with 3DBenchy against CuraEngine's ~2 s.
"""
from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
MODELS = ROOT.parent / "shared" / "models"
STAGES = ("load", "orient", "schedule", "sections", "regions", "toolpath", "estimate", "gcode")
CURA_BENCHY_S = 2.0  # CuraEngine slicing 3DBenchy to G-code on this 2-core machine


def _cpu() -> float:
    """CPU seconds of this process and of the workers it forked and waited for (slicer/forks.py):
    process_time alone leaves the workers' share of a slicing out."""
    own, workers = resource.getrusage(resource.RUSAGE_SELF), \
        resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + workers.ru_utime + workers.ru_stime


def one(path: str, schedule: str, memory: bool) -> dict:
    """Slice one model in this process and return its figures."""
    from host.config import load_preset, load_printer
    from slicer.pipeline import slice_file, write_gcode

    machine = load_printer("raise3d_n2").machine  # the largest bed: every model fits
    settings = load_preset("uniform" if schedule == "uniform" else "paper")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "job.gcode"
        cpu_marks: list[tuple[str, float]] = []

        def mark(stage: str, _fraction: float) -> None:
            cpu_marks.append((stage, _cpu()))

        t0, c0 = time.perf_counter(), _cpu()
        result = slice_file(path, settings, machine, progress=mark)
        mark("gcode", 1.0)
        lines = write_gcode(result, out)
        mark("end", 1.0)
        total, cpu_total = time.perf_counter() - t0, _cpu() - c0
        cpu = {a: tb - ta for (a, ta), (_, tb) in zip(cpu_marks, cpu_marks[1:])
               if a in STAGES}
        size = out.stat().st_size
    t = time.perf_counter()
    streamed = sum(1 for _ in result.gcode_lines())
    stream_s = time.perf_counter() - t
    row = {"model": Path(path).stem, "schedule": schedule, "layers": len(result.layers),
           "facets": result.mesh.facet_count, "moves": len(result.moves), "lines": lines,
           "mb": size / 1e6, "total": total, "cpu_total": cpu_total,
           **{f"c_{k}": v for k, v in cpu.items()}, "stream_lps": streamed / stream_s,
           "write_lps": lines / result.timings["gcode"], "print_h": result.stats.time_s / 3600,
           **{f"t_{k}": v for k, v in result.timings.items()},
           "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
    del result
    if memory:
        row.update(_traced_peaks(path, settings, machine))
    return row


def _traced_peaks(path: str, settings, machine) -> dict:
    """Peak traced MB per stage: the progress callback marks where each stage starts."""
    from slicer.pipeline import slice_file, write_gcode

    peaks: dict[str, float] = {}
    current = ["load"]

    def mark(stage: str, _fraction: float) -> None:
        peaks[current[0]] = max(peaks.get(current[0], 0.0), tracemalloc.get_traced_memory()[1])
        tracemalloc.reset_peak()
        current[0] = stage

    tracemalloc.start()
    result = slice_file(path, settings, machine, progress=mark)
    mark("gcode", 1.0)
    with tempfile.TemporaryDirectory() as tmp:
        write_gcode(result, Path(tmp) / "job.gcode")
    mark("done", 1.0)
    tracemalloc.stop()
    return {f"m_{k}": v / 1e6 for k, v in peaks.items() if k in STAGES}


def main(argv: list[str]) -> None:
    if argv[:1] == ["--one"]:
        print(json.dumps(one(argv[1], argv[2], argv[3] == "1")))
        return
    memory = "--no-memory" not in argv
    paths = [Path(a) for a in argv if not a.startswith("--")] or sorted(MODELS.glob("*.stl"))
    if not paths:
        print(f"no models: {MODELS} is absent; pass STL paths")
        return
    cols = "".join(f"{s[:7]:>8}" for s in STAGES)
    head = f"{'model':24} {'sched':8} {'layers':>6} {'lines':>8}{cols} {'total':>7} {'rss MB':>7}"
    print("wall seconds per stage")
    print(head)
    print("-" * len(head))
    rows = []
    for path in paths:
        if not path.is_file():
            print(f"{path.stem:24} skipped: {path} not found")
            continue
        for schedule in ("uniform", "adaptive"):
            done = subprocess.run([sys.executable, __file__, "--one", str(path), schedule,
                                   "1" if memory else "0"], capture_output=True, text=True)
            if done.returncode:
                print(f"{path.stem[:24]:24} {schedule:8} failed: "
                      f"{(done.stderr.strip().splitlines() or ['?'])[-1]}")
                continue
            r = json.loads(done.stdout)
            rows.append(r)
            times = "".join(f"{r.get('t_' + s, 0.0):8.3f}" for s in STAGES)
            print(f"{r['model'][:24]:24} {schedule:8} {r['layers']:6d} {r['lines']:8d}{times} "
                  f"{r['total']:7.2f} {r['rss_mb']:7.0f}", flush=True)
    if not rows:
        return
    print("\nCPU seconds per stage (this process only: steadier than wall time on a busy "
          "machine)")
    print(f"{'model':24} {'sched':8}" + "".join(f"{s[:7]:>8}" for s in STAGES) + f"{'total':>8}")
    for r in rows:
        print(f"{r['model'][:24]:24} {r['schedule']:8}"
              + "".join(f"{r.get('c_' + s, 0.0):8.3f}" for s in STAGES)
              + f"{r['cpu_total']:8.2f}")
    if memory:
        print("\npeak traced MB while each stage runs (all live numpy + Python; GEOS not traced)")
        print(f"{'model':24} {'sched':8}" + "".join(f"{s[:7]:>8}" for s in STAGES))
        for r in rows:
            print(f"{r['model'][:24]:24} {r['schedule']:8}"
                  + "".join(f"{r.get('m_' + s, 0.0):8.1f}" for s in STAGES))
    print("\nG-code text")
    print(f"{'model':24} {'sched':8} {'MB':>6} {'write l/s':>10} {'stream l/s':>11} "
          f"{'print h':>8}")
    for r in rows:
        print(f"{r['model'][:24]:24} {r['schedule']:8} {r['mb']:6.1f} {r['write_lps']:10.0f} "
              f"{r['stream_lps']:11.0f} {r['print_h']:8.2f}")
    benchy = [r for r in rows if r["model"] == "3DBenchy"]
    if benchy:
        print()
    for r in benchy:
        print(f"3DBenchy {r['schedule']}: {r['total']:.2f} s wall ({r['cpu_total']:.2f} s CPU) to "
              f"G-code: {r['total'] / CURA_BENCHY_S:.1f}x ({r['cpu_total'] / CURA_BENCHY_S:.1f}x)"
              f" CuraEngine's ~{CURA_BENCHY_S:g} s")


if __name__ == "__main__":
    main(sys.argv[1:])
