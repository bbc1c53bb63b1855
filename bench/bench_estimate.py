"""Estimator figures on the shared models: speed and agreement with the simulator.

For each model (uniform and adaptive, on each chosen printer profile): the move count, the
estimator's speed (moves/s, best of a few runs), the G-code reader's speed (lines/s), the
estimate against the naive distance / feed rate sum, and, when the simulator's offline entry
(drivers.sim.run_gcode) exists, the estimate against the simulator's executed motion time.

    .venv/bin/python bench/bench_estimate.py [--models design_a,3DBenchy] [--profiles ...]

Prints figures and ratios; asserts nothing.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MODELS = ROOT.parent / "shared" / "models"


def best_of(fn, runs: int = 3) -> tuple[float, object]:
    best, value = float("inf"), None
    for _ in range(runs):
        t0 = time.perf_counter()
        value = fn()
        best = min(best, time.perf_counter() - t0)
    return best, value


def simulated_motion_time(run_gcode, lines, profile: str) -> float | None:
    """The simulator's executed time for `lines` less its heat-up waits and homing, which the
    estimate does not model (it has no heater model and homes nowhere)."""
    outcome = run_gcode(lines, printer=profile)
    waits = outcome.time_of("M109", "M190", "M116", "G28")
    return float(outcome.total_time - waits) if outcome.total_time else None


def simulator_entry():
    """drivers.sim's offline runner, or None while it does not exist."""
    for module in ("drivers.sim", "drivers.sim.offline"):
        try:
            return getattr(__import__(module, fromlist=["run_gcode"]), "run_gcode")
        except (ImportError, AttributeError):
            continue
    return None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", default="", help="comma-separated stems (default: all)")
    parser.add_argument("--profiles", default="generic_marlin,ultimaker2plus")
    parser.add_argument("--presets", default="uniform,paper")
    args = parser.parse_args()

    from host.config import load_preset, load_printer
    from slicer.errors import SliceError
    from slicer.estimate import plan_moves
    from slicer.gcode_reader import read_moves
    from slicer.jobstats import naive_move_times
    from slicer.pipeline import slice_file

    stems = [s for s in args.models.split(",") if s]
    paths = sorted(MODELS.glob("*.stl")) if MODELS.is_dir() else []
    if stems:
        paths = [p for p in paths if p.stem in stems]
    if not paths:
        print(f"no models under {MODELS}")
        return
    run_gcode = simulator_entry()
    if run_gcode is None:
        print("drivers.sim.run_gcode is not there yet: no simulator comparison")
    header = (f"{'model':24} {'profile':15} {'preset':8} {'moves':>8} {'est ms':>7} "
              f"{'Mmoves/s':>8} {'read klines/s':>13} {'estimate':>10} {'naive':>7} "
              f"{'sim':>10} {'est/sim':>8}")
    print(header)
    ratios = []
    for profile in args.profiles.split(","):
        machine = load_printer(profile).machine
        for path in paths:
            for preset in args.presets.split(","):
                try:
                    result = slice_file(path, load_preset(preset), machine)
                except SliceError as exc:
                    print(f"{path.stem:24} {profile:15} {preset:8} cannot slice: {exc}")
                    continue
                moves = result.moves
                secs, plan = best_of(lambda: plan_moves(moves, machine))
                lines = list(result.gcode_lines())
                rsecs, (gmoves, meta) = best_of(lambda: read_moves(lines), runs=1)
                gplan = plan_moves(gmoves, machine, stops=meta.stops)
                est = gplan.total + meta.dwell_s
                naive = naive_move_times(moves).sum()
                sim_text, ratio_text = "-", "-"
                if run_gcode is not None:
                    sim = simulated_motion_time(run_gcode, lines, profile)
                    if sim:
                        ratios.append(est / sim)
                        sim_text, ratio_text = f"{sim:10.1f}", f"{est / sim:8.4f}"
                print(f"{path.stem:24} {profile:15} {preset:8} {len(moves):8d} "
                      f"{secs * 1e3:7.1f} {len(moves) / secs / 1e6:8.2f} "
                      f"{len(lines) / rsecs / 1e3:13.0f} {est:10.1f} "
                      f"{plan.total / naive:7.3f} {sim_text:>10} {ratio_text:>8}", flush=True)
    if ratios:
        worst = max(ratios, key=lambda r: abs(r - 1))
        print(f"estimate / simulator: worst {worst:.4f} ({abs(worst - 1) * 100:.2f} % off), "
              f"mean |error| {sum(abs(r - 1) for r in ratios) / len(ratios) * 100:.2f} %")


if __name__ == "__main__":
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    main()
