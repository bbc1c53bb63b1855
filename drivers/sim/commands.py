"""G-code handlers of the simulated firmware. Each is a generator returning whether to say ok.

Output formats follow the firmware sources named in profiles.py (M105/M109/M190/M114/M115).
"""
from __future__ import annotations

import math
import re
from collections.abc import Iterator
from typing import TYPE_CHECKING

from drivers.sim.extrusion import checked as extrusion_checked, m_cold_extrude
from drivers.sim.arcs import arc_targets
from drivers.sim.planner import trapezoid_time

if TYPE_CHECKING:
    from drivers.sim.firmware import Firmware
    from drivers.sim.lineproto import Accepted
    from drivers.sim.record import Executed

MOVES = frozenset({"G0", "G1", "G2", "G3"})
STEPS_PER_MM = (80.0, 80.0, 400.0, 93.0)  # M114's Count below, and the banner's M92
MIN_STEPS_PER_SEGMENT = 6  # Marlin 2 Configuration_adv.h (Marlin 1.0: DROP_SEGMENTS 5)
_WORD = re.compile(r"([A-Za-z])\s*([-+]?(?:\d+\.?\d*|\.\d+))?")
TEMP_HYSTERESIS = 3.0
HOTEND_OVERSHOOT = 15.0  # Marlin 2 limits M104 targets to HEATER_0_MAXTEMP - 15
BED_OVERSHOOT = 10.0


def parse(command: str) -> tuple[str, dict[str, float | None]]:
    """("G1", {"X": 10.0, "F": 3000.0}); the code upper-cased, letters without a value None."""
    words = _WORD.findall(command.split("*", 1)[0])
    if not words:
        return command.strip().upper(), {}
    letter, number = words[0]
    code = letter.upper() + (str(int(float(number))) if number else "")
    params: dict[str, float | None] = {}
    for letter, number in words[1:]:
        params.setdefault(letter.upper(), float(number) if number else None)
    return code, params


def heater_states(f: "Firmware") -> str:
    """Marlin 2 print_heater_states(): ` T:21.00 /0.00 B:21.00 /0.00 @:0 B@:0`."""
    d = f.fw.temp_decimals
    h, b = f.hotend, f.bed
    return (f" T:{h.reading(f.now):.{d}f} /{h.target:.{d}f} B:{b.reading(f.now):.{d}f} "
            f"/{b.target:.{d}f} @:{h.power(f.now)} B@:{b.power(f.now)}")


def run(f: "Firmware", code: str, p: dict, acc: "Accepted", entry: "Executed"
        ) -> Iterator[float]:
    handler = None if code in MISSING.get(f.fw.name, ()) else HANDLERS.get(code)
    if handler is None:
        if f.fw.unknown_gm_silent and code[:1] in "GM" and code[1:].isdigit():
            return True
        f.emit(f'echo:Unknown command: "{acc.command}"')
        return True
    result = yield from handler(f, p, entry)
    return result is not False


def _nothing(f, p, entry):
    return True
    yield  # noqa: the handlers are all generators


# -- motion ------------------------------------------------------------------------------------
def g_move(f: "Firmware", p: dict, entry: "Executed", clockwise: bool | None = None):
    """G0/G1, and G2/G3 (`clockwise` set) as the chords plan_arc cuts them into."""
    if f.stopped:
        entry.end = f.now
        return not f.fw.ok_moves_on_receive
    if p.get("F"):
        f.feedrate = p["F"] / 60.0
    target = list(f.position)
    for i, axis in enumerate("XYZE"):
        v = p.get(axis)
        if v is None:
            continue
        relative = f.relative or (axis == "E" and f.e_relative)
        target[i] = f.position[i] + v if relative else v
    chords = [target] if clockwise is None else arc_targets(f.position, target, p, clockwise)
    queued = False
    for chord in chords:
        delta = tuple(t - c + u for t, c, u in zip(chord, f.position, f.unplanned))
        if delta[3]:
            delta = extrusion_checked(f, delta)
        f.position = chord
        if max(abs(round(d * s)) for d, s in zip(delta, STEPS_PER_MM)) < MIN_STEPS_PER_SEGMENT:
            # planner.cpp: a segment of fewer steps is not planned, and its distance goes
            # with the next one (planner.position stays); M114's Count lags meanwhile
            f.unplanned = list(delta)
            continue
        f.unplanned = [0.0, 0.0, 0.0, 0.0]
        yield from f.wait_planner_slot()
        queued |= f.planner.add_move(delta, f.feedrate * f.feed_pct / 100.0, f.now, entry)
    if not queued:
        entry.start = entry.end = f.now
    return not f.fw.ok_moves_on_receive


