"""The motion-model time estimate: closed-form cases and a plain per-move planner as a reference."""
from __future__ import annotations

import math

import numpy as np
import pytest

from slicer import moves as M
from slicer.estimate import move_times, plan_moves
from slicer.settings import MachineSpec


def machine(**changes) -> MachineSpec:
    base = dict(bed_x=220, bed_y=220, max_z=250, filament_diameter=1.75, hotend_max_temp=260,
                bed_max_temp=110, minimum_planner_speed=0.0)
    base.update(changes)
    return MachineSpec(**base)


def path(points, feed, kind=M.WALL_OUTER, e_per_mm=0.0) -> np.ndarray:
    """A move array through `points` (x, y[, z]) at `feed` mm/s, extruding e_per_mm."""
    pts = np.array([p if len(p) == 3 else (*p, 0.0) for p in points], dtype=float)
    arr = M.empty(len(pts))
    arr["x"], arr["y"], arr["z"] = pts.T
    seg = np.r_[0.0, np.linalg.norm(np.diff(pts, axis=0), axis=1)]
    arr["e"] = np.cumsum(seg) * e_per_mm
    arr["f"] = feed
    arr["kind"] = kind
    return arr


def test_long_straight_move_is_distance_over_speed_plus_speed_over_accel():
    # accelerate to v over v^2/2a, decelerate the same: t = d/v + v/a exactly
    t = move_times(path([(0, 0), (100, 0)], 50.0, e_per_mm=0.03), machine(acceleration=3000.0))
    assert t[0] == 0.0
    assert t[1] == pytest.approx(100 / 50 + 50 / 3000, rel=1e-12)


def test_short_move_never_reaches_its_feed_rate():
    # a triangle profile: t = 2 sqrt(d / a)
    t = move_times(path([(0, 0), (1, 0)], 300.0, e_per_mm=0.03), machine(acceleration=1000.0))
    assert t[1] == pytest.approx(2 * math.sqrt(1 / 1000), rel=1e-12)


def test_axis_feed_rate_limit_caps_a_diagonal_move():
    # the 45 degree move commanded at 300 mm/s: X and Y each limited to 100 -> 141.4 mm/s path
    m = machine(max_feedrate=(100.0, 100.0, 5.0, 25.0), travel_acceleration=1e9,
                max_acceleration=(1e9, 1e9, 1e9, 1e9))
    plan = plan_moves(path([(0, 0), (100, 100)], 300.0), m)
    assert plan.nominal[1] == pytest.approx(100 * math.sqrt(2))
    assert plan.times[1] == pytest.approx(1.0, rel=1e-6)


def test_z_move_uses_the_z_limits():
    m = machine(max_feedrate=(300.0, 300.0, 5.0, 25.0), max_acceleration=(3000, 3000, 100, 10000))
    plan = plan_moves(path([(0, 0, 0), (0, 0, 10)], 50.0, kind=M.TRAVEL), m)
    assert plan.nominal[1] == pytest.approx(5.0)
    assert plan.accel[1] == pytest.approx(100.0)
    assert plan.times[1] == pytest.approx(10 / 5 + 5 / 100)


def test_retract_only_move_uses_e_feed_rate_and_retract_acceleration():
    arr = M.empty(2)
    arr["e"] = [5.0, 4.0]
    arr["f"] = 60.0  # above the E max feed rate of 25
    m = machine(retract_acceleration=5000.0)
    plan = plan_moves(arr, m)
    assert plan.length[1] == pytest.approx(1.0)
    assert plan.nominal[1] == pytest.approx(25.0)
    assert plan.accel[1] == pytest.approx(5000.0)
    assert plan.times[1] == pytest.approx(1 / 25 + 25 / 5000)


def test_travel_and_print_moves_use_their_own_accelerations():
    travel = path([(0, 0), (100, 0)], 100.0, kind=M.TRAVEL)
    printed = path([(0, 0), (100, 0)], 100.0, e_per_mm=0.03)
    m = machine(acceleration=500.0, travel_acceleration=2000.0)
    assert plan_moves(travel, m).accel[1] == 2000.0
    assert plan_moves(printed, m).accel[1] == 500.0


