"""Material used and the paper's cost model (section "Cost impact", Eq. 4-6, Table 8).

    C_de = Ce / 5 (five-year depreciation), C_ma = Ce / 8 (maintenance), per year
    Cmh  = (C_de + C_ma) / T                    machine cost per hour, T working hours a year
    Cm   = Cmh x printing time                  machine cost of the part
    Cr   = filament kg x cost per kg            raw material cost
    Cp   = Cr + Cm                              printing cost (what the paper compares)
    Cl   = labour per hour x setup time         labour (pre-processing and machine set-up)
    Ct   = Cp + Cl                              total

The paper's own Table 8 does not follow its labour term: its Ct - Cp is 0.363 USD for A2, B1
and B2, one hour of labour, not the 14.52 min set-up it states (0.088 USD); and A1's Ct (9.593)
is B1's figure repeated (A1's Cp is 3.908). We compute Cl from the set-up time as the text says.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from slicer.settings import SliceSettings

DEPRECIATION_YEARS = 5.0
MAINTENANCE_FRACTION = 1.0 / 8.0


@dataclass(frozen=True)
class Filament:
    length_mm: float
    volume_cm3: float
    grams: float

    @property
    def length_m(self) -> float:
        return self.length_mm / 1000.0


@dataclass(frozen=True)
class Cost:
    """One part's costs in the currency of the preset (the paper's USD)."""

    print_hours: float
    filament_g: float
    machine_per_hour: float  # Cmh
    material: float  # Cr
    machine: float  # Cm
    labour: float  # Cl
    printing: float  # Cp = Cr + Cm
    total: float  # Ct = Cp + Cl

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def machine_cost_per_hour(equipment_cost: float, yearly_hours: float) -> float:
    """Eq. 5-6: (Ce/5 + Ce/8) / T."""
    yearly = equipment_cost / DEPRECIATION_YEARS + equipment_cost * MAINTENANCE_FRACTION
    return yearly / yearly_hours


def filament_from_length(length_mm: float, filament_diameter: float,
                         density_g_cm3: float) -> Filament:
    volume_cm3 = length_mm * math.pi * (filament_diameter / 2) ** 2 / 1000.0
    return Filament(length_mm, volume_cm3, volume_cm3 * density_g_cm3)


def filament_used(moves: np.ndarray, filament_diameter: float,
                  density_g_cm3: float) -> Filament:
    """Filament pushed through the nozzle by moves that also move the head.

    Retracts and the unretracts that undo them are E-only rows and cancel out, so they are
    left out; priming lines in the start sequence are real material and count.
    """
    if len(moves) < 2:
        return filament_from_length(0.0, filament_diameter, density_g_cm3)
    de = np.diff(moves["e"])
    moved = (np.diff(moves["x"]) != 0) | (np.diff(moves["y"]) != 0) | (np.diff(moves["z"]) != 0)
    length = float(de[(de > 0) & moved].sum())
    return filament_from_length(length, filament_diameter, density_g_cm3)


def part_cost(print_seconds: float, filament_g: float, settings: SliceSettings) -> Cost:
    """Eq. 4-6 for one part printed alone on the platform."""
    hours = print_seconds / 3600.0
    cmh = machine_cost_per_hour(settings.equipment_cost, settings.yearly_hours)
    material = filament_g / 1000.0 * settings.filament_cost_per_kg
    machine = cmh * hours
    labour = settings.labour_cost_per_hour * settings.setup_minutes / 60.0
    printing = material + machine
    return Cost(hours, filament_g, cmh, material, machine, labour, printing, printing + labour)