def g_arc_cw(f: "Firmware", p: dict, entry: "Executed"):
    return g_move(f, p, entry, clockwise=True)


def g_arc_ccw(f: "Firmware", p: dict, entry: "Executed"):
    return g_move(f, p, entry, clockwise=False)


def g_dwell(f: "Firmware", p: dict, entry):
    yield from f.synchronize()
    seconds = (p.get("P") or 0.0) / 1000.0
    if p.get("S") is not None:
        seconds = p["S"]
    yield from f.sleep_until(f.now + seconds)
    return True


def _axis_accel(f: "Firmware", axis: int) -> float:
    return min(f.machine.acceleration, f.machine.max_acceleration[axis])


def g_home(f: "Firmware", p: dict, entry):
    yield from f.synchronize()
    axes = [i for i, a in enumerate("XYZ") if a in p] or [0, 1, 2]
    bump = (5.0, 5.0, 2.0)  # HOMING_BUMP_MM, re-approached at 1/2 speed (HOMING_BUMP_DIVISOR)
    order = [a for a in (2, 0, 1) if a in axes] if f.fw.home_to_max[2] else \
        [a for a in (0, 1, 2) if a in axes]
    t = f.now
    for axis in order:
        home = f.machine.bed[axis] if f.fw.home_to_max[axis] else 0.0
        v = f.fw.homing_feedrate[axis]
        a = _axis_accel(f, axis)
        dist = abs(f.position[axis] + f.carriage_offset[axis] - home)
        t += trapezoid_time(0, 0, v, a, dist) if dist > 0 else 0.0
        t += trapezoid_time(0, 0, v, a, bump[axis]) + trapezoid_time(0, 0, v / 2, a, bump[axis])
        f.position[axis] = home
        f.carriage_offset[axis] = 0.0
        f.unplanned[axis] = 0.0
    yield from f.sleep_until(t)
    return True


def g_probe_grid(f: "Firmware", p: dict, entry):
    """G29: a 3x3 probe grid (travel between points, two touches per point)."""
    yield from f.synchronize()
    x, y, _ = f.machine.bed
    a_xy, a_z = _axis_accel(f, 0), _axis_accel(f, 2)
    travel = trapezoid_time(0, 0, 133.0, a_xy, max(x, y) / 3)
    touch = 2 * trapezoid_time(0, 0, 4.0, a_z, 5.0) + 2 * trapezoid_time(0, 0, 2.0, a_z, 2.0)
    yield from f.sleep_until(f.now + 9 * (travel + touch))
    return True


def g_absolute(f, p, entry):
    f.relative = False
    return True
    yield


def g_relative(f, p, entry):
    f.relative = True
    return True
    yield


def g_set_position(f: "Firmware", p: dict, entry):
    for i, axis in enumerate("XYZE"):
        if p.get(axis) is not None:
            if i < 3:  # the carriage stays where it is
                f.carriage_offset[i] += f.position[i] - p[axis]
            f.position[i] = p[axis]
            f.unplanned[i] = 0.0  # the planner's position is set too
    if not any(a in p for a in "XYZE"):
        f.carriage_offset = [c + o for c, o in zip(f.position, f.carriage_offset)]
        f.position = [0.0, 0.0, 0.0, 0.0]
        f.unplanned = [0.0, 0.0, 0.0, 0.0]
    return True
    yield


def m_synchronize(f: "Firmware", p: dict, entry):
    yield from f.synchronize()
    return True


def m_e_absolute(f, p, entry):
    f.e_relative = False
    return True
    yield


def m_e_relative(f, p, entry):
    f.e_relative = True
    return True
    yield


# -- temperatures --------------------------------------------------------------------------------
def _clamp_hotend(f: "Firmware", t: float) -> float:
    return min(t, f.machine.hotend_max_temp - (0 if f.fw.name == "um2" else HOTEND_OVERSHOOT))


def _clamp_bed(f: "Firmware", t: float) -> float:
    return min(t, f.machine.bed_max_temp - (0 if f.fw.name == "um2" else BED_OVERSHOOT))


def m_set_hotend(f: "Firmware", p: dict, entry):
    if p.get("S") is not None:
        f.hotend.set_target(_clamp_hotend(f, p["S"]), f.now)
    return True
    yield


