"""What the firmware refuses to extrude: PREVENT_COLD_EXTRUSION and PREVENT_LENGTHY_EXTRUDE.

Marlin 2.1 planner.cpp `_populate_block()`: a segment with E while the hotend is below
EXTRUDE_MINTEMP (170 C, `thermalManager.tooColdToExtrude()`), or with more than
EXTRUDE_MAXLENGTH (200 mm) of E, loses its E part: the position moves on as if it had run,
and the firmware says `echo: cold extrusion prevented` / `echo: too long extrusion prevented`
(both for one segment that is both). M302 sets the limit or allows cold extrusion. Marlin
1.0 (the UM2's) has the same checks (PREVENT_DANGEROUS_EXTRUDE). Seen on the real firmware
(tests/test_real_marlin.py), answer for answer.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from drivers.sim.firmware import Firmware

EXTRUDE_MINTEMP = 170.0
EXTRUDE_MAXLENGTH = 200.0


def checked(f: "Firmware", delta: tuple) -> tuple:
    """The segment's (dx, dy, dz, de) as the planner takes it, saying what it dropped."""
    x, y, z, e = delta
    dropped = False
    if f.hotend.reading(f.now) < f.extrude_min_temp:
        f.emit("echo: cold extrusion prevented")
        dropped = True
    if abs(e) > EXTRUDE_MAXLENGTH:
        f.emit("echo: too long extrusion prevented")
        dropped = True
    return (x, y, z, 0.0) if dropped else delta


def m_cold_extrude(f: "Firmware", p: dict, entry):
    """M302 S<min temp>; P1 allows cold extrusion (as S0 does); alone it reports."""
    if p.get("S") is not None:
        f.extrude_min_temp = p["S"]
    if p.get("P") is not None:
        f.extrude_min_temp = -math.inf if p["P"] else EXTRUDE_MINTEMP
    if p.get("S") is None and p.get("P") is None:
        allowed = f.extrude_min_temp <= 0
        f.emit(f"echo:Cold extrudes are {'en' if allowed else 'dis'}abled (min temp "
               f"{max(f.extrude_min_temp, 0):.0f}C)")
    return True
    yield
