"""How fast the simulator runs G-code offline (drivers.sim.run_gcode), in lines per second.

    .venv/bin/python bench/bench_sim.py [N]
"""
from __future__ import annotations

import argparse
import math
import time

from drivers.sim import run_gcode


def spiral(n: int) -> list[str]:
    lines = ["G28", "G92 E0", "M83"]
    for i in range(n):
        a = i * 0.3
        r = 20 + 30 * (i % 500) / 500
        lines.append(f"G1 X{110 + r * math.cos(a):.3f} Y{110 + r * math.sin(a):.3f} E0.02 F2400")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("lines", nargs="?", type=int, default=50000,
                        help="G1 lines in the spiral job (default 50000)")
    n = parser.parse_args().lines
    lines = spiral(n)
    for printer in ("generic_marlin", "ultimaker2plus"):
        t0 = time.perf_counter()
        result = run_gcode(lines, printer)
        wall = time.perf_counter() - t0
        print(f"{printer:15s} {n} moves: {wall:.2f} s wall, {n / wall:,.0f} lines/s, "
              f"print time {result.total_time / 60:.1f} min, "
              f"sim/wall ratio {result.total_time / wall:,.0f}x")


if __name__ == "__main__":
    main()
