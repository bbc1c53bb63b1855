"""The figures of a sliced job: time, filament, bounds. Shared by the G-code header, the CLI
summary and the JSON output, so they always agree.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from slicer import moves as mv
from slicer.layers import Layer
from slicer.settings import MachineSpec, SliceSettings


@dataclass(frozen=True)
class JobStats:
    layer_count: int
    time_s: float
    filament_mm: float  # length of filament pushed through the nozzle (retractions cancel)
    filament_mm3: float
    filament_g: float
    thickness_min: float
    thickness_max: float
    bounds_min: tuple[float, float, float]  # of the extruding moves
    bounds_max: tuple[float, float, float]
    move_count: int

    def as_dict(self) -> dict:
        return asdict(self)


def extruded_lengths(moves: np.ndarray) -> np.ndarray:
    """mm of filament each row extrudes (0 for travels, negative for retractions)."""
    return np.diff(moves["e"], prepend=0.0)


def naive_move_times(moves: np.ndarray) -> np.ndarray:
    """Seconds per row at the commanded feed rate, no acceleration: a lower bound, used only
    where the motion estimate (slicer.estimate) is not given."""
    if len(moves) == 0:
        return np.zeros(0)
    xyz = np.stack([moves["x"], moves["y"], moves["z"]], axis=1)
    dist = np.linalg.norm(np.diff(xyz, axis=0, prepend=xyz[:1]), axis=1)
    dist = np.where(dist > 0, dist, np.abs(extruded_lengths(moves)))
    return dist / np.maximum(moves["f"], 1e-9)


def job_stats(moves: np.ndarray, layers: Sequence[Layer], settings: SliceSettings,
              machine: MachineSpec, move_times: np.ndarray | None = None) -> JobStats:
    times = naive_move_times(moves) if move_times is None else np.asarray(move_times)
    extruding = np.isin(moves["kind"], mv.EXTRUDING_KINDS)
    filament_mm = float(extruded_lengths(moves)[extruding].sum())
    mm3 = filament_mm * math.pi * machine.filament_diameter ** 2 / 4
    printed = moves[extruding]
    if len(printed):
        lo = tuple(float(printed[a].min()) for a in "xyz")
        hi = tuple(float(printed[a].max()) for a in "xyz")
    else:
        lo = hi = (0.0, 0.0, 0.0)
    thick = [layer.thickness for layer in layers] or [0.0]
    return JobStats(
        layer_count=len(layers), time_s=float(times.sum()), filament_mm=filament_mm,
        filament_mm3=mm3, filament_g=mm3 * settings.material_density / 1000.0,
        thickness_min=float(min(thick)), thickness_max=float(max(thick)),
        bounds_min=lo, bounds_max=hi, move_count=len(moves))