def test_junction_deviation_corner_speed_is_marlins_formula():
    m = machine(junction_deviation=0.013, acceleration=3000.0)
    plan = plan_moves(path([(0, 0), (50, 0), (50, 50)], 60.0), m)
    s = math.sqrt(0.5)  # sin(90 deg / 2)
    assert plan.entry[2] == pytest.approx(math.sqrt(3000 * 0.013 * s / (1 - s)))
    assert plan.exit[1] == plan.entry[2]


def test_short_segments_of_a_circle_run_at_the_arc_speed():
    # 0.5 mm segments round a 5 mm radius: each junction turns by ~0.1 rad, and Marlin limits
    # v^2 to a * segment / turn (the centripetal limit of the arc they approximate), with the
    # turn from a polynomial good to 0.033 rad; junction deviation alone would allow ~177 mm/s
    r, n = 5.0, 63
    angles = np.linspace(0, 2 * np.pi, n + 1)
    pts = np.column_stack([r * np.cos(angles), r * np.sin(angles)]) + 50
    m = machine(junction_deviation=0.013, acceleration=3000.0)
    plan = plan_moves(path(pts, 300.0, e_per_mm=0.03), m, lookahead=None)
    seg, turn = 2 * r * math.sin(math.pi / n), 2 * math.pi / n
    low, high = (math.sqrt(3000 * seg / (turn + 0.033)), math.sqrt(3000 * seg / (turn - 0.033)))
    mid = plan.entry[10:50]
    assert np.all((mid >= low) & (mid <= high)), (low, high, mid[:3])


def test_classic_jerk_corner_speed():
    # 90 degree corner at 60 mm/s: the velocity jump is 60 sqrt 2; jerk 20 scales it to 20
    m = machine(junction_deviation=None, jerk=(20.0, 0.4, 5.0))
    plan = plan_moves(path([(0, 0), (50, 0), (50, 50)], 60.0), m)
    assert plan.entry[2] == pytest.approx(60 * 20 / (60 * math.sqrt(2)))
    assert plan.entry[1] == pytest.approx(10.0)  # the first block starts at the safe speed


def test_straight_line_split_into_pieces_takes_the_time_of_one_move():
    m = machine(junction_deviation=0.013)
    whole = move_times(path([(0, 0), (100, 0)], 50.0), m).sum()
    pieces = move_times(path([(x, 0) for x in np.linspace(0, 100, 101)], 50.0), m).sum()
    assert pieces == pytest.approx(whole, rel=1e-9)


def test_zero_length_rows_take_no_time_and_do_not_break_the_junction():
    m = machine()
    pts = [(0, 0), (50, 0), (50, 0), (100, 0)]
    t = move_times(path(pts, 50.0), m)
    assert t[2] == 0.0
    assert t.sum() == pytest.approx(100 / 50 + 50 / 3000)


def test_a_stop_makes_the_previous_move_halt():
    m = machine()
    arr = path([(0, 0), (50, 0), (100, 0)], 50.0)
    stops = np.array([False, False, True])
    t = plan_moves(arr, m, stops=stops).times.sum()
    assert t == pytest.approx(2 * (50 / 50 + 50 / 3000))


def test_start_position_gives_the_first_row_its_time():
    arr = path([(100, 0)], 50.0)
    t = move_times(arr, machine(), start=(0.0, 0.0, 0.0, 0.0))
    assert t[0] == pytest.approx(100 / 50 + 50 / 3000)