def m_set_bed(f: "Firmware", p: dict, entry):
    if p.get("S") is not None:
        f.bed.set_target(_clamp_bed(f, p["S"]), f.now)
    return True
    yield


def m_report_temps(f: "Firmware", p: dict, entry):
    f.emit("ok" + heater_states(f))
    return False  # M105 says its own ok
    yield


def _wait_line(f: "Firmware", residency_left: float | None, bed: bool) -> str:
    w = "?" if residency_left is None else str(int(max(0.0, residency_left)))
    if f.fw.name == "um2":
        if bed:
            return f"T:{f.hotend.reading(f.now):.2f} E:0 B:{f.bed.reading(f.now):.1f}"
        return f"T:{f.hotend.reading(f.now):.1f} E:0 W:{w}"
    return heater_states(f) + f" W:{w}"


def _wait_heater(f: "Firmware", heater, residency: float, no_wait_for_cooling: bool, bed: bool):
    """Marlin 2 wait_for_hotend()/wait_for_bed(); the UM2 loops when f.fw.name == "um2"."""
    window = f.fw.temp_window
    target = heater.target
    um2 = f.fw.name == "um2"
    heating = heater.reading(f.now) < target
    if no_wait_for_cooling and not heating:
        return
    next_line = f.now + 1.0 if um2 else f.now  # Marlin 2 prints at once, the UM2 after 1 s
    residency_start: float | None = None
    first = True
    if f.wait_broken_at <= f.now:
        f.wait_broken_at = math.inf  # an M108 from before this wait (wait_for_heatup = true)
    while True:
        if f.wait_broken_at <= f.now:  # M108 (EMERGENCY_PARSER): the wait ends, then its ok
            f.wait_broken_at = math.inf
            return
        temp = heater.reading(f.now)
        if um2 and bed:
            done = temp >= target - window
        elif residency > 0:
            if residency_start is None and abs(target - temp) < window:
                residency_start = f.now + (residency / 3 if first and not um2 else 0.0)
            elif residency_start is not None and abs(target - temp) > TEMP_HYSTERESIS:
                residency_start = f.now
            done = residency_start is not None and f.now >= residency_start + residency
        else:
            done = (temp >= target - window) if heating else (temp <= target + window)
        first = False
        if done:
            return
        if f.now >= next_line:
            left = None if residency_start is None else residency_start + residency - f.now
            f.emit(_wait_line(f, left, bed))
            next_line = f.now + 1.0
        if residency_start is not None:
            change = residency_start + residency
        elif heating:
            change = heater.time_to_reach(target - window + 1e-6, f.now)
        else:
            change = heater.time_to_reach(target + window - 1e-6, f.now)
        yield max(f.now, min(next_line, change, f.wait_broken_at))


def m_wait_hotend(f: "Firmware", p: dict, entry):
    value = p.get("S") if p.get("S") is not None else p.get("R")
    if value is not None:
        f.hotend.set_target(_clamp_hotend(f, value), f.now)
    yield from _wait_heater(f, f.hotend, f.fw.residency_hotend, p.get("S") is not None, False)
    return True


def m_wait_bed(f: "Firmware", p: dict, entry):
    value = p.get("S") if p.get("S") is not None else p.get("R")
    if value is not None:
        f.bed.set_target(_clamp_bed(f, value), f.now)
    yield from _wait_heater(f, f.bed, f.fw.residency_bed, p.get("S") is not None, True)
    return True


def m_autoreport(f: "Firmware", p: dict, entry):
    interval = p.get("S") or 0.0
    f.autoreport_interval = interval
    f.autoreport_next = f.now + interval if interval > 0 else math.inf
    return True
    yield


# -- reports and settings ----------------------------------------------------------------------
def m_line_number(f: "Firmware", p: dict, entry):
    if p.get("N") is not None:
        f.last_n = int(p["N"])
    return True
    yield


def m_position(f: "Firmware", p: dict, entry):
    x, y, z, e = f.position
    # Count is the planner's position (report_current_position_projected): without a
    # segment folded into the next one
    cx, cy, cz = (round((c - u) * s) for c, u, s in zip(f.position[:3], f.unplanned, STEPS_PER_MM))
    f.emit(f"X:{x:.2f} Y:{y:.2f} Z:{z:.2f} E:{e:.2f} Count X:{cx} Y:{cy} Z:{cz}")
    return True
    yield


