"""A first-order heater: full power toward a hot equilibrium until the target, then held there.

dT/dt = (T_eq(P) - T) / tau with T_eq = ambient + P * rise. The controller heats at full power
(P = 1) until the target is reached and then holds it (the PID's steady state), so the time to
reach a temperature has a closed form and a wait (M109/M190) ends at an exact simulated time.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

AMBIENT = 22.0
PWM_MAX = 127  # Marlin reports soft PWM 0..127 as @: / B@:


@dataclass
class Heater:
    tau: float  # s
    rise: float  # K above ambient at full power
    ambient: float = AMBIENT
    temp: float = AMBIENT
    target: float = 0.0
    t: float = 0.0  # sim time of `temp`

    def set_target(self, target: float, now: float) -> None:
        self.update(now)
        self.target = max(0.0, target)

    def _power(self) -> float:
        if self.target <= self.ambient:
            return 0.0
        if self.temp < self.target - 1e-9:
            return 1.0
        return min(1.0, (self.target - self.ambient) / self.rise)  # holding

    def update(self, now: float) -> None:
        """Advance the heater to `now` (never backwards)."""
        dt = now - self.t
        if dt <= 0:
            return
        self.t = now
        target_hold = self.target > self.ambient
        if target_hold and abs(self.temp - self.target) < 1e-9:
            return
        eq = self.ambient + (self.rise if target_hold and self.temp < self.target else 0.0)
        new = eq + (self.temp - eq) * math.exp(-dt / self.tau)
        heating = target_hold and self.temp < self.target
        cooling_to_target = target_hold and self.temp > self.target
        if (heating and new >= self.target) or (cooling_to_target and new <= self.target):
            new = self.target
        self.temp = new

    def time_to_reach(self, level: float, now: float) -> float:
        """Sim time at which the temperature crosses `level` moving toward the target, or inf."""
        self.update(now)
        if self.target > self.ambient and self.temp < self.target:  # heating at full power
            if self.temp >= level:
                return now
            eq = self.ambient + self.rise
            if level > min(self.target, eq - 1e-9):
                return math.inf
            return now + self.tau * math.log((eq - self.temp) / (eq - level))
        floor = max(self.ambient, self.target if self.target > self.ambient else self.ambient)
        if self.temp <= level:
            return now
        if level < floor + 1e-9:
            return math.inf if level < floor else now
        return now + self.tau * math.log((self.temp - self.ambient) / (level - self.ambient))

    def power(self, now: float) -> int:
        self.update(now)
        return int(round(self._power() * PWM_MAX))

    def reading(self, now: float) -> float:
        self.update(now)
        return self.temp


def hotend() -> Heater:
    return Heater(tau=60.0, rise=380.0)  # 22 -> 200 C in ~38 s, like a 40 W cartridge


def bed() -> Heater:
    return Heater(tau=150.0, rise=110.0)  # 22 -> 60 C in ~63 s
