"""The estimate against a planner we did not write: Klipper's lookahead, set to Marlin's limits.

Klipper's `klippy/toolhead.py` (its `Move` and `LookAheadQueue`) and the extruder's limits and
junction rule (`PrinterExtruder.check_move` / `calc_junction` in `klippy/kinematics/extruder.py`)
are loaded from a Klipper checkout and driven in batch over each model's move array: the same
rows the estimate plans (slicer.gcode_reader), fed to Klipper's own code, which plans them with
its own junction and trapezoid arithmetic. Only the modules it imports for its real-time side
(mcu, chelper, stepper) are stubbed, and a few lines here apply the per-axis limits the way
Klipper's cartesian kinematics applies its Z limit (`Move.limit_speed`).

Set to the profile (generic_marlin): max_accel = the print / travel acceleration (per move),
junction deviation = the profile's (Klipper's square_corner_velocity is sqrt(jd * accel /
(sqrt(2) - 1)); the bench sets Klipper's junction_deviation field itself), minimum_cruise_ratio
0 (Marlin's plain trapezoids), extrude-only moves at the retract acceleration and E's maximum
feed rate, the per-axis maximum feed rates and accelerations, and a full stop wherever the
estimate stops (a dwell, a heat-up wait). Klipper's instantaneous_corner_velocity for E has no
Marlin counterpart (Marlin folds E into its junction vector) and is off unless given.

What still differs by design, printed per model as the two estimates side by side:
- lookahead: the estimate's is Marlin's 15 blocks; Klipper flushes here only at stops (the
  "inf" column is the estimate with unlimited lookahead, the like-for-like figure);
- Klipper stops at every junction with an extrude-only move; Marlin's junction deviation runs
  through it (a few ms per retraction);
- Klipper limits every junction by its centripetal rule (half the move with the arc), Marlin
  only below 1 mm and past 135 degrees (JD_HANDLE_SMALL_SEGMENTS);
- Marlin's MINIMUM_PLANNER_SPEED (0.05 mm/s) floor at full reversals.
The "est stop" column is the estimate with a stop at every junction with an extrude-only move,
so its ratio shows what is left once the second difference is taken out.

    .venv/bin/python bench/bench_estimate_klipper.py --klipper ~/klipper \
        [--models all|design_a,sphere,...] [--icv 1.0]

`--klipper` is a Klipper checkout or its git directory (git clone
https://github.com/Klipper3d/klipper; ADAHOST_KLIPPER sets the default). Prints, per model, the
moves, the estimate (15-block and unlimited lookahead), Klipper's time and the ratios; asserts
nothing.
"""
from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import time
import types
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))
from bench_estimate_firmware import MODELS  # noqa: E402  (the shared models' folder)

SHARED_MODELS = MODELS


def klipper_source(where: Path, path: str) -> str:
    """A file of the Klipper checkout (a work tree, or a bare git directory)."""
    if (where / path).is_file():
        return (where / path).read_text()
    return subprocess.run(["git", "--git-dir", str(where), "show", f"HEAD:{path}"], check=True,
                          capture_output=True, text=True).stdout


def load_klipper(where: Path) -> tuple[types.ModuleType, types.ModuleType]:
    """Klipper's toolhead and extruder modules, with their real-time imports stubbed."""
    for name in ("mcu", "chelper", "stepper", "kinematics", "kinematics.extruder"):
        sys.modules.setdefault(name, types.ModuleType(name))
    modules = []
    for name, path in (("klipper_extruder", "klippy/kinematics/extruder.py"),
                       ("klipper_toolhead", "klippy/toolhead.py")):
        module = types.ModuleType(name)
        exec(compile(klipper_source(where, path), f"klipper:{path}", "exec"), module.__dict__)
        modules.append(module)
    extruder, toolhead = modules
    return toolhead, extruder


class MarlinLimits:
    """What Klipper's Move reads from its toolhead, set per move to the profile's limits, and
    the extruder whose check_move/calc_junction Klipper calls (its own methods, unbound)."""

    def __init__(self, machine, extruder_module, icv: float | None) -> None:
        self.machine = machine
        self.max_velocity = max(machine.max_feedrate[:3])
        self.max_accel = machine.acceleration
        self.junction_deviation = machine.junction_deviation
        self.mcr_pseudo_accel = machine.acceleration  # minimum_cruise_ratio 0
        cls = extruder_module.PrinterExtruder
        e = types.SimpleNamespace(
            heater=types.SimpleNamespace(can_extrude=True), max_e_dist=1e9,
            max_e_velocity=machine.max_feedrate[3], max_e_accel=machine.retract_acceleration,
            max_extrude_ratio=1e9, nozzle_diameter=machine.nozzle_diameter,
            instant_corner_v=math.inf if icv is None else icv, filament_area=1.0)
        self.extra_axes = [types.SimpleNamespace(
            calc_junction=lambda prev, move, i: cls.calc_junction(e, prev, move, i),
            check_move=lambda move, i: cls.check_move(e, move, i))]

    def for_move(self, start, end) -> None:
        """Acceleration of the move's kind, as Marlin picks it (travel or print)."""
        m = self.machine
        extruding = end[3] != start[3]
        self.max_accel = m.acceleration if extruding else m.travel_acceleration
        self.mcr_pseudo_accel = self.max_accel

    def check_move(self, move) -> None:
        """Per-axis feed and acceleration limits, applied as Klipper's cartesian kinematics
        applies its Z limit (limit_speed with the axis's share of the move)."""
        m = self.machine
        for axis in range(3):
            d = abs(move.axes_d[axis])
            if d:
                share = move.move_d / d
                move.limit_speed(m.max_feedrate[axis] * share,
                                 m.max_acceleration[axis] * share)


