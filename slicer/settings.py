"""What the slicer is told: the slicing preset and the machine it slices for.

Plain validated data, no behaviour. Every model forbids unknown keys so a typo in a preset or
an override (`--set infil_density=0.2`) is an error at start-up, not a silent default.
Defaults are the paper's (Table 4 and section 5: delta 4.5 %, 0.05-0.2 mm, nozzle 0.4,
10 % infill, 0/90 raster, 1 mm shell, 200/60 C, 60 mm/s).
"""
from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

Axis = Literal["x", "y", "z", "-x", "-y", "-z"]  # "-z": upside down
Strategy = Literal["uniform", "paper", "cusp", "combined", "optimal"]
SupportMode = Literal["off", "buildplate", "everywhere"]
Adhesion = Literal["skirt", "brim", "none"]
Seam = Literal["aligned", "rear", "nearest"]
# the thickest first layer a nozzle lays down and still presses onto the bed
FIRST_LAYER_MAX_NOZZLE_SHARE = 0.75
ADAPTIVE_FIRST_LAYER = 0.2  # mm, the adaptive schedules' first layer unless one is set
# fractions (0..1) that may also be written as a percentage ("20%")
FRACTION_KEYS = ("infill_density", "infill_overlap", "delta", "support_density",
                 "support_interface_density")
# percentages (0..100) that may carry a "%" sign ("50%")
PERCENT_KEYS = ("fan_percent", "bridge_fan_percent")


def _percent_text(value, scale: float):
    """'20%' -> 20 * scale; anything else unchanged (pydantic then checks it)."""
    if isinstance(value, str) and value.strip().endswith("%"):
        try:
            return float(value.strip()[:-1]) * scale
        except ValueError:
            return value
    return value


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


class ToleranceRegion(_Strict):
    """A Z range (optionally an XY box) with its own adaptive limits; None keeps the global value."""

    z_min: float
    z_max: float
    xy_box: tuple[float, float, float, float] | None = None  # x0, y0, x1, y1 (bed coordinates)
    delta: float | None = Field(None, gt=0, le=1)
    max_cusp: float | None = Field(None, gt=0)
    th_min: float | None = Field(None, gt=0)
    th_max: float | None = Field(None, gt=0)

    @model_validator(mode="after")
    def _ordered(self) -> "ToleranceRegion":
        if self.z_max <= self.z_min:
            raise ValueError(f"region z range {self.z_min}:{self.z_max} is empty")
        return self


