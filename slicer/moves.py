"""The move array: every motion of a job as one row, shared by the G-code writer, the time
estimator, the previews and the accuracy report.

Positions are absolute machine coordinates (mm) at the END of the move; `e` is the absolute
filament position (mm of filament, after retractions); `f` is the commanded feed rate (mm/s).
A row with only `e` changing is a retract or unretract. Layer -1 is the start/end sequence.
"""
from __future__ import annotations

import numpy as np

MOVE_DTYPE = np.dtype([
    ("x", "f8"), ("y", "f8"), ("z", "f8"), ("e", "f8"),
    ("f", "f8"),
    ("kind", "u1"),
    ("layer", "i4"),
])

# values of the `kind` field
TRAVEL, WALL_OUTER, WALL_INNER, INFILL, SKIN, SKIRT, RETRACT, UNRETRACT = range(8)
SUPPORT, SUPPORT_INTERFACE, BRIDGE, OVERHANG = range(8, 12)
KIND_NAMES = ("travel", "wall-outer", "wall-inner", "infill", "skin", "skirt", "retract",
              "unretract", "support", "support-interface", "bridge", "overhang")
EXTRUDING_KINDS = (WALL_OUTER, WALL_INNER, INFILL, SKIN, SKIRT, SUPPORT, SUPPORT_INTERFACE,
                   BRIDGE, OVERHANG)
SUPPORT_KINDS = (SUPPORT, SUPPORT_INTERFACE)


def empty(n: int = 0) -> np.ndarray:
    return np.zeros(n, dtype=MOVE_DTYPE)
