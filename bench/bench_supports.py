"""Slicing with supports: adahost against CuraEngine with its supports on, same models, same run.

    .venv/bin/python bench/bench_supports.py [--repeat N] [model.stl ...]

Models: 3DBenchy and design_b from ../shared/models (skipped with a note when absent) and a
trimesh sphere (r 15 mm) written to a temporary STL. Each slice runs in a fresh process, STL to
G-code file: adahost `slice --support buildplate` (uniform 0.2 mm, as CuraEngine slices, and the
paper's adaptive schedule) and `CuraEngine slice` with fdmprinter.def.json from Debian's cura
package, support_enable, support_type=buildplate, support_angle=55, 0.2 mm layers, 10 % infill,
3 walls, support interface on. Printed: wall and CPU seconds (the child's user + system time;
CuraEngine is multithreaded), the best of `--repeat` runs, the ratio to CuraEngine's wall time,
and the support filament each slicer wrote (from the G-code's ;TYPE:SUPPORT* moves). The machine
is shared: the load average is printed with the figures, and only ratios within one run mean much.
"""
from __future__ import annotations

import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
# ADAHOST_SHARED_MODELS points a worktree or a clone elsewhere at the shared models (as in tests)
MODELS = Path(os.environ.get("ADAHOST_SHARED_MODELS", ROOT.parent / "shared" / "models"))
CURA_DEFINITIONS = Path("/usr/share/cura/resources/definitions")
CURA_SETTINGS = {
    "machine_width": 300, "machine_depth": 300, "machine_height": 300, "center_object": "true",
    "material_diameter": 1.75, "layer_height": 0.2, "layer_height_0": 0.2,
    "wall_line_count": 3, "infill_sparse_density": 10, "top_layers": 5, "bottom_layers": 5,
    "support_enable": "true", "support_type": "buildplate", "support_angle": 55,
    "support_infill_rate": 15, "support_pattern": "lines", "support_interface_enable": "true",
    "speed_print": 60, "adhesion_type": "skirt",
}


def _timed(cmd: list[str], env: dict | None = None) -> tuple[float, float, int]:
    """Wall and CPU (user + system of the child) seconds of one run, and its exit code."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if done.returncode:
        print(f"  {' '.join(cmd[:3])} failed: {(done.stderr.strip().splitlines() or ['?'])[-1]}")
    return wall, cpu, done.returncode


def adahost_cmd(stl: Path, out: Path, adaptive: bool) -> list[str]:
    cmd = [sys.executable, "-m", "host.cli", "slice", str(stl), "-o", str(out), "--profile",
           "raise3d_n2", "--support", "buildplate", "--json"]
    return cmd + (["--adaptive"] if adaptive else ["--uniform", "--layer-height", "0.2"])


def cura_cmd(stl: Path, out: Path) -> list[str]:
    cmd = ["CuraEngine", "slice", "-j", str(CURA_DEFINITIONS / "fdmprinter.def.json")]
    for key, value in CURA_SETTINGS.items():
        cmd += ["-s", f"{key}={value}"]
    return cmd + ["-e0", "-s", "material_diameter=1.75", "-l", str(stl), "-o", str(out)]


def support_mm3(gcode: Path) -> float:
    from slicer import moves as mv
    from slicer.gcode_reader import read_moves

    moves, _ = read_moves(gcode)
    de = np.diff(moves["e"], prepend=moves["e"][:1])
    on_support = np.isin(moves["kind"], mv.SUPPORT_KINDS) & (de > 0)
    return float(de[on_support].sum()) * np.pi * 1.75 ** 2 / 4


def bench_models(argv: list[str], tmp: Path) -> list[Path]:
    """The STLs named on the command line, else 3DBenchy, design_b and a sphere (r 15 mm)
    written into `tmp`."""
    if argv:
        return [Path(a) for a in argv]
    import trimesh

    sphere = tmp / "sphere.stl"
    trimesh.creation.icosphere(subdivisions=4, radius=15).export(sphere)
    return [MODELS / "3DBenchy.stl", MODELS / "design_b.stl", sphere]


def best_of(cmd: list[str], repeat: int, env: dict | None = None) -> tuple[float, float]:
    runs = [_timed(cmd, env) for _ in range(repeat)]
    ok = [r for r in runs if r[2] == 0] or runs
    return min(r[0] for r in ok), min(r[1] for r in ok)


def main(argv: list[str]) -> None:
    repeat = 1
    if "--repeat" in argv:
        at = argv.index("--repeat")
        repeat = int(argv[at + 1])
        del argv[at:at + 2]
    have_cura = shutil.which("CuraEngine") and (CURA_DEFINITIONS / "fdmprinter.def.json").is_file()
    if not have_cura:
        print("CuraEngine or /usr/share/cura definitions missing (apt install cura-engine cura): "
              "adahost figures only")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        paths = bench_models(argv, tmp)
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; best of "
              f"{repeat}")
        head = (f"{'model':12} {'slicer':22} {'wall s':>8} {'cpu s':>7} {'x Cura wall':>11} "
                f"{'support mm3':>11}")
        print(head)
        print("-" * len(head))
        for stl in paths:
            if not stl.is_file():
                print(f"{stl.stem:12} skipped: {stl} not found")
                continue
            rows = []
            if have_cura:
                out = tmp / f"{stl.stem}_cura.gcode"
                wall, cpu = best_of(cura_cmd(stl, out), repeat)
                rows.append(("CuraEngine 0.2", wall, cpu, out))
            for adaptive in (False, True):
                out = tmp / f"{stl.stem}_{'adaptive' if adaptive else 'uniform'}.gcode"
                wall, cpu = best_of(adahost_cmd(stl, out, adaptive), repeat, env)
                rows.append((f"adahost {'adaptive' if adaptive else 'uniform 0.2'}", wall, cpu,
                             out))
            cura_wall = rows[0][1] if have_cura else None
            for name, wall, cpu, out in rows:
                ratio = f"{wall / cura_wall:11.2f}" if cura_wall else f"{'-':>11}"
                vol = support_mm3(out) if out.is_file() else float("nan")
                print(f"{stl.stem[:12]:12} {name:22} {wall:8.2f} {cpu:7.2f} {ratio} {vol:11.0f}",
                      flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
