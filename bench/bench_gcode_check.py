"""The check `adahost print job.gcode` makes before connecting, with and without the heater
limits (host.files.checked_gcode_lines; slicer.limits.gcode_heat_refusal).

The example bracket is sliced once and its G-code repeated to about --mb megabytes in a
temporary folder; both variants then read that file in alternating order (so a drift of the
machine's load falls on both), and the median wall and CPU seconds of each, their ratio and
the load average are printed.

    .venv/bin/python bench/bench_gcode_check.py [--mb 40] [--runs 5]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def big_gcode(folder: Path, megabytes: float) -> Path:
    from host.config import load_printer
    from slicer.pipeline import slice_file
    from slicer.settings import SliceSettings

    machine = load_printer("generic_marlin").machine
    result = slice_file(ROOT / "examples" / "bracket.stl", SliceSettings(adaptive=False),
                        machine)
    one = "".join(result.gcode_blocks()).encode()
    path = folder / "big.gcode"
    with path.open("wb") as fh:
        for _ in range(int(megabytes * 1e6 // len(one)) + 1):
            fh.write(one)
    return path


def timed(path: Path, machine) -> tuple[float, float]:
    from host.files import checked_gcode_lines

    wall, cpu = time.perf_counter(), time.process_time()
    checked_gcode_lines(path, machine)
    return time.perf_counter() - wall, time.process_time() - cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mb", type=float, default=40.0)
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()
    from host.config import load_printer

    machine = load_printer("generic_marlin").machine
    with tempfile.TemporaryDirectory() as folder:
        path = big_gcode(Path(folder), args.mb)
        size = path.stat().st_size / 1e6
        runs: dict[str, list[tuple[float, float]]] = {"plain": [], "heaters": []}
        for k in range(args.runs):
            order = ("plain", "heaters") if k % 2 == 0 else ("heaters", "plain")
            for label in order:
                runs[label].append(timed(path, machine if label == "heaters" else None))
    medians = {label: (statistics.median(w for w, _ in v), statistics.median(c for _, c in v))
               for label, v in runs.items()}
    print(f"G-code check of a {size:.1f} MB file, median of {args.runs} alternating runs")
    for label, (wall, cpu) in medians.items():
        print(f"  {label:8s} wall {wall:6.3f} s  CPU {cpu:6.3f} s")
    ratio = medians["heaters"][1] / medians["plain"][1]
    print(f"  heaters / plain CPU: {ratio:.2f}x; load average {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
