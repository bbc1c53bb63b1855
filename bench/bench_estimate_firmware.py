"""The estimate against real Marlin: excerpts of sliced models timed on the firmware.

Each excerpt is a run of consecutive moves of a model's G-code (a middle layer, about 10-20 s
of motion), written as plain absolute G1 lines so the estimate, the simulator and the firmware
see the same moves, started from rest after a G92 to the excerpt's starting position. A first
analytic case (long moves at a known feed and acceleration) checks that the firmware keeps real
time on this machine; its ratio is printed first and the others are only worth reading if it is
near 1.

    .venv/bin/python bench/bench_estimate_firmware.py [--models design_a,design_b,sphere]
        [--seconds 15] [--no-firmware]

Prints, per excerpt, the estimate, the simulator and the firmware's time and their ratios;
asserts nothing. Runs the firmware only for the excerpts' own seconds and stops it.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SHARED = next((p / "shared" for p in (ROOT.parent, ROOT.parent.parent) if (p / "shared").is_dir()),
              ROOT.parent / "shared")
MODELS = SHARED / "models"


def calibration() -> tuple[list[str], float]:
    """Four 90 mm moves at 100 mm/s, accel 3000, each from and to rest (a full reversal)."""
    lines = ["G92 X20 Y100 Z10 E0"]
    for i in range(4):
        lines.append(f"G1 X{110 if i % 2 == 0 else 20} F6000")
    return lines, 4 * (90 / 100 + 100 / 3000)


def calibrations() -> list[tuple[str, list[str], float]]:
    """Cases with a known answer that tell the firmware's clocks apart (the times assume
    accel 3000; `analytic` is the motion alone, from rest to rest):
    - dwell: G4 P5000, the millis clock and the command overhead, no stepping;
    - first move: one short move, so the planner's wait before it starts an empty queue
      (BLOCK_DELAY_FOR_1ST_MOVE) and the overhead show against 0.133 s of motion;
    - cruise: 268.7 mm at 20 mm/s, 99.95 % of it at constant speed: the stepper's time scale;
    - reversals: 100 moves of 2 mm at up to 100 mm/s, each from and to rest: almost all
      acceleration (triangles peaking at 77 mm/s);
    - calibration: the four 90 mm moves above."""
    def from_rest(d: float, v: float, a: float = 3000.0) -> float:
        return 2 * math.sqrt(d / a) if d < v * v / a else d / v + v / a

    diagonal = math.hypot(190, 190)
    reversals = ["G92 X100 Y100 Z10 E0"] + [f"G1 X{102 if i % 2 == 0 else 100} F6000"
                                             for i in range(100)]
    cal, analytic = calibration()
    return [("dwell", ["G92 X5 Y5 Z10 E0", "G4 P5000"], 5.0),
            ("first move", ["G92 X5 Y5 Z10 E0", "G1 X15 F6000"], from_rest(10, 100)),
            ("cruise", ["G92 X5 Y5 Z10 E0", "G1 X195 Y195 F1200"], from_rest(diagonal, 20)),
            ("reversals", reversals, 100 * from_rest(2, 100)),
            ("calibration", cal, analytic)]


def model_gcode(name: str) -> list[str]:
    from host.config import load_preset, load_printer
    from slicer.pipeline import slice_file

    machine = load_printer("generic_marlin").machine
    if name == "sphere":
        import tempfile

        import trimesh

        path = Path(tempfile.gettempdir()) / "adahost-bench-sphere.stl"
        trimesh.creation.icosphere(subdivisions=4, radius=15.0).export(path)
    else:
        path = MODELS / f"{name}.stl"
    return list(slice_file(path, load_preset("paper"), machine).gcode_lines())


def excerpt(lines: list[str], seconds: float, where: float = 0.5) -> list[str]:
    """About `seconds` of estimated motion from `where` (a fraction) into the file's moves, as
    a G92 to the starting position then plain absolute G1 lines."""
    from host.config import load_printer
    from slicer.estimate import plan_moves
    from slicer.gcode_reader import read_moves

    machine = load_printer("generic_marlin").machine
    moves, meta = read_moves(lines)
    times = plan_moves(moves, machine, stops=meta.stops).times
    first = int(len(moves) * where)
    last = first + int(sum(1 for _ in iter_until(times[first:], seconds)))
    start = moves[first - 1]
    out = [f"G92 X{start['x']:.3f} Y{start['y']:.3f} Z{start['z']:.3f} E{start['e']:.5f}"]
    for row in moves[first:last]:
        out.append(f"G1 X{row['x']:.3f} Y{row['y']:.3f} Z{row['z']:.3f} E{row['e']:.5f} "
                   f"F{row['f'] * 60:.0f}")
    return out


def iter_until(times, seconds):
    total = 0.0
    for t in times:
        if total >= seconds:
            return
        total += t
        yield t


def estimate(lines: list[str]) -> float:
    """The estimate of an excerpt from rest at the G92 position of its first line."""
    from host.config import load_printer
    from slicer.estimate import plan_moves
    from slicer.gcode_reader import read_moves

    machine = load_printer("generic_marlin").machine
    moves, meta = read_moves(lines)
    # the G92 first line leaves the reader's machine position at its origin, row 0
    return plan_moves(moves, machine, stops=meta.stops).total


def simulated(lines: list[str]) -> float:
    from drivers.sim.offline import run_gcode

    # M302 P1 as on the firmware: the simulator, cold, would drop every E move
    return float(run_gcode(["M302 P1"] + lines + ["M400"], printer="generic_marlin").total_time)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", default="design_a,design_b,sphere")
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--where", type=float, default=0.5)
    parser.add_argument("--no-firmware", action="store_true")
    parser.add_argument("--calibrate", action="store_true",
                        help="the dwell, first-move, cruise and reversal cases first, and the "
                        "model excerpts read against the time scale and delay they show")
    parser.add_argument("--gcode", action="append", default=[],
                        help="NAME=FILE: an excerpt file of your own (G92 first line)")
    args = parser.parse_args()

    cases = list(calibrations()) if args.calibrate else [("calibration", *calibration())]
    for name in [m for m in args.models.split(",") if m]:
        lines = model_gcode(name)
        cases.append((name, excerpt(lines, args.seconds, args.where), None))
    for spec in args.gcode:
        name, _, file = spec.partition("=")
        cases.append((name, Path(file).read_text().splitlines(), None))

    results = []
    for name, lines, analytic in cases:
        results.append([name, len(lines) - 1, analytic, estimate(lines), simulated(lines), None])
    if not args.no_firmware:
        from marlin_timing import MarlinLink

        with MarlinLink() as marlin:
            for row, (name, lines, _) in zip(results, cases):
                marlin.command(lines[0])
                row[5] = marlin.timed(lines[1:])
    load = Path("/proc/loadavg").read_text().split()[:3]
    print(f"load average {' '.join(load)}; {time.strftime('%H:%M:%S')}")
    print(f"{'excerpt':12} {'moves':>6} {'analytic':>9} {'estimate':>9} {'sim':>9} "
          f"{'firmware':>9} {'est/fw':>7} {'sim/fw':>7} {'est/sim':>7}")
    for name, n, analytic, est, sim, fw in results:
        a = f"{analytic:9.3f}" if analytic else f"{'-':>9}"
        f = f"{fw:9.3f}" if fw else f"{'-':>9}"
        r1 = f"{est / fw:7.4f}" if fw else f"{'-':>7}"
        r2 = f"{sim / fw:7.4f}" if fw else f"{'-':>7}"
        r3 = f"{est / sim:7.4f}" if sim else f"{'-':>7}"
        print(f"{name:12} {n:6d} {a} {est:9.3f} {sim:9.3f} {f} {r1} {r2} {r3}", flush=True)
    if args.calibrate and all(row[5] for row in results):
        corrected(results)
    cal_row = next(row for row in results if row[0] == "calibration")
    calibration_fw = cal_row[5]
    analytic = cal_row[2]
    if calibration_fw and abs(analytic / calibration_fw - 1) > 0.01:
        print(f"the firmware ran the analytic case at {analytic / calibration_fw:.3f}x real "
              "time: it does not keep real time on this machine now, so the est/fw ratios above "
              "are no verdict")


def corrected(results: list) -> None:
    """The excerpts against the firmware with its own delay and time scale taken out: the delay
    from the first-move case (firmware time less the motion), the scale from the cruise case
    (its time less that delay, over its motion)."""
    by_name = {row[0]: row for row in results}
    delay = by_name["first move"][5] - by_name["first move"][2]
    scale = (by_name["cruise"][5] - delay) / by_name["cruise"][2]
    print(f"firmware: dwell {by_name['dwell'][5] - 5.0:+.4f} s against 5 s; delay before a "
          f"first move {delay:.4f} s; stepping time scale {scale:.4f} (cruise)")
    print(f"{'excerpt':12} {'est':>9} {'fw corr':>9} {'est/corr':>8}  "
          "(corr = (fw - delay) / scale)")
    for name, _, analytic, est, _, fw in results:
        if name in ("dwell", "first move", "cruise"):
            continue
        fixed = (fw - delay) / scale
        print(f"{name:12} {est:9.3f} {fixed:9.3f} {est / fixed:8.4f}")


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    sys.path.insert(0, str(ROOT))
    main()
