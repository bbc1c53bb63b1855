"""The simulator's machine model: move timing from Marlin's planner, heaters, the planner queue."""
from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pytest

from drivers.sim import Simulator, run_gcode
from sim_helpers import pty_printer, send, until_ok

PRINTERS = Path(__file__).resolve().parents[1] / "config" / "printers"


def machine(name: str) -> dict:
    with (PRINTERS / f"{name}.toml").open("rb") as fh:
        return tomllib.load(fh)["machine"]


def trapezoid(v0: float, v1: float, v: float, a: float, length: float) -> float:
    """Textbook trapezoid: accelerate v0->v, cruise, decelerate v->v1 (enough length assumed)."""
    d_acc, d_dec = (v * v - v0 * v0) / (2 * a), (v * v - v1 * v1) / (2 * a)
    assert d_acc + d_dec <= length
    return (v - v0) / a + (v - v1) / a + (length - d_acc - d_dec) / v


def move_time(result, command: str) -> float:
    entry = next(e for e in result.record if e.command == command)
    return entry.end - entry.start


def test_100mm_at_f3000_takes_2s_plus_the_ramps():
    a = machine("generic_marlin")["acceleration"]
    result = run_gcode(["G92 X0 Y0", "G1 X100 F3000"], "generic_marlin")
    expected = trapezoid(0, 0, 50.0, a, 100.0)  # starts and ends at rest
    assert expected == pytest.approx(2.0 + 50.0 / a)
    assert move_time(result, "G1 X100 F3000") == pytest.approx(expected, abs=1e-3)


def test_100mm_over_the_pty_has_the_same_simulated_duration():
    a = machine("generic_marlin")["acceleration"]
    with pty_printer("generic_marlin") as (server, port):
        send(port, "G92 X0 Y0", "G1 X100 F3000", "M400")
        until_ok(port), until_ok(port), until_ok(port)
        move = server.simulator.record[1]
    assert move.command == "G1 X100 F3000"
    assert move.end - move.start == pytest.approx(trapezoid(0, 0, 50.0, a, 100.0), abs=1e-3)


def test_classic_jerk_starts_at_half_the_jerk():
    """The UM2 firmware (Marlin 1.0) enters a move from rest at max_xy_jerk / 2."""
    m = machine("ultimaker2plus")
    a, jerk = m["acceleration"], m["jerk"][0]
    result = run_gcode(["G92 X0 Y0", "G1 X100 F3000"], "ultimaker2plus")
    expected = trapezoid(jerk / 2, 0, 50.0, a, 100.0)
    assert move_time(result, "G1 X100 F3000") == pytest.approx(expected, abs=1e-3)


@pytest.mark.parametrize("printer", ["generic_marlin", "ultimaker2plus"])
def test_lookahead_joins_collinear_moves(printer):
    """Two 50 mm moves queued behind a running one take as long as one 100 mm move."""
    one = run_gcode(["G92 X0 Y0", "G1 X100 F3000", "G1 X200"], printer)
    two = run_gcode(["G92 X0 Y0", "G1 X100 F3000", "G1 X150", "G1 X200"], printer)
    # (from the first move's start: Marlin 2 holds a lone first block up to 100 ms)
    assert two.total_time - two.record[1].start == pytest.approx(
        one.total_time - one.record[1].start, abs=1e-6)


def test_junction_deviation_slows_a_right_angle():
    m = machine("generic_marlin")
    a, jd = m["acceleration"], m["junction_deviation"]
    sin_half = math.sqrt(0.5)  # half of the 90 degree turn
    v_corner = math.sqrt(a * jd * sin_half / (1 - sin_half))
    result = run_gcode(["G92 X0 Y0", "G1 X50 F3000", "G1 Y50"], "generic_marlin")
    expected = trapezoid(0, v_corner, 50.0, a, 50.0) + trapezoid(v_corner, 0, 50.0, a, 50.0)
    assert result.total_time - result.record[1].start == pytest.approx(expected, abs=1e-3)


def test_max_feedrate_caps_a_z_move():
    m = machine("generic_marlin")
    vz, az = m["max_feedrate"][2], m["max_acceleration"][2]
    result = run_gcode(["G92 Z0", "G1 Z20 F6000"], "generic_marlin")
    assert move_time(result, "G1 Z20 F6000") == pytest.approx(
        trapezoid(0, 0, vz, az, 20.0), abs=1e-3)