def _reference_plan(arr, m: MachineSpec, window: int | None = None) -> float:
    """A per-move Python planner (junction deviation): the classic iterative passes, or with a
    `window` of blocks, block by block as the firmware runs them (each block's exit settled
    when it starts, seeing only the buffered blocks, the last of which must stop)."""
    pos = np.array([arr[0][a] for a in "xyze"])
    blocks = []
    for row in arr[1:]:
        end = np.array([row[a] for a in "xyze"])
        d = end - pos
        pos = end
        L = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
        if L < 1e-9:
            continue
        v = row["f"]
        a = m.acceleration if d[3] != 0 else m.travel_acceleration
        for i in range(4):
            if d[i]:
                v = min(v, m.max_feedrate[i] * L / abs(d[i]))
                a = min(a, m.max_acceleration[i] * L / abs(d[i]))
        blocks.append((d / np.linalg.norm(d), L, v, a))
    max_entry = [0.0]
    for (u0, _, v0, _), (u1, L1, v1, a1) in zip(blocks, blocks[1:]):
        c = -float(u0 @ u1)
        if c > 0.999999:
            j = 0.0
        else:
            c = max(c, -0.999999)
            s = math.sqrt(0.5 * (1 - c))
            ju = (u1 - u0) / np.linalg.norm(u1 - u0)
            ja = a1
            for i in range(4):
                if ju[i]:
                    ja = min(ja, m.max_acceleration[i] / abs(ju[i]))
            j = ja * m.junction_deviation * s / (1 - s)
            if L1 < 1 and c < -0.7071067812:
                t = -c  # Marlin 2.1's acos(t) = pi/2 - asin(t), asin by a minimax polynomial
                asin = 0.032843707
                for k, coef in enumerate((-1.451838349, 29.66153956, -131.1123477, 262.8130562,
                                          -242.7199627, 84.31466202), start=1):
                    asin += coef * t ** k
                j = min(j, L1 * ja / (math.pi / 2 - asin))
        max_entry.append(min(j, v0 ** 2, v1 ** 2))
    n = len(blocks)
    reach = [2 * a * L for _, L, _, a in blocks]
    if window is None:
        v2 = max_entry + [0.0]
        for i in range(n - 1, -1, -1):
            v2[i] = min(v2[i], v2[i + 1] + reach[i])
        for i in range(1, n + 1):
            v2[i] = min(v2[i], v2[i - 1] + reach[i - 1])
    else:
        v2 = [0.0] * (n + 1)
        v2[0] = max_entry[0]
        for i in range(n):  # block i starts: buffer holds blocks i .. i+window-1
            last = min(i + window - 1, n - 1)
            u = 0.0
            for j in range(last, i, -1):
                u = min(max_entry[j], u + reach[j])
            v2[i + 1] = min(u, v2[i] + reach[i]) if i + 1 < n else 0.0
    total = 0.0
    for i, (_, L, v, a) in enumerate(blocks):
        u, w = math.sqrt(v2[i]), math.sqrt(v2[i + 1])
        da, dd = (v * v - u * u) / (2 * a), (v * v - w * w) / (2 * a)
        if da + dd <= L:
            total += (v - u) / a + (v - w) / a + (L - da - dd) / v
        else:
            p = math.sqrt((2 * a * L + u * u + w * w) / 2)
            total += (2 * p - u - w) / a
    return total


