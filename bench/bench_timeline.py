"""A timeline of one whole `adahost slice` process: what runs where, and when (issue 15).

    .venv/bin/python bench/bench_timeline.py part.stl [slice options ...]

Runs `adahost slice part.stl -o <tmp> --json [options]` as a child process whose stages are
stamped: the big imports (typer, pydantic, numpy, shapely, slicer.pipeline), each pipeline
stage, the forks (slicer/forks.py, slicer/preload.py) and, in every forked child, its run's
region stages, stroke order and move rows, up to each process's exit. Each line gives the
process (P: the parent, cNNN: a child), start and end in seconds since the child was spawned
(CLOCK_MONOTONIC, shared by forked children), the wall time and, for the stages, that
thread's CPU time; a process's `exit` line shows its own CPU (RUSAGE_SELF). Where the parent
runs alone the other core idles: that is the serial part of the wall. The wrapping itself
costs a few ms (and the traced process first imports json, subprocess and tempfile for
this script); imports happen in the same order as without it.
"""
from __future__ import annotations

import glob
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# module: the functions of it stamped (names looked up in the module, so a stage called
# through another module's import is stamped where that module calls it)
STAMPED = {
    "slicer.pipeline": ["_load", "load_stl", "orient", "place_on_bed", "build_schedule",
                        "slice_sections", "plan_overhangs_and_supports", "no_support",
                        "plan_runs", "plan_regions", "join_runs", "plan_moves",
                        "check_inside_build_volume", "_planned", "slow_short_layers",
                        "lift_waits", "job_stats", "too_thin_pairs"],
    "slicer.chunks": ["plan_regions", "layer_strokes", "stroke_rows", "layer_runs",
                      "run_reach", "seam_anchor", "run_overhangs"],
    "slicer.forks": ["_collect"],
    "host.files": ["write_gcode_file", "check_part", "check_output"],
    "host.cli_slice": ["resolve_settings", "oriented_settings", "_summary"],
}
IMPORTS = ("typer", "pydantic", "numpy", "shapely", "trimesh", "slicer.pipeline",
           "slicer.chunks", "host.config", "host.cli_slice")


def traced(out: str, t_spawn: float, argv: list[str]) -> None:
    """In the child: stamp, then run the CLI as `adahost` would."""
    import importlib.abc

    events: list = []
    main_pid = os.getpid()

    def stamp(name, t0, t1, cpu=None):
        events.append((os.getpid(), name, t0, t1, cpu))

    stamp("interpreter up", t_spawn, time.monotonic())

    def wrap(module, name):
        fn = getattr(module, name, None)
        if fn is None:
            return

        def stamped(*args, **kwargs):
            t0, c0 = time.monotonic(), time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                stamp(f"{module.__name__.rsplit('.', 1)[-1]}.{name}", t0, time.monotonic(),
                      time.thread_time() - c0)
        setattr(module, name, stamped)

    class Finder(importlib.abc.MetaPathFinder):
        def find_spec(self, fullname, path, target=None):
            if fullname not in STAMPED and fullname not in IMPORTS:
                return None
            for finder in sys.meta_path:
                if finder is not self and hasattr(finder, "find_spec"):
                    spec = finder.find_spec(fullname, path, target)
                    if spec is not None:
                        break
            else:
                return None
            run_module = spec.loader.exec_module

            def exec_module(module):
                t0 = time.monotonic()
                run_module(module)
                stamp(f"import {fullname}", t0, time.monotonic())
                for name in STAMPED.get(fullname, ()):
                    wrap(module, name)
            spec.loader.exec_module = exec_module
            return spec

    sys.meta_path.insert(0, Finder())
    real_exit, real_fork = os._exit, os.fork

    def exit_stamped(code):
        import resource

        usage = resource.getrusage(resource.RUSAGE_SELF)
        stamp("exit", time.monotonic(), time.monotonic(), usage.ru_utime + usage.ru_stime)
        name = out if os.getpid() == main_pid else f"{out}.{os.getpid()}"
        with open(name, "w") as fh:
            json.dump(events, fh)
        real_exit(code)

    def fork_stamped():
        t0 = time.monotonic()
        pid = real_fork()
        if pid == 0:
            events.clear()
            stamp("child start", t0, time.monotonic())
        else:
            stamp("fork", t0, time.monotonic())
        return pid

    os._exit, os.fork = exit_stamped, fork_stamped
    sys.argv = ["adahost", *argv]
    from host.cli import run

    run()


def report(out: str, t_spawn: float, wall: float, cpu: float) -> None:
    events = []
    for name in [out, *glob.glob(out + ".*")]:
        with open(name) as fh:
            events += json.load(fh)
    parent = next(e[0] for e in events if e[1] == "interpreter up")
    events.sort(key=lambda e: e[2])
    print(f"{'who':6} {'start':>7} {'end':>7} {'wall':>7} {'cpu':>6}  what")
    for pid, name, a, b, cpu_s in events:
        who = "P" if pid == parent else f"c{pid % 1000}"
        cpu_text = "" if cpu_s is None else f"{cpu_s:6.3f}"
        print(f"{who:6} {a - t_spawn:7.3f} {b - t_spawn:7.3f} {b - a:7.3f} {cpu_text:>6}  {name}")
    print(f"whole process: {wall:.3f} s wall, {cpu:.3f} s CPU with its children (wait4); "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")


def main(argv: list[str]) -> None:
    if argv[:1] == ["--traced"]:
        traced(argv[1], float(argv[2]), argv[3:])
        return
    if not argv:
        print(__doc__)
        return
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "events.json")
        cli = [argv[0], "-o", os.path.join(tmp, "part.gcode"), "--json", *argv[1:]]
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        t_spawn = time.monotonic()
        child = subprocess.Popen([sys.executable, __file__, "--traced", out, repr(t_spawn),
                                  "slice", *cli], env=env, cwd=ROOT,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        err = child.stderr.read()
        _, status, usage = os.wait4(child.pid, 0)
        wall = time.monotonic() - t_spawn
        if status != 0 or not os.path.exists(out):
            print(err.decode(errors="replace").strip().splitlines()[-1:] or "the slice failed")
            return
        report(out, t_spawn, wall, usage.ru_utime + usage.ru_stime)


if __name__ == "__main__":
    main(sys.argv[1:])