class SliceSettings(_Strict):
    """The slicing preset. Thicknesses and lengths in mm, speeds in mm/s, temperatures in C."""

    # orientation (paper 4.1: build axis among the part's axes and a rotation about it)
    axis: Axis = "z"
    rotate_deg: float = 0.0

    # layer schedule
    adaptive: bool = True
    strategy: Strategy = "paper"
    layer_height: float = Field(0.2, gt=0, le=1.0)  # uniform schedule thickness
    # the first layer, fixed for adaptive schedules too (up to 75 % of the nozzle);
    # None: 0.2 mm adaptive, layer_height uniform
    first_layer_height: float | None = Field(None, gt=0, le=1.0)
    th_min: float = Field(0.05, gt=0)
    th_max: float = Field(0.2, gt=0)
    delta: float = Field(0.045, gt=0, le=1)  # max relative area deviation |S_i-S_i+1|/S_i+1
    cusp_min: float | None = None  # paper's cusp range; None means [th_min, th_max]
    cusp_max: float | None = None
    max_cusp: float = Field(0.05, gt=0)  # the cusp strategy's allowed cusp height
    regions: tuple[ToleranceRegion, ...] = ()
    # the optimal strategy's budget (slicer.schedule.optimal); none set: the paper's layer count.
    # target_cusp also limits every layer when another budget is set
    target_layers: int | None = Field(None, ge=1)  # at most this many layers
    target_time_s: float | None = Field(None, gt=0)  # estimated print time, seconds
    target_cusp: float | None = Field(None, gt=0)  # mm: fewest layers with every cusp under it
    target_error_pct: float | None = Field(None, gt=0)  # fewest layers with staircase error
    # under this % of the part's volume

    # extrusion widths and shells
    nozzle_diameter: float = Field(0.4, gt=0)
    line_width: float | None = Field(None, gt=0)  # None: the nozzle diameter
    wall_thickness: float = Field(1.0, ge=0)  # the paper's 1 mm shell
    top_thickness: float = Field(1.0, ge=0)  # solid skin, mm (stays right with mixed layers)
    bottom_thickness: float = Field(1.0, ge=0)
    infill_density: float = Field(0.10, ge=0, le=1)
    infill_angles: tuple[float, ...] = (0.0, 90.0)  # raster angle alternates layer by layer
    infill_overlap: float = Field(0.15, ge=0, le=1)  # fraction of line width into the walls
    extrusion_multiplier: float = Field(1.0, gt=0, le=2)

    # support (slicer/supports.py) and the part's own overhangs and bridges
    support: SupportMode = "off"  # buildplate: only columns standing on the bed (and in holes)
    support_angle: float = Field(55.0, gt=0, lt=90)  # degrees from vertical needing support
    support_z_gap_layers: int = Field(1, ge=0, le=5)  # empty layers above and below support
    support_xy_distance: float = Field(0.3, ge=0, le=5)  # mm of air beside the part
    support_interface_thickness: float = Field(0.6, ge=0)  # mm of dense lines under the part
    support_interface_density: float = Field(0.8, gt=0, le=1)
    support_density: float = Field(0.15, gt=0, le=1)  # the sparse body
    support_pattern: Literal["lines", "grid"] = "lines"
    support_line_angle: float = 0.0  # degrees; the interface crosses it
    support_in_holes: bool = True  # buildplate support also stands in the part's holes
    bridges: bool = True  # skin over air anchored on two sides: lines across the span
    bridge_speed: float = Field(25.0, gt=0)
    bridge_flow: float = Field(1.0, gt=0, le=2)  # times the normal extrusion
    bridge_fan_percent: float = Field(100.0, ge=0, le=100)
    overhang_speed: float = Field(30.0, gt=0)  # outer walls hanging past the wall below

    # temperatures
    # temperatures and cooling
    hotend_temp: float = Field(200.0, ge=0)
    bed_temp: float = Field(60.0, ge=0)
    first_layer_hotend_temp: float | None = Field(None, ge=0)  # None: hotend_temp
    first_layer_bed_temp: float | None = Field(None, ge=0)  # None: bed_temp
    fan_percent: float = Field(100.0, ge=0, le=100)
    fan_off_layers: int = Field(1, ge=0)  # the fan stays off for these first layers
    min_layer_time: float = Field(5.0, ge=0)  # s; quicker layers are slowed down
    min_print_speed: float = Field(10.0, gt=0)  # mm/s; the slow-down never goes below it
    # mm; a layer still short at min_print_speed lifts the head this far and waits (0: off)
    min_layer_time_lift: float = Field(0.0, ge=0, le=50)

    # speeds
    print_speed: float = Field(60.0, gt=0)
    first_layer_speed: float = Field(20.0, gt=0)
    travel_speed: float = Field(120.0, gt=0)
    skirt_loops: int = Field(1, ge=0)

    # first layer adhesion, seam, thin walls
    adhesion: Adhesion = "skirt"
    skirt_distance: float = Field(3.0, ge=0)  # mm from the part to the innermost skirt loop
    brim_width: float = Field(5.0, ge=0)  # mm of brim around the first layer's outline
    seam: Seam = "aligned"
    min_wall_width: float | None = Field(None, gt=0)  # narrowest printed wall; None: nozzle

    # material and the paper's cost model (Eq. 4-6, Table 8)
    material_density: float = Field(1.24, gt=0)  # g/cm^3, PLA
    filament_cost_per_kg: float = Field(78.08, ge=0)
    equipment_cost: float = Field(6795.0, ge=0)
    yearly_hours: float = Field(2400.0, gt=0)
    labour_cost_per_hour: float = Field(0.363, ge=0)
    setup_minutes: float = Field(14.52, ge=0)

    @field_validator(*FRACTION_KEYS, mode="before")
    @classmethod
    def _fraction_percent(cls, value):
        return _percent_text(value, 0.01)

    @field_validator(*PERCENT_KEYS, mode="before")
    @classmethod
    def _percent(cls, value):
        return _percent_text(value, 1.0)

    @model_validator(mode="after")
    def _consistent(self) -> "SliceSettings":
        if self.th_min > self.th_max:
            raise ValueError(f"th_min {self.th_min} is above th_max {self.th_max}")
        if not self.infill_angles:
            raise ValueError("infill_angles needs at least one angle")
        first_max = FIRST_LAYER_MAX_NOZZLE_SHARE * self.nozzle_diameter
        if self.first_layer_height is not None and self.first_layer_height > first_max + 1e-9:
            raise ValueError(f"first_layer_height {self.first_layer_height:g} mm is above "
                             f"{FIRST_LAYER_MAX_NOZZLE_SHARE:.0%} of the "
                             f"{self.nozzle_diameter:g} mm nozzle ({first_max:g} mm)")
        return self

    @property
    def extrusion_width(self) -> float:
        return self.line_width if self.line_width is not None else self.nozzle_diameter

    @property
    def first_layer(self) -> float | None:
        """The first layer's thickness: as set, else 0.2 mm for adaptive schedules; None for a
        uniform one (its first layer is one of its layers)."""
        if self.first_layer_height is not None:
            return self.first_layer_height
        uniform = not self.adaptive or self.strategy == "uniform"
        return None if uniform else ADAPTIVE_FIRST_LAYER

    @property
    def narrowest_wall(self) -> float:
        return self.min_wall_width if self.min_wall_width is not None else self.nozzle_diameter

    @property
    def cusp_range(self) -> tuple[float, float]:
        lo = self.cusp_min if self.cusp_min is not None else self.th_min
        hi = self.cusp_max if self.cusp_max is not None else self.th_max
        return lo, hi


