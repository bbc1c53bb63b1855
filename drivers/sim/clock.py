"""Sim time from real time: sim seconds = real seconds since start x speedup."""
from __future__ import annotations

import time


class SimClock:
    def __init__(self, speedup: float = 1.0, start: float = 0.0):
        if speedup <= 0:
            raise ValueError(f"speedup must be > 0, not {speedup}")
        self.speedup = speedup
        self.start = start
        self._t0 = time.monotonic()

    def now(self) -> float:
        return self.start + (time.monotonic() - self._t0) * self.speedup

    def real_delay(self, sim_dt: float) -> float:
        """Real seconds until `sim_dt` sim seconds have passed."""
        return max(0.0, sim_dt / self.speedup)
