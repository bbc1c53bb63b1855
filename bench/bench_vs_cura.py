"""Slicing wall time against CuraEngine's, same models, same run (issue 15's yardstick).

    .venv/bin/python bench/bench_vs_cura.py [--repeat N] [--jobs N] [model.stl ...]

Whole processes, STL to G-code file, as a user waits for them: `adahost slice` uniform 0.2 mm
and adaptive (the paper preset), each with its default worker threads (the cores; `--jobs`
sets them) and with one, beside `CuraEngine slice` with the same machine and the same main
settings as bench_supports.py, supports off. Models: 3DBenchy and design_b from ../shared/models
and a trimesh sphere (r 15 mm). The figure is the median of `--repeat` runs (default 5), wall and
CPU seconds (user + system of the child), and adahost's wall as a multiple of CuraEngine's. The
target is at most 0.8x. The tree's bytecode is compiled first, as an install would have it.
The machine's load average is printed beside the figures: on a shared machine only the ratios
of one run mean much.
"""
from __future__ import annotations

import os
import shutil
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_supports import CURA_DEFINITIONS, ROOT, _timed, bench_models, cura_cmd  # noqa: E402


def adahost_cmd(stl: Path, out: Path, adaptive: bool, jobs: int | None) -> list[str]:
    cmd = [sys.executable, "-m", "host.cli", "slice", str(stl), "-o", str(out), "--profile",
           "raise3d_n2", "--json"] + (["--jobs", str(jobs)] if jobs else [])
    return cmd + (["--adaptive"] if adaptive else ["--uniform", "--layer-height", "0.2"])


def compile_bytecode() -> None:
    """Bring the tree's bytecode up to date before timing. An installed adahost runs from the
    .pyc written at install; from a source tree with PYTHONDONTWRITEBYTECODE set (or a fresh
    checkout) every timed process would also compile each module changed since its
    __pycache__ was written: ~0.07 s of CPU on the sphere at 5 stale modules."""
    import compileall

    for package in ("slicer", "host", "drivers"):
        compileall.compile_dir(ROOT / package, quiet=1)


def median_of(cmd: list[str], repeat: int, env: dict | None = None) -> tuple[float, float]:
    runs = [_timed(cmd, env) for _ in range(repeat)]
    ok = [r for r in runs if r[2] == 0] or runs
    return statistics.median(r[0] for r in ok), statistics.median(r[1] for r in ok)


def main(argv: list[str]) -> None:
    repeat, jobs = 5, None
    for flag in ("--repeat", "--jobs"):
        if flag in argv:
            at = argv.index(flag)
            value = int(argv[at + 1])
            del argv[at:at + 2]
            repeat, jobs = (value, jobs) if flag == "--repeat" else (repeat, value)
    if not (shutil.which("CuraEngine") and (CURA_DEFINITIONS / "fdmprinter.def.json").is_file()):
        print("CuraEngine or its definitions are missing (apt install cura-engine cura)")
        return
    compile_bytecode()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        paths = bench_models(argv, tmp)
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; median of "
              f"{repeat}")
        head = f"{'model':12} {'slicer':30} {'wall s':>8} {'cpu s':>7} {'x Cura wall':>11}"
        print(head)
        print("-" * len(head))
        for stl in paths:
            if not stl.is_file():
                print(f"{stl.stem:12} skipped: {stl} not found")
                continue
            cura = cura_cmd(stl, tmp / "cura.gcode")
            cura[cura.index("support_enable=true")] = "support_enable=false"
            cura_wall, cura_cpu = median_of(cura, repeat)
            print(f"{stl.stem[:12]:12} {'CuraEngine 0.2':30} {cura_wall:8.2f} {cura_cpu:7.2f} "
                  f"{1.0:11.2f}", flush=True)
            for adaptive in (False, True):
                for threads in (jobs, 1):
                    name = (f"adahost {'adaptive' if adaptive else 'uniform 0.2'}, "
                            f"{'jobs ' + str(threads) if threads else 'all cores'}")
                    wall, cpu = median_of(adahost_cmd(stl, tmp / "a.gcode", adaptive, threads),
                                          repeat, env)
                    print(f"{stl.stem[:12]:12} {name:30} {wall:8.2f} {cpu:7.2f} "
                          f"{wall / cura_wall:11.2f}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
