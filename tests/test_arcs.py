"""G2/G3 arcs: read as the chords Marlin plans, timed and measured as the firmware runs them."""
from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.sim import run_gcode
from drivers.sim.arcs import arc_targets
from host.config import load_printer
from slicer.arcs import MIN_CIRCLE_SEGMENTS, arc_centre_offset, arc_fractions
from slicer.estimate import plan_moves
from slicer.gcode_reader import read_moves

CIRCLES = 20
RADIUS = 10.0
E_PER_CIRCLE = 3.0


def circles_file() -> list[str]:
    """Twenty full circles of r = 10 mm at 30 mm/s, each extruding 3 mm of filament."""
    lines = ["G90", "M83", "G1 X100 Y100 Z0.2 F6000"]
    lines += [f"G2 I{RADIUS:g} J0 E{E_PER_CIRCLE:g} F1800"] * CIRCLES
    return lines


def test_a_quarter_arc_lies_on_its_circle_and_ends_on_its_end_point():
    offset = arc_centre_offset((10.0, 0.0), (0.0, 10.0), -10.0, 0.0, None, clockwise=False)
    points, done = arc_fractions((10.0, 0.0), (0.0, 10.0), offset, clockwise=False)
    assert np.allclose(np.hypot(points[:, 0], points[:, 1]), 10.0)
    angles = np.arctan2(points[:, 1], points[:, 0])
    assert np.all(np.diff(angles) > 0)  # counter-clockwise, monotonic
    assert tuple(points[-1]) == (0.0, 10.0) and done[-1] == 1.0
    # 15.7 mm of arc in 1 mm chords, but at least 72 per turn: 18 for a quarter
    assert len(points) == math.ceil(MIN_CIRCLE_SEGMENTS / 4)


def test_r_form_finds_the_centre_the_i_j_form_names():
    for clockwise, r, centre in ((False, 10.0, (0.0, 0.0)), (True, 10.0, (10.0, 10.0)),
                                 (False, -10.0, (10.0, 10.0))):
        offset = arc_centre_offset((10.0, 0.0), (0.0, 10.0), None, None, r, clockwise)
        assert offset == pytest.approx((centre[0] - 10.0, centre[1] - 0.0), abs=1e-9)


def test_a_counter_clockwise_circle_has_at_least_72_chords():
    points, _ = arc_fractions((0.0, 0.0), (0.0, 0.0), (RADIUS, 0.0), clockwise=False)
    assert len(points) == MIN_CIRCLE_SEGMENTS
    assert tuple(points[-1]) == (0.0, 0.0)


def test_bad_arc_parameters_are_no_move():
    assert arc_centre_offset((0.0, 0.0), (5.0, 5.0), None, None, None, clockwise=True) is None
    assert arc_centre_offset((1.0, 1.0), (1.0, 1.0), None, None, 5.0, clockwise=True) is None


def test_full_circles_are_read_with_their_length_and_filament():
    moves, meta = read_moves(circles_file())
    assert meta.arcs == CIRCLES
    assert moves["e"][-1] == pytest.approx(CIRCLES * E_PER_CIRCLE)
    arc = moves[moves["e"] > 0]
    xy = np.column_stack([moves["x"], moves["y"]])
    length = np.hypot(*np.diff(xy, axis=0).T).sum() - math.hypot(100, 100)
    # a clockwise circle back to its start is 62.8 mm in 1 mm chords: 62 of them (Marlin's
    # 72-a-turn floor applies to the counter-clockwise reading only)
    chords = math.floor(2 * math.pi * RADIUS)
    chord_circle = 2 * chords * RADIUS * math.sin(math.pi / chords)
    assert length == pytest.approx(CIRCLES * chord_circle, rel=1e-9)
    assert np.allclose(np.hypot(arc["x"] - 110.0, arc["y"] - 100.0), RADIUS)


def test_full_circles_take_their_length_over_the_speed_not_seconds():
    machine = load_printer("generic_marlin").machine
    moves, meta = read_moves(circles_file())
    total = plan_moves(moves, machine, stops=meta.stops).total
    # 20 turns of 62.8 mm at 30 mm/s is about 42 s; corners of 5 degrees barely slow it
    at_speed = CIRCLES * 2 * math.pi * RADIUS / 30.0
    assert at_speed < total < at_speed * 1.1


def test_arcs_run_and_time_exactly_as_their_chords_written_as_g1():
    """The simulator and the estimate each take an arc as the G1 chords it is cut into."""
    lines = circles_file()
    moves, meta = read_moves(lines)
    chords = ["G90", "M82"] + [f"G1 X{r['x']:.6f} Y{r['y']:.6f} Z{r['z']:.4f} E{r['e']:.6f} "
                               f"F{r['f'] * 60:.0f}" for r in moves[1:]]
    machine = load_printer("generic_marlin").machine
    as_g1, g1_meta = read_moves(chords)
    assert plan_moves(moves, machine, stops=meta.stops).total == pytest.approx(
        plan_moves(as_g1, machine, stops=g1_meta.stops).total, rel=1e-6)
    arcs_run, g1_run = run_gcode(lines), run_gcode(chords)
    assert not arcs_run.halted
    assert arcs_run.total_time == pytest.approx(g1_run.total_time, rel=1e-6)
    assert arcs_run.total_time > CIRCLES * 2 * math.pi * RADIUS / 30.0


def test_simulated_arc_chords_match_the_readers():
    start, target = [10.0, 0.0, 0.0, 0.0], [0.0, 10.0, 1.0, 2.0]
    chords = arc_targets(start, target, {"I": -10.0, "J": 0.0}, clockwise=False)
    points, done = arc_fractions((10.0, 0.0), (0.0, 10.0), (-10.0, 0.0), False, dz=1.0)
    assert np.allclose([c[:2] for c in chords], points)
    assert np.allclose([c[2] for c in chords], done * 1.0)
    assert np.allclose([c[3] for c in chords], done * 2.0)
    assert arc_targets(start, target, {}, clockwise=False) == []


def test_estimate_and_simulator_agree_on_circles_from_power_on():
    """Both start where Marlin believes it is at power-on, 0, 0, 0 (real Marlin's first M114
    says X:0.00 Y:0.00 Z:0.00): the file's first travel is the same 141 mm for both. (The
    simulator once started mid-bed 10 mm up: 9.8 mm of Z at 5 mm/s made it 1.3 % longer.)"""
    lines = circles_file()
    moves, meta = read_moves(lines)
    estimate = plan_moves(moves, load_printer("generic_marlin").machine, stops=meta.stops).total
    assert run_gcode(lines + ["M400"]).total_time == pytest.approx(estimate, rel=1e-4)
