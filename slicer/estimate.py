"""Print time from the move array with the motion model of Marlin's planner.

Each row is a planner block: a trapezoid (accelerate, cruise, decelerate) whose nominal speed is
the commanded feed rate cut to the per-axis maximum feed rates, whose acceleration is the
print / travel / retract acceleration cut to the per-axis maxima, and whose entry speed is capped
by the junction with the previous block: junction deviation (Marlin 2, with its small-segment arc
limit) or, when the profile's junction_deviation is 0 (or None), classic jerk as Marlin 1.0 does
it (the Ultimaker 2 firmware): its jerk formula and its lookahead that still re-plans the entry
of the block after the one executing. The backward and
forward passes run in v^2 space as running minima (see `_plan_speeds`), so a million moves take
a handful of numpy calls and no Python loop per move. The lookahead is the firmware's: a block's
exit speed is settled when it starts to execute, knowing only the blocks in the planner's ring
(BLOCK_BUFFER_SIZE 16 in Marlin, one slot always free: 15 blocks with the executing one), the
last of which must be able to stop.

Not modelled, because nothing in the move array says when they happen: heating and other waits,
G4 dwells (the G-code reader counts those separately), the planner running dry when the host
cannot stream fast enough, and Marlin's minimum segment time slow-down (it only acts when the
block buffer is nearly empty).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slicer.moves import MOVE_DTYPE
from slicer.settings import MachineSpec

_AXES = ("x", "y", "z", "e")
_MIN_LENGTH = 1e-9  # mm; Marlin drops moves shorter than a step, these take no time
BLOCK_BUFFER_SIZE = 16  # Marlin's planner ring
LOOKAHEAD = BLOCK_BUFFER_SIZE - 1  # blocks the ring holds (head == tail means empty)


@dataclass(frozen=True)
class MotionPlan:
    """The planned speed profile of every block (rows of zero length get zeros)."""

    length: np.ndarray  # mm along the block (XYZ, or E for a retract-only move)
    nominal: np.ndarray  # mm/s, cruise speed after the per-axis feed rate limits
    accel: np.ndarray  # mm/s^2, after the per-axis acceleration limits
    entry: np.ndarray  # mm/s at the start of the block
    exit: np.ndarray  # mm/s at the end of the block
    times: np.ndarray  # s per row

    @property
    def total(self) -> float:
        return float(self.times.sum())


def move_times(moves: np.ndarray, machine: MachineSpec,
               start: tuple[float, float, float, float] | None = None,
               lookahead: int | None = LOOKAHEAD) -> np.ndarray:
    """Seconds each row of the move array takes on `machine`.

    `start` is the (x, y, z, e) position before the first row; None takes the first row as the
    starting position, so that row takes no time. `lookahead` is the planner buffer in blocks
    (None: unlimited, every junction at the speed the whole job allows).
    """
    return plan_moves(moves, machine, start, lookahead=lookahead).times


def total_time(moves: np.ndarray, machine: MachineSpec) -> float:
    return float(move_times(moves, machine).sum())


def plan_moves(moves: np.ndarray, machine: MachineSpec,
               start: tuple[float, float, float, float] | None = None,
               stops: np.ndarray | None = None,
               lookahead: int | None = LOOKAHEAD) -> MotionPlan:
    """The full speed profile of `moves` (see `move_times`).

    `stops` is an optional boolean per row: True where the planner runs empty before that row
    (a dwell, a heat-up wait, homing), so the previous move comes to a halt.
    """
    return FeedPlanner(moves, machine, start, stops, lookahead).plan(moves["f"])


class FeedPlanner:
    """The motion plan of one path for any feed rates.

    What depends only on the path (lengths, directions, accelerations, the per-axis feed rate
    caps, junction deviation's geometry) is worked out once; `plan(feed)` does the rest. The
    minimum layer time (slicer.cooling) changes nothing but feed rates between its passes, so
    each pass re-times the job at a fraction of a full estimate, with the same numbers.
    """

    def __init__(self, moves: np.ndarray, machine: MachineSpec,
                 start: tuple[float, float, float, float] | None = None,
                 stops: np.ndarray | None = None, lookahead: int | None = LOOKAHEAD) -> None:
        if lookahead is not None and lookahead < 2:
            raise ValueError(f"lookahead {lookahead}: the planner needs at least 2 blocks")
        if moves.dtype != MOVE_DTYPE:
            raise TypeError(f"expected the slicer.moves array, got dtype {moves.dtype}")
        n = self.rows = len(moves)
        if n == 0:
            self.idx = np.zeros(0, dtype=np.int64)
            self.length = np.zeros(0)
            return
        # axis-major (4, N): per-move sums over the axes are then whole-array operations
        end = np.stack([moves[a] for a in _AXES])
        first = end[:, :1] if start is None else np.asarray(start, dtype=float).reshape(4, 1)
        delta = np.diff(end, axis=1, prepend=first)
        xyz_len = np.sqrt(delta[0] ** 2 + delta[1] ** 2 + delta[2] ** 2)
        e_only = xyz_len < _MIN_LENGTH
        length = np.where(e_only, np.abs(delta[3]), xyz_len)
        real = length >= _MIN_LENGTH
        if stops is not None:
            # a stop before a dropped row still applies to the next real row
            carried = np.maximum.accumulate(np.where(stops, np.arange(n), -1))
            last_real = np.maximum.accumulate(np.where(real, np.arange(n), -1))
            stop_real = (carried > np.r_[-1, last_real[:-1]]) & real
        else:
            stop_real = np.zeros(n, dtype=bool)
        self.idx = np.flatnonzero(real)
        self.length = length * real
        if len(self.idx):
            self.blocks = _Blocks(delta[:, self.idx], length[self.idx], e_only[self.idx],
                                  stop_real[self.idx], machine, lookahead)

    def plan(self, feed: np.ndarray) -> MotionPlan:
        """The speed profile with `feed` (mm/s per row) as the commanded feed rates."""
        zeros = np.zeros(self.rows)
        out = [zeros.copy() for _ in range(5)]
        if len(self.idx):
            for arr, values in zip(out, self.blocks.plan(feed[self.idx])):
                arr[self.idx] = values
        nominal, accel, entry, exit_, times = out
        return MotionPlan(self.length, nominal, accel, entry, exit_, times)

    def times(self, feed: np.ndarray) -> np.ndarray:
        """Seconds per row with `feed` (the plan's other columns are not gathered)."""
        times = np.zeros(self.rows)
        if len(self.idx):
            times[self.idx] = self.blocks.plan(feed[self.idx])[4]
        return times


class _Blocks:
    """The real blocks (columns of `delta`, (4, N)): their feed-independent part, then
    nominal, accel, entry, exit and time for given feed rates."""

    def __init__(self, delta: np.ndarray, length: np.ndarray, e_only: np.ndarray,
                 stop: np.ndarray, m: MachineSpec, lookahead: int | None) -> None:
        absd = np.abs(delta)
        max_fr = np.asarray(m.max_feedrate, dtype=float)[:, None]
        max_acc = np.asarray(m.max_acceleration, dtype=float)[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            # an axis moving |d_i| of L mm runs at v |d_i| / L: cap v so every axis is within
            share = np.where(absd > 0, length / absd, np.inf)
        self.feed_cap = _min4(max_fr * share)
        extruding = absd[3] > 0
        base_accel = np.where(e_only, m.retract_acceleration,
                              np.where(extruding, m.acceleration, m.travel_acceleration))
        accel = np.minimum(base_accel, _min4(max_acc * share))
        self.unit = delta / np.sqrt(_sum4(delta * delta))  # XYZE, as Marlin 2 normalises
        self.junction_geometry = (_junction_deviation_geometry_sqr(
            self.unit, accel, length, m, max_acc) if m.junction_deviation else None)
        self.length, self.accel, self.stop, self.machine = length, accel, stop, m
        self.reach2 = 2.0 * accel * length
        self.lookahead = lookahead

    def plan(self, feed: np.ndarray):
        m = self.machine
        nominal = np.minimum(np.maximum(feed, 1e-3), self.feed_cap)
        if self.junction_geometry is not None:
            v2 = np.minimum(self.junction_geometry, np.minimum(nominal[1:], nominal[:-1]) ** 2)
            junction = np.concatenate([[0.0], v2])
        else:
            junction = _classic_jerk_sqr(self.unit, nominal, m)
        junction = np.where(self.stop, 0.0, junction)
        # the classic-jerk firmware here is Marlin 1.0's (UM2), which does not pin the next
        # entry
        entry2, exit2 = _plan_speeds(junction, self.reach2, m.minimum_planner_speed ** 2,
                                     self.lookahead, pinned=bool(m.junction_deviation))
        times = _trapezoid_times(self.length, nominal, self.accel, entry2, exit2)
        return nominal, self.accel, np.sqrt(entry2), np.sqrt(exit2), times


def _junction_deviation_geometry_sqr(unit, accel, length, m: MachineSpec, max_acc):
    """Max entry speed^2 of each block but the first from Marlin 2's junction deviation,
    before the cap by the two blocks' nominal speeds (`_Blocks.plan` applies it)."""
    prev, cur = unit[:, :-1], unit[:, 1:]
    cos_theta = -_sum4(prev * cur)  # Marlin's sign: 1 is a full reversal
    cos_theta = np.clip(cos_theta, -0.999999, 1.0)
    sin_half = np.sqrt(0.5 * (1.0 - cos_theta))
    ju = np.abs(cur - prev)
    ju_len = np.sqrt(_sum4(ju * ju))
    with np.errstate(divide="ignore", invalid="ignore"):
        # max_acc / |ju_i| with ju normalised = max_acc * |ju| / ju_i
        axis_cap = _min4(np.where(ju > 0, max_acc * ju_len / ju, np.inf))
    j_accel = np.minimum(accel[1:], axis_cap)
    with np.errstate(divide="ignore", invalid="ignore"):
        v2 = j_accel * m.junction_deviation * sin_half / (1.0 - sin_half)
        # short segments of a curve: the speed of the arc they approximate (JD_HANDLE_SMALL_SEGMENTS)
        arc = (length[1:] < 1.0) & (cos_theta < -0.7071067812)
        v2 = np.where(arc, np.minimum(v2, length[1:] * j_accel / _turn_angle(cos_theta)), v2)
    return np.where(cos_theta > 0.999999 - 1e-12, m.minimum_planner_speed ** 2, v2)


def _turn_angle(cos_theta: np.ndarray) -> np.ndarray:
    """acos(-cos_theta), the angle the path turns by, as Marlin 2.1 computes it: W. R.
    Franklin's minimax polynomial for asin (error up to 0.033 rad), which bottoms out at
    0.033 rad for a straight line, so the arc limit never divides by zero."""
    t = np.abs(cos_theta)
    asin = 0.032843707 + t * (-1.451838349 + t * (29.66153956 + t * (-131.1123477 + t * (
        262.8130562 + t * (-242.7199627 + t * 84.31466202)))))
    return np.pi / 2 + np.where(cos_theta < 0, -1.0, 1.0) * asin


def _classic_jerk_sqr(unit, nominal, m: MachineSpec):
    """Max entry speed^2 from classic jerk as Marlin 1.0 (Ultimaker2Marlin) computes it.

    The velocity jump is taken between the two blocks' nominal velocities; the first block
    starts at the "safe speed" (half the jerk of each moving axis).
    """
    xy_jerk, z_jerk, e_jerk = m.jerk
    vel = unit * nominal
    # only the first block starts at the safe speed
    safe = min(float(nominal[0]), xy_jerk / 2)
    if abs(vel[2, 0]) > z_jerk / 2:
        safe = min(safe, z_jerk / 2)
    if abs(vel[3, 0]) > e_jerk / 2:
        safe = min(safe, e_jerk / 2)
    jump = vel[:, 1:] - vel[:, :-1]
    xy = np.hypot(jump[0], jump[1])
    z_jump, e_jump = np.abs(jump[2]), np.abs(jump[3])
    with np.errstate(divide="ignore"):
        factor = np.minimum(np.where(xy > xy_jerk, xy_jerk / xy, 1.0),
                            np.where(z_jump > z_jerk, z_jerk / z_jump, 1.0))
        factor = np.minimum(np.minimum(factor, np.where(e_jump > e_jerk, e_jerk / e_jump, 1.0)),
                            1.0)
    v = np.minimum(nominal[:-1], nominal[1:] * factor)
    return np.concatenate([[safe], v]) ** 2


def _plan_speeds(junction2: np.ndarray, reach2: np.ndarray, final2: float,
                 lookahead: int | None, pinned: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Entry and exit speed^2 of every block.

    Backward pass: u[i] = min(J[i], u[i+1] + 2 a_i d_i). With P the prefix sums of 2 a d this
    unrolls to u[i] = min over k >= i of (J[k] + P[k]) - P[i], a reverse running minimum.
    With a buffer of W blocks, the speed at junction i is settled when block i-1 starts, seeing
    blocks i-1 .. i+W-2, the last of which must stop at its end (junction i+W-1): the minimum is
    over the sliding window k = i .. i+W-2 and the stop term P[i+W-1] + v_min^2.
    Forward pass: w[i] = min(u[i], w[i-1] + 2 a_{i-1} d_{i-1}) = min over k <= i of
    (u[k] - P[k]) + P[i], a running minimum. Together they give the planner's final profile.

    `pinned` False is Marlin 1.0 (the Ultimaker 2 firmware): the busy block's trapezoid is
    frozen but the next block's entry is not, so the planner may still raise it, seeing one block
    further, when that block starts; its exit stays what it was when it started.
    """
    limit = np.concatenate([junction2, [final2]])
    prefix = np.concatenate([[0.0], np.cumsum(reach2)])
    reach = limit + prefix
    at_previous_start = _backward(reach, prefix, final2, lookahead) - prefix
    if pinned:
        v2 = np.minimum.accumulate(at_previous_start - prefix) + prefix
        v2 = np.maximum(np.minimum(v2, at_previous_start), 0.0)
        return v2[:-1], v2[1:]
    wider = None if lookahead is None else lookahead + 1
    at_own_start = _backward(reach, prefix, final2, wider) - prefix
    entry = np.minimum.accumulate(at_own_start - prefix) + prefix
    entry = np.maximum(np.minimum(entry, at_own_start), 0.0)
    exit_ = np.minimum(at_previous_start[1:], entry[:-1] + reach2)
    return entry[:-1], np.maximum(exit_, 0.0)


def _backward(reach: np.ndarray, prefix: np.ndarray, final2: float,
              lookahead: int | None) -> np.ndarray:
    """min over the visible k of (J[k] + P[k]), with the stop of the last buffered block."""
    n = len(reach)
    if lookahead is None or lookahead - 1 >= n:
        return np.minimum.accumulate(reach[::-1])[::-1]
    width = lookahead - 1
    seen = _window_min(reach, width)
    stop = np.full(n, np.inf)
    stop[: n - width] = prefix[width:] + final2
    return np.minimum(seen, stop)


def _sum4(a: np.ndarray) -> np.ndarray:
    return a[0] + a[1] + a[2] + a[3]


def _min4(a: np.ndarray) -> np.ndarray:
    return np.minimum(np.minimum(a[0], a[1]), np.minimum(a[2], a[3]))


def _window_min(a: np.ndarray, width: int) -> np.ndarray:
    """min(a[i : i + width]) for every i (the window shrinks at the end), by doubling spans:
    O(N log width) whole-array minima instead of a width-long inner axis."""
    n = len(a)
    span, cur = 1, a.copy()
    spans = {1: cur}
    while span * 2 <= width:
        nxt = cur.copy()
        nxt[: n - span] = np.minimum(cur[: n - span], cur[span:])
        span *= 2
        cur = spans[span] = nxt
    out = cur.copy()
    rest = width - span
    if rest > 0:  # cover [i + rest, i + width) with the same span-long minimum, overlapping
        out[: n - rest] = np.minimum(cur[: n - rest], cur[rest:])
    return out


def _trapezoid_times(length, nominal, accel, entry2, exit2) -> np.ndarray:
    nominal2 = nominal ** 2
    entry2 = np.minimum(entry2, nominal2)
    exit2 = np.minimum(exit2, nominal2)
    accel_d = (nominal2 - entry2) / (2 * accel)
    decel_d = (nominal2 - exit2) / (2 * accel)
    cruise_d = length - accel_d - decel_d
    peak2 = np.where(cruise_d >= 0, nominal2,
                     np.clip(0.5 * (2 * accel * length + entry2 + exit2), np.maximum(entry2, exit2),
                             nominal2))
    peak = np.sqrt(peak2)
    ramps = (2 * peak - np.sqrt(entry2) - np.sqrt(exit2)) / accel
    cruise = np.maximum(cruise_d, 0.0) / nominal
    return ramps + cruise
