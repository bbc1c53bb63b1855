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


def _reference_plan(arr, m: MachineSpec) -> float:
    """A per-move Python planner (junction deviation) with the classic iterative passes."""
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
                j = min(j, L1 * ja / math.acos(-c))
        max_entry.append(min(j, v0 ** 2, v1 ** 2))
    n = len(blocks)
    v2 = max_entry + [0.0]
    for i in range(n - 1, -1, -1):
        v2[i] = min(v2[i], v2[i + 1] + 2 * blocks[i][3] * blocks[i][1])
    for i in range(1, n + 1):
        v2[i] = min(v2[i], v2[i - 1] + 2 * blocks[i - 1][3] * blocks[i - 1][1])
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


def test_vectorised_passes_match_a_per_move_planner_on_a_random_walk():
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
    assert move_times(arr, m).sum() == pytest.approx(_reference_plan(arr, m), rel=1e-9)