def m_firmware_info(f: "Firmware", p: dict, entry):
    f.emit(f.fw.firmware_name)
    for name, value in f.fw.capabilities:
        f.emit(f"Cap:{name}:{value}")
    return True
    yield


def m_keepalive(f: "Firmware", p: dict, entry):
    if p.get("S") is not None:
        f.keepalive_interval = min(60.0, max(0.0, p["S"]))
    else:
        f.emit(f"echo:M113 S{int(f.keepalive_interval)}")
    return True
    yield


def m_kill(f: "Firmware", p: dict, entry):
    """M112 reached the queue (firmware without EMERGENCY_PARSER): kill()."""
    f.emit("Error:Printer halted. kill() called!")
    f.halt_requested = True
    yield math.inf  # never returns: the simulator halts the firmware


def m_restart(f: "Firmware", p: dict, entry):
    """M999: leave the Stopped state and ask for the line after the last one taken."""
    f.stopped = False
    if p.get("S"):
        return True
    f.request_resend()
    return True
    yield


def m_acceleration(f: "Firmware", p: dict, entry):
    from dataclasses import replace
    changes = {}
    if p.get("S") is not None:
        changes.update(acceleration=p["S"], travel_acceleration=p["S"])
    if p.get("P") is not None:
        changes["acceleration"] = p["P"]
    if p.get("T") is not None:
        key = "retract_acceleration" if f.fw.classic_jerk else "travel_acceleration"
        changes[key] = p["T"]
    if p.get("R") is not None:
        changes["retract_acceleration"] = p["R"]
    _set_machine(f, replace(f.machine, **changes))
    return True
    yield


def m_axis_limits(f: "Firmware", p: dict, entry, field_name: str):
    from dataclasses import replace
    values = list(getattr(f.machine, field_name))
    for i, axis in enumerate("XYZE"):
        if p.get(axis) is not None:
            values[i] = p[axis]
    _set_machine(f, replace(f.machine, **{field_name: tuple(values)}))
    return True
    yield


def m_jerk(f: "Firmware", p: dict, entry):
    from dataclasses import replace
    jerk = list(f.machine.jerk)
    for i, axis in enumerate("XZE"):
        if p.get(axis) is not None:
            jerk[i] = p[axis]
    changes = {"jerk": tuple(jerk)}
    if p.get("J") is not None:
        changes["junction_deviation"] = p["J"]
    _set_machine(f, replace(f.machine, **changes))
    return True
    yield


def _set_machine(f: "Firmware", machine) -> None:
    f.machine = machine
    f.planner.m = machine


def m_feed_pct(f: "Firmware", p: dict, entry):
    if p.get("S") is not None:
        f.feed_pct = p["S"]
    return True
    yield


HANDLERS = {
    "G0": g_move, "G1": g_move, "G2": g_arc_cw, "G3": g_arc_ccw, "G4": g_dwell, "G20": _nothing,
    "G21": _nothing, "G28": g_home, "G29": g_probe_grid, "G90": g_absolute, "G91": g_relative,
    "G92": g_set_position,
    "M17": _nothing, "M18": m_synchronize, "M84": m_synchronize, "M73": _nothing,
    "M75": _nothing, "M76": _nothing, "M77": _nothing, "M82": m_e_absolute,
    "M83": m_e_relative, "M104": m_set_hotend, "M105": m_report_temps, "M106": _nothing,
    "M107": _nothing, "M108": _nothing, "M109": m_wait_hotend, "M110": m_line_number,
    "M112": m_kill, "M113": m_keepalive, "M114": m_position, "M115": m_firmware_info,
    "M117": _nothing, "M118": _nothing, "M140": m_set_bed, "M155": m_autoreport, "M190": m_wait_bed,
    "M201": lambda f, p, e: m_axis_limits(f, p, e, "max_acceleration"),
    "M203": lambda f, p, e: m_axis_limits(f, p, e, "max_feedrate"),
    "M204": m_acceleration, "M205": m_jerk, "M220": m_feed_pct, "M221": _nothing,
    "M302": m_cold_extrude, "M400": m_synchronize, "M500": _nothing, "M501": _nothing,
    "M502": _nothing,
    "M999": m_restart, "T0": _nothing,
}


# codes the firmware was built without (they fall through to its unknown-command handling)
# (M108 is Marlin 1.1's; in the queue it does nothing where the emergency parser acted)
MISSING = {"um2": {"M108", "M113", "M155", "G29"}, "raise3d": {"G29"}}