class MachineSpec(_Strict):
    """What the slicer and the estimator need to know of a printer (from its profile)."""

    bed_x: float = Field(gt=0)
    bed_y: float = Field(gt=0)
    max_z: float = Field(gt=0)
    origin_at_center: bool = False
    filament_diameter: float = Field(gt=0)
    nozzle_diameter: float = Field(0.4, gt=0)
    hotend_max_temp: float = Field(gt=0)
    bed_max_temp: float = Field(gt=0)
    # motion limits, as the firmware's planner uses them
    max_feedrate: tuple[float, float, float, float] = (300.0, 300.0, 5.0, 25.0)  # X Y Z E mm/s
    max_acceleration: tuple[float, float, float, float] = (3000.0, 3000.0, 100.0, 10000.0)
    acceleration: float = Field(3000.0, gt=0)  # print moves, mm/s^2 (M204 P)
    travel_acceleration: float = Field(3000.0, gt=0)  # M204 T
    retract_acceleration: float = Field(3000.0, gt=0)  # M204 R
    junction_deviation: float | None = Field(0.013, ge=0)  # Marlin 2 default; 0/None: classic jerk
    jerk: tuple[float, float, float] = (10.0, 0.3, 5.0)  # XY Z E mm/s, classic jerk firmware
    minimum_planner_speed: float = Field(0.05, ge=0)
    # retraction
    retract_length: float = Field(1.0, ge=0)
    retract_speed: float = Field(35.0, gt=0)
    retract_lift: float = Field(0.0, ge=0)
    # G-code templates: {hotend_temp} {bed_temp} {bed_x} {bed_y} {max_z} {filament_diameter}
    start_gcode: str = ""
    end_gcode: str = ""