def test_a_full_planner_delays_the_ok():
    """BLOCK_BUFFER_SIZE 16 holds 15 moves: the 16th G1 is taken (and acknowledged) only once
    the first move has run."""
    with pty_printer("marlin2", rx_buffer=1024) as (server, port):  # room for all lines
        send(port, "G92 X0", *(f"G1 X{10 * (i + 1)} F600" for i in range(17)))  # 1 s moves
        for _ in range(18):
            until_ok(port)
        sim = server.simulator
        ok_times = [t for t, d, text in sim.transcript if d == "<" and text == "ok"]
        moves = sim.record[1:]
    first_end = moves[0].end
    assert all(t < first_end for t in ok_times[1:16])  # the G92 and 15 moves
    assert ok_times[16] == pytest.approx(first_end)  # the 16th move waited for a free block


def test_heater_approaches_its_target_like_a_first_order_system():
    sim = Simulator("marlin2", boot_time=0.0)
    sim.host_write(b"M104 S200\n", 1.0)
    temps = []
    for t in range(5, 100, 5):
        sim.host_write(b"M105\n", float(t))
        sim.run_until(t + 1.0)
        temps.append(sim.firmware.hotend.reading(sim.now))
    rises = [b - a for a, b in zip(temps, temps[1:])]
    heating = [r for r in rises if r > 0]
    assert all(x >= y for x, y in zip(heating, heating[1:]))  # ever slower approach
    assert max(temps) == pytest.approx(200.0) and all(t <= 200.0 for t in temps)


def test_run_gcode_records_every_command_once_in_order():
    lines = ["G28", "M83", "G1 X10 Y10 F6000", "; a comment", "G1 X20 E1 F1200", "G4 P500",
             "M400", ""]
    result = run_gcode(lines, "generic_marlin")
    assert result.record.commands() == ["G28", "M83", "G1 X10 Y10 F6000", "G1 X20 E1 F1200",
                                        "G4 P500", "M400"]
    moves = result.record[2:4]
    assert moves[0].end <= moves[1].start  # the stepper runs moves one after the other
    dwell = result.record[4]
    assert dwell.end - moves[1].end == pytest.approx(0.5)  # G4 waits for the moves first
    assert result.total_time == pytest.approx(result.record[-1].end)


def test_sans_io_simulation_is_deterministic():
    def run():
        sim = Simulator("ultimaker2plus", boot_time=0.5)
        for i, cmd in enumerate(["M104 S100", "G28", "G1 X50 F3000", "M109 S100", "M105"]):
            sim.host_write(f"{cmd}\n".encode(), 1.0 + i * 0.01)
        sim.run_until(300.0)
        return sim.transcript

    assert run() == run()


def test_a_long_run_keeps_every_byte_past_two_to_the_twenty_sim_seconds():
    """A line sent after 2**20 sim seconds (12 days at speed-up 1, 52 s at 20000) arrives
    whole when its end is due. A fixed rounding slack once let some lengths arrive one byte
    short, and the pty printer raised SimulatorStuck and went silent (3DBenchy at speed-up
    20000 on a busy machine)."""
    from drivers.sim.link import InboundLink

    short = []
    for k in range(200):  # lines of every length from 6 to 205 bytes
        line = b"G1 X1" + b"0" * k + b"\n"
        link = InboundLink(115200, 0.0, 1024)
        link.send(line, 2.0 ** 20 + k * 0.37)
        link.deliver(link.next_eol_arrival())
        if len(link.ring) != len(line):
            short.append(len(line))
    assert not short, f"{len(short)} of 200 lines arrived short (lengths {short[:5]}...)"


def test_power_on_position_is_zero_but_homing_still_travels_from_the_carriage():
    """Marlin reports X:0 Y:0 Z:0 before homing (as the estimate assumes); the carriage is
    physically elsewhere, so G28 still takes its travel, and a G92 does not move it."""
    run = run_gcode(["G1 X10 Y0 Z0 F3000", "M400"], "generic_marlin")
    assert move_time(run, "G1 X10 Y0 Z0 F3000") == pytest.approx(
        trapezoid(0, 0, 50.0, machine("generic_marlin")["acceleration"], 10.0), abs=1e-3)
    plain = run_gcode(["G28 X", "M400"], "generic_marlin").time_of("G28")
    after_g92 = run_gcode(["G92 X0", "G28 X", "M400"], "generic_marlin").time_of("G28")
    moved_first = run_gcode(["G1 X50 F3000", "G28 X", "M400"], "generic_marlin").time_of("G28")
    assert after_g92 == pytest.approx(plain)
    assert moved_first > plain  # 50 mm further from the X endstop