def klipper_time(moves, stops, machine, toolhead_module, extruder_module,
                 icv: float | None) -> float:
    """Seconds of Klipper's plan for the rows (the first row is the starting position)."""
    limits = MarlinLimits(machine, extruder_module, icv)
    queue = toolhead_module.LookAheadQueue()
    Move = toolhead_module.Move
    total = 0.0

    def flush() -> float:
        done = queue.flush()
        return sum(mv.accel_t + mv.cruise_t + mv.decel_t for mv in done)

    xs, ys, zs, es, fs = (moves[k].tolist() for k in ("x", "y", "z", "e", "f"))
    stop_rows = stops.tolist() if stops is not None else [False] * len(xs)
    pos = (xs[0], ys[0], zs[0], es[0])
    for i in range(1, len(xs)):
        end = (xs[i], ys[i], zs[i], es[i])
        if stop_rows[i] and not queue.is_empty():
            total += flush()
        limits.for_move(pos, end)
        move = Move(limits, pos, end, fs[i])
        pos = end
        if not move.move_d:
            continue
        if move.is_kinematic_move:
            limits.check_move(move)
        if move.axes_d[3]:
            limits.extra_axes[0].check_move(move, 3)
        queue.add_move(move)
        if len(queue.queue) > 20000:  # bounded memory: flushing keeps what lookahead needs
            done = queue.flush(lazy=True)
            total += sum(mv.accel_t + mv.cruise_t + mv.decel_t for mv in done)
    return total + flush()


def stops_at_extrude_only(moves, stops):
    """The estimate's stops plus one at each junction with an extrude-only move, as Klipper
    plans them (the "est stop" column: what is left against Klipper once that design
    difference is taken out)."""
    import numpy as np

    end = np.stack([moves[a] for a in ("x", "y", "z", "e")])
    delta = np.diff(end, axis=1, prepend=end[:, :1])
    e_only = (np.sqrt((delta[:3] ** 2).sum(axis=0)) < 1e-9) & (delta[3] != 0)
    out = np.zeros(len(moves), dtype=bool) if stops is None else stops.copy()
    out |= e_only
    out[1:] |= e_only[:-1]
    return out


def models(spec: str) -> list[str]:
    if spec != "all":
        return [m for m in spec.split(",") if m]
    names = sorted(p.stem for p in SHARED_MODELS.glob("*.stl"))
    return names + ["sphere"]


def model_gcode(name: str) -> list[str]:
    """The model sliced with the paper preset on generic_marlin (the firmware bench's)."""
    from bench_estimate_firmware import model_gcode as sliced

    return sliced(name)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--klipper", default=os.environ.get("ADAHOST_KLIPPER"),
                        help="a Klipper checkout or its git directory")
    parser.add_argument("--models", default="all")
    parser.add_argument("--icv", type=float, default=None,
                        help="Klipper's instantaneous_corner_velocity for E (default: off)")
    args = parser.parse_args()
    if not args.klipper:
        raise SystemExit("bench_estimate_klipper: give --klipper (a checkout of "
                         "https://github.com/Klipper3d/klipper) or set ADAHOST_KLIPPER")
    toolhead_module, extruder_module = load_klipper(Path(args.klipper).expanduser())

    from host.config import load_printer
    from slicer.estimate import plan_moves
    from slicer.gcode_reader import read_moves

    machine = load_printer("generic_marlin").machine
    print(f"generic_marlin: accel {machine.acceleration:g}, jd {machine.junction_deviation:g}, "
          f"max feed {machine.max_feedrate}, max accel {machine.max_acceleration}; Klipper "
          f"instantaneous_corner_velocity {'off' if args.icv is None else args.icv}; "
          f"{time.strftime('%H:%M:%S')}")
    print(f"{'model':24} {'moves':>8} {'estimate':>10} {'est inf':>10} {'est stop':>10} "
          f"{'klipper':>10} {'est/kl':>7} {'inf/kl':>7} {'stop/kl':>7}")
    for name in models(args.models):
        moves, meta = read_moves(model_gcode(name))
        est = plan_moves(moves, machine, stops=meta.stops).total
        est_inf = plan_moves(moves, machine, stops=meta.stops, lookahead=None).total
        est_stop = plan_moves(moves, machine, stops=stops_at_extrude_only(moves, meta.stops)).total
        kl = klipper_time(moves, meta.stops, machine, toolhead_module, extruder_module, args.icv)
        print(f"{name:24} {len(moves):8d} {est:10.1f} {est_inf:10.1f} {est_stop:10.1f} "
              f"{kl:10.1f} {est / kl:7.4f} {est_inf / kl:7.4f} {est_stop / kl:7.4f}", flush=True)


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    main()
