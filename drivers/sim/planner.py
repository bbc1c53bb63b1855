"""Marlin's motion planner as a timing model: a ring of blocks with lookahead, run by a stepper.

Per block, as Marlin's planner.cpp does: length, nominal speed capped by the axes' max feed
rates, acceleration by move kind capped per axis, a junction speed limit from junction deviation
(Marlin 2) or classic jerk (Marlin 1.x / the UM2 firmware), then the reverse and forward passes
over the queued blocks with the last block ending at MINIMUM_PLANNER_SPEED. A block's trapezoid
is fixed when the stepper starts it; the ring holds BLOCK_BUFFER_SIZE - 1 blocks.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from drivers.sim.profiles import FirmwareProfile, MachineFacts
from drivers.sim.record import Executed



def trapezoid_time(v0: float, v1: float, vn: float, accel: float, length: float) -> float:
    """Time to run `length` mm from v0 to v1, cruising at most at vn, at `accel` mm/s^2."""
    accel_d = (vn * vn - v0 * v0) / (2 * accel)
    decel_d = (vn * vn - v1 * v1) / (2 * accel)
    if accel_d + decel_d <= length:
        return (vn - v0) / accel + (vn - v1) / accel + (length - accel_d - decel_d) / vn
    peak = math.sqrt(max(0.0, (2 * accel * length + v0 * v0 + v1 * v1) / 2))
    return max(0.0, peak - v0) / accel + max(0.0, peak - v1) / accel


@dataclass
class Block:
    length: float
    nominal: float
    accel: float
    max_entry: float
    unit: tuple[float, float, float, float]
    axis_speed: tuple[float, float, float, float]
    entry: float = 0.0
    added: float = 0.0
    start: float | None = None  # set when the stepper takes it
    end: float = 0.0
    entry_fixed: bool = False
    executed: Executed | None = None


class Planner:
    def __init__(self, machine: MachineFacts, firmware: FirmwareProfile):
        self.m = machine
        self.fw = firmware
        self.capacity = firmware.block_buffer_size - 1
        self.blocks: deque[Block] = deque()
        self.stepper_free = 0.0  # when the last started block ends
        self.first_move_deadline: float | None = None
        self.prev: Block | None = None  # the last block added (for junctions)

    # -- the stepper ---------------------------------------------------------------------
    def _start(self, index: int, at: float) -> None:
        block = self.blocks[index]
        nxt = self.blocks[index + 1] if len(self.blocks) > index + 1 else None
        exit_speed = nxt.entry if nxt else self.fw.minimum_planner_speed
        exit_speed = min(exit_speed, block.nominal)
        block.start = at
        block.end = at + trapezoid_time(min(block.entry, block.nominal), exit_speed,
                                        block.nominal, block.accel, block.length)
        if nxt and self.fw.busy_pins_next_entry:
            nxt.entry = exit_speed
            nxt.entry_fixed = True
        self.stepper_free = block.end
        if block.executed is not None:
            block.executed.start, block.executed.end = block.start, block.end

    def advance(self, now: float) -> None:
        """Run the stepper up to `now`: retire finished blocks, start the next ones."""
        while self.blocks:
            head = self.blocks[0]
            if head.start is None:
                at = max(head.added, self.stepper_free)
                if self.first_move_deadline is not None:
                    at = max(at, self.first_move_deadline)
                if at > now:
                    return
                self.first_move_deadline = None
                self._start(0, at)
            if head.end > now:
                return
            self.blocks.popleft()

    def full(self) -> bool:
        return len(self.blocks) >= self.capacity

    def free_slots(self) -> int:
        return self.capacity - len(self.blocks)

    def next_change(self) -> float:
        """When the head block will end or start (the next time a slot may free)."""
        if not self.blocks:
            return math.inf
        head = self.blocks[0]
        if head.start is None:
            at = max(head.added, self.stepper_free)
            if self.first_move_deadline is not None:
                at = max(at, self.first_move_deadline)
            return at
        return head.end

    def drain_time(self, now: float) -> float:
        """When the last queued block ends, if nothing more is added (M400, G4, G28)."""
        self.advance(now)
        t = now
        for i in range(len(self.blocks)):
            block = self.blocks[i]
            if block.start is None:
                at = max(block.added, self.stepper_free)
                if i == 0 and self.first_move_deadline is not None:
                    at = max(at, self.first_move_deadline)
                self.first_move_deadline = None
                # fixing blocks ahead of time is sound: no block is added before they run
                self._start(i, at)
            t = max(t, block.end)
        return t

    def clear(self, now: float) -> None:
        """Quick stop (kill, reset): drop every block."""
        self.blocks.clear()
        self.stepper_free = now
        self.first_move_deadline = None
        self.prev = None

    # -- adding moves ----------------------------------------------------------------------
    def add_move(self, delta: tuple[float, float, float, float], feedrate: float, now: float,
                 executed: Executed | None = None) -> bool:
        """Queue a move of `delta` mm at `feedrate` mm/s; the caller waits while full()."""
        self.advance(now)
        dx, dy, dz, de = delta
        xyz = math.sqrt(dx * dx + dy * dy + dz * dz)
        length = xyz if xyz > 1e-6 else abs(de)
        if length < 1e-6:
            return False
        unit = (dx / length, dy / length, dz / length, de / length) if xyz > 1e-6 \
            else (0.0, 0.0, 0.0, math.copysign(1.0, de))
        speed = max(feedrate, 1e-3)
        for i, d in enumerate(delta):
            axis_v = abs(d) / length * speed
            if axis_v > self.m.max_feedrate[i]:
                speed *= self.m.max_feedrate[i] / axis_v
        if xyz <= 1e-6:
            accel = self.m.retract_acceleration
        elif abs(de) > 1e-9 or self.fw.classic_jerk:  # Marlin 1.x has no travel acceleration
            accel = self.m.acceleration
        else:
            accel = self.m.travel_acceleration
        for i, d in enumerate(delta):
            if abs(d) > 1e-9 and accel * abs(d) / length > self.m.max_acceleration[i]:
                accel = self.m.max_acceleration[i] * length / abs(d)
        axis_speed = tuple(d / length * speed for d in delta)
        prev = self.prev if self.blocks else None
        block = Block(length=length, nominal=speed, accel=accel, unit=unit,
                      axis_speed=axis_speed, max_entry=0.0, added=now, executed=executed)
        if self.fw.classic_jerk:
            block.max_entry = self._jerk_entry(block, prev)
        else:
            block.max_entry = self._junction_entry(block, prev)
        if not self.blocks and self.fw.first_move_delay > 0:
            self.first_move_deadline = now + self.fw.first_move_delay
        self.blocks.append(block)
        self.prev = block
        if (self.first_move_deadline is not None and len(self.blocks) >= 3
                and self.blocks[0].start is None):
            self.first_move_deadline = now
        self._recalculate()
        self.advance(now)
        return True

    def _junction_entry(self, block: Block, prev: Block | None) -> float:
        if prev is None or prev.nominal < 1e-4:
            return 0.0
        u, p = block.unit, prev.unit
        cos_theta = -sum(a * b for a, b in zip(u[:3], p[:3])) if (
            any(u[:3]) and any(p[:3])) else -sum(a * b for a, b in zip(u, p))
        vmin = self.fw.minimum_planner_speed
        if cos_theta > 0.999999:
            return vmin
        cos_theta = max(cos_theta, -0.999999)
        jv = [a - b for a, b in zip(u, p)]
        norm = math.sqrt(sum(c * c for c in jv)) or 1.0
        junction_accel = block.accel
        for i, c in enumerate(jv):
            if abs(c) > 1e-9:
                junction_accel = min(junction_accel, self.m.max_acceleration[i] * norm / abs(c))
        sin_d2 = math.sqrt(0.5 * (1.0 - cos_theta))
        vmax_sq = junction_accel * self.m.junction_deviation * sin_d2 / (1.0 - sin_d2)
        if block.length < 1.0:  # JD_HANDLE_SMALL_SEGMENTS: treat short segments as an arc
            theta = ((math.radians(-40) * cos_theta * cos_theta - math.radians(50)) * cos_theta
                     + math.radians(90) - 0.18)
            if theta > math.radians(135):
                # Marlin 2.0.x: limit_sqr = millimeters / (RADIANS(180) - junction_theta) * accel
                vmax_sq = min(vmax_sq, block.length * junction_accel / (math.pi - theta))
        return math.sqrt(min(vmax_sq, block.nominal ** 2, prev.nominal ** 2))

    def _jerk_entry(self, block: Block, prev: Block | None) -> float:
        xy_jerk, z_jerk, e_jerk = self.m.jerk
        v = block.axis_speed
        vmax = xy_jerk / 2
        if abs(v[2]) > z_jerk / 2:
            vmax = min(vmax, z_jerk / 2)
        if abs(v[3]) > e_jerk / 2:
            vmax = min(vmax, e_jerk / 2)
        vmax = min(vmax, block.nominal)
        if prev is not None and prev.nominal > 1e-4:
            pv = prev.axis_speed
            jerk = math.hypot(v[0] - pv[0], v[1] - pv[1])
            factor = 1.0
            if jerk > xy_jerk:
                factor = xy_jerk / jerk
            dz, de = abs(v[2] - pv[2]), abs(v[3] - pv[3])
            if dz > z_jerk:
                factor = min(factor, z_jerk / dz)
            if de > e_jerk:
                factor = min(factor, e_jerk / de)
            vmax = min(prev.nominal, block.nominal * factor)
        return vmax

    def _recalculate(self) -> None:
        """Marlin's reverse then forward pass over the blocks not yet fixed."""
        blocks = self.blocks
        n = len(blocks)
        first = 0
        while first < n and (blocks[first].start is not None or blocks[first].entry_fixed):
            first += 1
        # reverse pass: each block can at most decelerate into the next one's entry
        nxt_entry = self.fw.minimum_planner_speed
        for i in range(n - 1, first - 1, -1):
            b = blocks[i]
            b.entry = min(b.max_entry, math.sqrt(nxt_entry ** 2 + 2 * b.accel * b.length))
            nxt_entry = b.entry
        # forward pass: each block can at most accelerate from the previous one's entry
        start = max(first - 1, 0)
        for i in range(start, n - 1):
            cur, nxt = blocks[i], blocks[i + 1]
            if nxt.start is not None or nxt.entry_fixed:
                continue
            reach = math.sqrt(cur.entry ** 2 + 2 * cur.accel * cur.length)
            if nxt.entry > reach:
                nxt.entry = reach
