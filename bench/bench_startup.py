"""Start-up of the `adahost` command: whole processes, wall and CPU, this tree beside another.

    .venv/bin/python bench/bench_startup.py [--repeat 15] [--tree OTHER_CHECKOUT] [--cura]
                                            [--only help,cube,sphere,print]

Cases, each a fresh `python -m host.cli` process as a user runs it:
- floor: no adahost code, only the imports of typer (with its pydantic adapters), pydantic,
  numpy and shapely: what the libraries cost before adahost does anything;
- help: `adahost --help`;
- cube: `adahost slice` of a 12-facet 2 mm cube (ten layers: almost nothing but start-up);
- sphere: `adahost slice` of the r 15 mm icosphere bench_vs_cura.py slices (uniform 0.2 mm,
  raise3d_n2, as there);
- print: `adahost print` of a 20-line G-code file to the simulator on a pty (the start-up
  bench_stream.py --cli subtracts from its CPU per line).
CPU is user + system of the child (wait4's rusage). With `--tree` (e.g. `git archive main |
tar -x -C /tmp/base`) the two trees run alternately, run by run, so both see the same load;
the table gives medians and this tree's wall and CPU as a multiple of the other's. `--cura`
adds CuraEngine slicing the same sphere in the same rounds. Each tree's bytecode is compiled
first, as an install has it. The load average is printed at the start and the end: on a
shared machine only the ratios of one run mean much.
"""
from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_stream import server  # noqa: E402
from bench_supports import CURA_DEFINITIONS, cura_cmd  # noqa: E402

CASES = ("floor", "help", "cube", "sphere", "print")
# what any typer + pydantic + numpy + shapely program pays before its own first line: the
# libraries `adahost slice` cannot do without, imported with the CLI's environment defaults
FLOOR = ("import os; os.environ.setdefault('OPENBLAS_NUM_THREADS', '1'); "
         "os.environ.setdefault('PYDANTIC_DISABLE_PLUGINS', '__all__'); "
         "import typer, typer._adapters, pydantic.main, numpy, shapely")


def timed(cmd: list[str], env: dict | None = None, cwd: Path | None = None
          ) -> tuple[float, float]:
    """Wall and CPU seconds of one child process; SystemExit if it failed."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, cwd=cwd, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    errors = proc.stderr.read().decode()
    proc.stderr.close()
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{' '.join(cmd[:4])} failed: {errors.strip()[-300:]}")
    return wall, usage.ru_utime + usage.ru_stime


def adahost(tree: Path, case: str, files: dict[str, Path]) -> tuple[float, float]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    cli = [sys.executable, "-m", "host.cli"]
    if case == "floor":
        return timed([sys.executable, "-c", FLOOR], env, tree)
    if case == "help":
        return timed(cli + ["--help"], env, tree)
    if case in ("cube", "sphere"):
        return timed(cli + ["slice", str(files[case]), "-o", str(files["out"]), "--profile",
                            "raise3d_n2", "--json", "--uniform", "--layer-height", "0.2"],
                     env, tree)
    sim = server(0, 250000)
    try:
        port = sim.stdout.readline().strip()
        return timed(cli + ["print", str(files["gcode"]), "--port", port, "--profile",
                            "generic_marlin"], env, tree)
    finally:
        sim.stdin.close()
        sim.wait(timeout=10)


def write_inputs(tmp: Path) -> dict[str, Path]:
    import trimesh

    files = {"cube": tmp / "cube.stl", "sphere": tmp / "sphere.stl", "gcode": tmp / "job.gcode",
             "out": tmp / "out.gcode"}
    trimesh.creation.box((2, 2, 2)).export(files["cube"])
    trimesh.creation.icosphere(subdivisions=4, radius=15).export(files["sphere"])
    files["gcode"].write_text("".join(f"G1 X{100 + i % 7:.3f} Y100.000 F6000\n"
                                      for i in range(20)))
    return files


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=15)
    parser.add_argument("--tree", help="another checkout, run alternately with this one")
    parser.add_argument("--cura", action="store_true", help="CuraEngine on the sphere too")
    parser.add_argument("--only", default=",".join(CASES))
    args = parser.parse_args()
    cases = [c for c in args.only.split(",") if c]
    trees = [("this", ROOT)] + ([("other", Path(args.tree).resolve())] if args.tree else [])
    for _, tree in trees:
        subprocess.run([sys.executable, "-m", "compileall", "-q",
                        *(str(tree / d) for d in ("host", "drivers", "slicer"))], check=True)
    with_cura = args.cura and shutil.which("CuraEngine") and (
        CURA_DEFINITIONS / "fdmprinter.def.json").is_file()
    with tempfile.TemporaryDirectory(prefix="bench_startup_") as tmp:
        files = write_inputs(Path(tmp))
        cura = cura_cmd(files["sphere"], Path(tmp) / "cura.gcode") if with_cura else None
        if cura:
            cura[cura.index("support_enable=true")] = "support_enable=false"
        print(f"load average {os.getloadavg()[0]:.1f} at the start; {args.repeat} rounds, "
              "trees alternating in each")
        runs: dict[tuple[str, str], list[tuple[float, float]]] = {}
        for _ in range(args.repeat):
            for case in cases:
                for name, tree in trees:
                    runs.setdefault((case, name), []).append(adahost(tree, case, files))
                if cura and case == "sphere":
                    runs.setdefault(("sphere", "CuraEngine"), []).append(timed(cura))
        head = (f"{'case':8} {'code':11} {'wall s':>7} {'cpu s':>7} {'x other wall':>12} "
                f"{'x other cpu':>11} {'x Cura wall':>11}")
        print(head)
        print("-" * len(head))
        for case in cases:
            medians = {name: (statistics.median(w for w, _ in r), statistics.median(c for _, c in r))
                       for (c, name), r in runs.items() if c == case}
            for name, (wall, cpu) in medians.items():
                other = medians.get("other") if name == "this" else None
                ratio = (f"{wall / other[0]:12.2f} {cpu / other[1]:11.2f}" if other
                         else f"{'':12} {'':11}")
                vs_cura = (f"{wall / medians['CuraEngine'][0]:11.2f}"
                           if "CuraEngine" in medians else "")
                print(f"{case:8} {name:11} {wall:7.3f} {cpu:7.3f} {ratio} {vs_cura}")
        print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
