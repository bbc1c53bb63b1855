"""A layer of the schedule: the seam between the schedule and everything after it.

Everything downstream takes thickness from the layer, never from a global setting.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Reason = Literal["uniform", "first", "area", "cusp", "feature", "region", "top", "min",
                 "optimal"]


@dataclass(frozen=True, slots=True)
class Layer:
    bottom: float  # mm, part coordinates (bed at 0)
    top: float  # mm; the nozzle height while printing the layer
    reason: Reason = "uniform"  # why the layer has this thickness

    @property
    def thickness(self) -> float:
        return self.top - self.bottom

    @property
    def slice_z(self) -> float:
        """Where the layer's section is cut: mid-layer, as CuraEngine does."""
        return 0.5 * (self.bottom + self.top)
