"""The daemon's CPU per streamed line with one printer streaming against a farm of them.

One daemon with PRINTERS printers, each an `adahost simulate` on a pty in its own process (so
no simulator's CPU is the daemon's); over --pairs alternated windows (a drift of the
machine's load shows) it prints the daemon's CPU per line with one printer streaming, then
with all of them at once, and the ratio. Run through bench_daemon.py:

    .venv/bin/python bench/bench_daemon.py --farm [--printers 4] [--speedup 1000] [--pairs 3]
        [--lines 200000] [--window 4]

Figures are printed, never asserted.
"""
from __future__ import annotations

import os
import time
from contextlib import ExitStack
from pathlib import Path

from bench_daemon import FINISHED, Daemon, make_gcode, simulated_printer


def bench_farm(args, tmp: Path) -> None:
    """Daemon CPU per line: one printer streaming against all of them at once."""
    with ExitStack() as stack:
        ports = []
        for i in range(args.printers):
            (tmp / f"p{i}").mkdir()
            ports.append(stack.enter_context(simulated_printer("pty", args.speedup,
                                                               tmp / f"p{i}")))
        gcode = tmp / "segments.gcode"
        lines = make_gcode(gcode, args.lines)
        daemon = Daemon(tmp / "state", ports[0], args.profile, ports=ports)
        print(f"farm: {args.printers} printers (adahost simulate on ptys, speed-up "
              f"{args.speedup:g}), {lines} lines per job, {args.window:g} s windows; load "
              f"average {os.getloadavg()[0]:.1f}")
        try:
            solo, farm, ratios = [], [], []
            for i in range(args.pairs):
                one = [daemon.submit(gcode, daemon.names[0])]
                rate_1, per_1 = farm_window(daemon, one, args.window)
                every = one + [daemon.submit(gcode, name) for name in daemon.names[1:]]
                rate_n, per_n = farm_window(daemon, every, args.window)
                for job in every:
                    daemon.client.post(f"/api/v1/jobs/{job}/cancel")
                for job in every:
                    while daemon.job(job)["state"] not in FINISHED:
                        time.sleep(0.05)
                for name in daemon.names:  # the bed-clear gate holds the next job otherwise
                    daemon.client.post(f"/api/v1/printers/{name}/clear")
                solo.append(per_1)
                farm.append(per_n)
                ratios.append(per_n / per_1)
                print(f"  pair {i + 1}: 1 printer {rate_1:6.0f} lines/s {1e6 * per_1:6.1f} us "
                      f"CPU/line | {len(every)} printers {rate_n:6.0f} lines/s "
                      f"{1e6 * per_n:6.1f} us CPU/line | x{per_n / per_1:.3f}")
            ratios.sort()
            print(f"  daemon CPU per line, {args.printers} printers against 1: median "
                  f"x{ratios[len(ratios) // 2]:.3f} (range x{ratios[0]:.3f}-x{ratios[-1]:.3f})"
                  f"; load average {os.getloadavg()[0]:.1f} at the end")
        finally:
            daemon.close()


def farm_window(daemon: Daemon, jobs: list[int], seconds: float) -> tuple[float, float]:
    """(lines/s, daemon CPU s per line) of these jobs over `seconds`, once all stream."""
    def streamed() -> int:
        return sum(daemon.job(j)["lines_confirmed"] for j in jobs)

    while any(daemon.job(j)["lines_confirmed"] < 100 for j in jobs):
        time.sleep(0.02)
    n0, cpu0, t0 = streamed(), daemon.cpu, time.perf_counter()
    time.sleep(seconds)
    n1, cpu1, t1 = streamed(), daemon.cpu, time.perf_counter()
    if any(daemon.job(j)["state"] in FINISHED for j in jobs):
        print("  !! a job ended inside the window: use more --lines")
    return (n1 - n0) / (t1 - t0), (cpu1 - cpu0) / max(1, n1 - n0)