def _random_walk():
    rng = np.random.default_rng(7)
    n = 400
    steps = rng.normal(size=(n, 2)) * rng.choice([0.3, 2.0, 20.0], size=(n, 1))
    pts = np.cumsum(steps, axis=0) + 100
    z = np.repeat(np.arange(4) * 0.2, n // 4)
    arr = path(np.column_stack([pts, z]), 60.0, e_per_mm=0.033)
    arr["f"] = rng.choice([20.0, 60.0, 150.0], size=n)
    travel = rng.random(n) < 0.2
    arr["e"] = np.cumsum(np.where(travel, 0.0, np.r_[0, np.diff(arr["e"])]))
    m = machine(acceleration=1500.0, travel_acceleration=3000.0)
    return arr, m


def test_vectorised_passes_match_a_per_move_planner_with_unlimited_lookahead():
    arr, m = _random_walk()
    full = move_times(arr, m, lookahead=None).sum()
    assert full == pytest.approx(_reference_plan(arr, m), rel=1e-9)


@pytest.mark.parametrize("window", [2, 4, 16])
def test_sliding_window_lookahead_matches_a_block_by_block_planner(window):
    arr, m = _random_walk()
    t = move_times(arr, m, lookahead=window).sum()
    assert t == pytest.approx(_reference_plan(arr, m, window), rel=1e-9)
    # a shorter lookahead can only slow the job down
    assert t >= move_times(arr, m, lookahead=None).sum() - 1e-9


def test_lookahead_shorter_than_the_stopping_distance_slows_many_short_segments():
    m = machine(acceleration=200.0)
    line = path([(x, 0) for x in np.linspace(0, 100, 101)], 100.0, e_per_mm=0.03)  # 1 mm pieces
    # stopping from 100 mm/s at 200 mm/s^2 takes 25 mm; with 16 blocks of 1 mm buffered the
    # head may only go as fast as it can stop within the 15 blocks ahead: sqrt(2 a 15 d)
    assert move_times(line, m, lookahead=None).sum() == pytest.approx(100 / 100 + 100 / 200)
    capped = math.sqrt(2 * 200 * 15 * 1.0)
    assert move_times(line, m, lookahead=16).sum() > 100 / capped


def test_collinear_short_segments_are_held_to_marlins_arc_limit():
    # Marlin 2.1 treats a junction between segments under 1 mm as an arc even when straight,
    # its turn angle polynomial bottoming out at 0.033 rad: v^2 <= a * L / 0.0328
    m = machine(acceleration=500.0)
    line = path([(x, 0) for x in np.linspace(0, 50, 251)], 100.0, e_per_mm=0.03)  # 0.2 mm
    plan = plan_moves(line, m, lookahead=None)
    cap = math.sqrt(500 * 0.2 / 0.0328436)
    assert plan.entry[20:230] == pytest.approx(np.full(210, cap), rel=1e-3)


# --- the G-code reader -----------------------------------------------------------------------

from slicer.errors import SliceError  # noqa: E402
from slicer.gcode_reader import read_moves  # noqa: E402


def test_reader_absolute_and_relative_modes_and_g92():
    lines = """;TIME:321
G21
G90
M82
G92 E0
G1 X10 Y0 F6000 ; first move
;LAYER:0
;TYPE:WALL-OUTER
G1 X20 E1.5 F1800
G1 E0.5 F2100
G92 E0
G1 E1.0
M83
G1 X30 E0.25
G91
G1 X5 Y5
G90
G92 X0
G1 X10
""".splitlines()
    moves, meta = read_moves(lines)
    assert meta.header_time_s == 321.0
    assert list(moves["x"]) == [0, 10, 20, 20, 20, 30, 35, 45]
    assert list(moves["y"]) == [0, 0, 0, 0, 0, 0, 5, 5]
    # e stays continuous across the G92 E0 and the switch to relative extrusion
    assert moves["e"] == pytest.approx([0, 0, 1.5, 0.5, 1.5, 1.75, 1.75, 1.75])
    assert list(moves["kind"]) == [M.TRAVEL, M.TRAVEL, M.WALL_OUTER, M.RETRACT, M.UNRETRACT,
                                   M.WALL_OUTER, M.TRAVEL, M.TRAVEL]
    assert moves["f"][1] == pytest.approx(100.0) and moves["f"][2] == pytest.approx(30.0)
    assert list(moves["layer"][:2]) == [-1, -1] and moves["layer"][2] == 0
    assert meta.row_line[2] == 9  # "G1 X20 E1.5" is the file's 9th line


def test_reader_counts_dwells_heat_waits_and_marks_planner_stops():
    moves, meta = read_moves(["M109 S200", "G28", "G1 X10 F600", "G4 P500", "G4 S2",
                              "G1 X20", "M73 P50 R3"])
    assert meta.dwell_s == pytest.approx(2.5)
    assert meta.heat_waits == 1 and meta.homings == 1
    assert list(meta.stops) == [False, True, True]
    assert meta.m73 == [(3, 50.0, 3.0)]


def test_reader_reads_a_file_in_inches_and_numbered_lines(tmp_path):
    f = tmp_path / "part.gcode"
    f.write_text("G20\nN3 G1 X1 F60*33\n")
    moves, _ = read_moves(f)
    assert moves["x"][-1] == pytest.approx(25.4)
    assert moves["f"][-1] == pytest.approx(25.4)


def test_reader_bad_number_is_one_line_error_naming_the_line(tmp_path):
    f = tmp_path / "bad.gcode"
    f.write_text("G1 X1\nG1 Xabc\n")
    with pytest.raises(SliceError, match=r"bad.gcode: line 2"):
        read_moves(f)
    with pytest.raises(SliceError, match="no such G-code file"):
        read_moves(tmp_path / "missing.gcode")


def test_estimate_of_written_gcode_matches_the_move_array_it_came_from():
    arr, m = _random_walk()
    lines = ["G90", "M82"] + [f"G1 X{r['x']:.6f} Y{r['y']:.6f} Z{r['z']:.6f} E{r['e']:.6f} "
                              f"F{r['f'] * 60:.4f}" for r in arr]
    moves, _ = read_moves(lines)
    # the reader's first row is the origin; start the array's estimate there too
    direct = move_times(arr, m, start=(0.0, 0.0, 0.0, 0.0)).sum()
    assert move_times(moves, m).sum() == pytest.approx(direct, rel=1e-6)


# --- against the simulator's own planner (drivers.sim), on the shared models ------------------

from conftest import shared_model_params  # noqa: E402


def _simulator():
    for module in ("drivers.sim", "drivers.sim.offline"):
        try:
            return getattr(__import__(module, fromlist=["run_gcode"]), "run_gcode")
        except (ImportError, AttributeError):
            continue
    pytest.skip("the simulator's offline entry (drivers.sim run_gcode) is not there yet")


@pytest.mark.shared
@pytest.mark.parametrize("profile", ["generic_marlin", "ultimaker2plus"])
@pytest.mark.parametrize("model", shared_model_params())
def test_estimate_within_5_percent_of_the_simulated_print(model, profile):
    """The estimate of the written G-code against the simulator executing it with its own
    planner, less the heat-up waits and homing that the estimate does not model."""
    run_gcode = _simulator()
    from host.config import load_preset, load_printer
    from slicer.pipeline import slice_file

    machine = load_printer(profile).machine
    result = slice_file(model, load_preset("paper"), machine)
    lines = list(result.gcode_lines())
    moves, meta = read_moves(lines)
    estimate = plan_moves(moves, machine, stops=meta.stops).total + meta.dwell_s
    executed = run_gcode(lines, printer=profile)
    simulated = executed.total_time - executed.time_of("M109", "M190", "M116", "G28")
    assert not executed.halted
    assert estimate == pytest.approx(simulated, rel=0.05), \
        f"estimate {estimate:.1f} s, simulator {simulated:.1f} s"


def _firmware_loop(junction2, reach2, window, pinned):
    """Entry/exit speed^2 block by block as the firmware runs them: when block i starts, the
    buffer holds blocks i .. i+window-1 and the last must stop; Marlin 2 pins block i+1's entry
    to block i's exit then, Marlin 1.0 lets block i+1 re-plan its entry when it starts."""
    n = len(junction2)
    entry, exit_ = [0.0] * n, [0.0] * n
    fixed_next = None
    for i in range(n):
        last = min(i + window - 1, n - 1)
        u = 0.0  # entry of the block after the last buffered one: a stop
        ahead = []
        for j in range(last, i - 1, -1):
            u = min(junction2[j], u + reach2[j]) if j > i else u
            ahead.append(u)
            if j > i:
                continue
        # u is now the backward-limited entry of block i+1 (or 0 past the end)
        nxt = ahead[-2] if len(ahead) > 1 else 0.0
        own = min(junction2[i], nxt + reach2[i])
        if pinned and fixed_next is not None:
            own = fixed_next
        elif i > 0:
            own = min(own, entry[i - 1] + reach2[i - 1])
        if pinned and i == 0:
            own = min(own, junction2[0])
        entry[i] = own
        exit_[i] = min(nxt, own + reach2[i]) if i + 1 < n else 0.0
        fixed_next = exit_[i]
    return np.array(entry), np.array(exit_)


@pytest.mark.parametrize("pinned", [True, False])
@pytest.mark.parametrize("window", [2, 3, 15])
def test_planner_passes_match_the_firmware_loop(pinned, window):
    from slicer.estimate import _plan_speeds

    rng = np.random.default_rng(3)
    n = 300
    junction2 = rng.choice([0.0, 25.0, 400.0, 3600.0], size=n)
    junction2[0] = 0.0
    reach2 = rng.choice([1.0, 50.0, 600.0, 6000.0], size=n)
    entry, exit_ = _plan_speeds(junction2, reach2, 0.0, window, pinned=pinned)
    ref_entry, ref_exit = _firmware_loop(junction2, reach2, window, pinned)
    assert entry == pytest.approx(ref_entry, abs=1e-9)
    assert exit_ == pytest.approx(ref_exit, abs=1e-9)
    if pinned:
        assert np.array_equal(entry[1:], exit_[:-1])
    else:  # a re-planned entry is never below the exit the busy block settled for
        assert np.all(entry[1:] >= exit_[:-1] - 1e-9)
