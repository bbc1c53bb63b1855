"""What every slice setting and printer key means: unit and one line each, for `adahost settings`.

The values and ranges come from the pydantic models themselves (slicer.settings), so the list
can never disagree with what `--set` accepts; only the unit and the meaning are written here. A
key missing from the table falls back to its Field description.
"""
from __future__ import annotations

import typing
from typing import Any

from pydantic import BaseModel

# key: (unit, meaning)
SLICE_KEYS: dict[str, tuple[str, str]] = {
    "axis": ("", "the part's axis that becomes the build axis"),
    "rotate_deg": ("deg", "rotation about the build axis, counter-clockwise from above"),
    "adaptive": ("", "adaptive layer thickness (the paper's method) or uniform layers"),
    "strategy": ("", "adaptive strategy: paper (area deviation), cusp, combined or optimal"),
    "layer_height": ("mm", "thickness of the uniform schedule's layers"),
    "first_layer_height": ("mm", "first layer thickness, up to 75 % of the nozzle (unset: "
                           "0.2 adaptive, layer_height uniform)"),
    "th_min": ("mm", "thinnest adaptive layer"),
    "th_max": ("mm", "thickest adaptive layer"),
    "delta": ("fraction", "allowed relative area change between a layer's bottom and top"),
    "cusp_min": ("mm", "lower end of the paper's cusp range (unset: th_min)"),
    "cusp_max": ("mm", "upper end of the paper's cusp range (unset: th_max)"),
    "max_cusp": ("mm", "cusp height the cusp strategy allows"),
    "regions": ("", "tolerance regions with tighter limits (--region)"),
    "target_layers": ("layers", "optimal strategy: at most this many layers"),
    "target_time_s": ("s", "optimal strategy: at most this estimated print time"),
    "target_cusp": ("mm", "optimal strategy: fewest layers with every cusp under this"),
    "target_error_pct": ("%", "optimal strategy: fewest layers with the staircase error under "
                         "this share of the volume"),
    "nozzle_diameter": ("mm", "nozzle bore"),
    "line_width": ("mm", "extrusion width (unset: the nozzle diameter)"),
    "wall_thickness": ("mm", "shell thickness; walls = about this over the line width"),
    "top_thickness": ("mm", "solid skin under every top surface"),
    "bottom_thickness": ("mm", "solid skin over every bottom surface"),
    "infill_density": ("fraction", "sparse infill density (20% or 0.2)"),
    "infill_angles": ("deg", "raster angles, one per layer in turn"),
    "infill_overlap": ("fraction", "of a line width the infill reaches into the last wall"),
    "extrusion_multiplier": ("", "scales every extrusion amount (flow)"),
    "support": ("", "off, buildplate (columns standing on the bed) or everywhere"),
    "support_angle": ("deg", "overhangs steeper than this from vertical get support"),
    "support_z_gap_layers": ("layers", "empty layers between support and the part"),
    "support_xy_distance": ("mm", "air beside the part, so support comes off"),
    "support_interface_thickness": ("mm", "dense lines right under the part"),
    "support_interface_density": ("fraction", "density of the interface lines"),
    "support_density": ("fraction", "density of the support body (15% or 0.15)"),
    "support_pattern": ("", "support body lines or grid"),
    "support_line_angle": ("deg", "direction of the support lines (the interface crosses it)"),
    "support_in_holes": ("", "buildplate support also stands in the part's holes"),
    "bridges": ("", "skin over air held on two sides is printed as bridge lines"),
    "bridge_speed": ("mm/s", "speed of bridge lines"),
    "bridge_flow": ("", "bridge extrusion, times the normal amount"),
    "overhang_speed": ("mm/s", "speed of outer walls hanging past the wall below"),
    "hotend_temp": ("C", "nozzle temperature after the first layer"),
    "bed_temp": ("C", "bed temperature after the first layer"),
    "first_layer_hotend_temp": ("C", "nozzle temperature of the first layer (unset: "
                                "hotend_temp)"),
    "first_layer_bed_temp": ("C", "bed temperature of the first layer (unset: bed_temp)"),
    "fan_percent": ("%", "part cooling fan speed once it is on"),
    "fan_off_layers": ("layers", "first layers printed with the fan off (bed adhesion)"),
    "bridge_fan_percent": ("%", "fan speed while printing ;TYPE:BRIDGE lines"),
    "min_layer_time": ("s", "quicker layers are slowed down so each can cool (0: off)"),
    "min_print_speed": ("mm/s", "the minimum layer time never slows a move below this"),
    "min_layer_time_lift": ("mm", "a layer still too quick at min_print_speed lifts the head "
                            "this far and waits out its minimum time, as Cura's lift head "
                            "(0: off)"),
    "print_speed": ("mm/s", "speed of walls, skin and infill"),
    "first_layer_speed": ("mm/s", "speed of every line of the first layer"),
    "travel_speed": ("mm/s", "speed of moves that do not extrude"),
    "skirt_loops": ("loops", "skirt loops around the first layer (adhesion = skirt)"),
    "adhesion": ("", "skirt, brim (lines around the first layer, touching it) or none"),
    "skirt_distance": ("mm", "gap between the part and the skirt"),
    "brim_width": ("mm", "width of the brim around the first layer's outline"),
    "seam": ("", "where loops start: aligned (one line up the part), rear, or nearest"),
    "min_wall_width": ("mm", "narrower walls are reported, not printed (unset: the nozzle)"),
    "material_density": ("g/cm3", "filament density, for the weight and the cost"),
    "filament_cost_per_kg": ("per kg", "filament price (the paper's cost model)"),
    "equipment_cost": ("", "printer price (the paper's machine cost per hour)"),
    "yearly_hours": ("h", "hours the printer runs a year (machine cost per hour)"),
    "labour_cost_per_hour": ("per h", "labour rate (the paper's Cl)"),
    "setup_minutes": ("min", "set-up time per job (the paper's Cl)"),
}

MACHINE_KEYS: dict[str, tuple[str, str]] = {
    "bed_x": ("mm", "build volume in X"),
    "bed_y": ("mm", "build volume in Y"),
    "max_z": ("mm", "build volume in Z"),
    "origin_at_center": ("", "the bed's origin is its centre (deltas)"),
    "filament_diameter": ("mm", "filament diameter"),
    "nozzle_diameter": ("mm", "nozzle bore"),
    "hotend_max_temp": ("C", "hottest nozzle temperature a job may ask for"),
    "bed_max_temp": ("C", "hottest bed temperature a job may ask for"),
    "max_feedrate": ("mm/s", "X Y Z E feed rate limits (firmware)"),
    "max_acceleration": ("mm/s2", "X Y Z E acceleration limits (firmware)"),
    "acceleration": ("mm/s2", "print move acceleration (M204 P)"),
    "travel_acceleration": ("mm/s2", "travel acceleration (M204 T)"),
    "retract_acceleration": ("mm/s2", "retraction acceleration (M204 R)"),
    "junction_deviation": ("mm", "Marlin 2 junction deviation (0: classic jerk)"),
    "jerk": ("mm/s", "XY Z E classic jerk"),
    "minimum_planner_speed": ("mm/s", "the planner's lowest junction speed"),
    "retract_length": ("mm", "filament pulled back on a retracting travel"),
    "retract_speed": ("mm/s", "retraction speed"),
    "retract_lift": ("mm", "Z hop on a retracting travel"),
    "start_gcode": ("", "G-code template before the first layer"),
    "end_gcode": ("", "G-code template after the last layer"),
}


def value_range(field) -> str:
    """The allowed values of a pydantic field as text: choices, or bounds like '> 0, <= 1'."""
    choices = _literal_choices(field.annotation)
    if field.annotation in (bool, bool | None):
        choices = ("true", "false")
    if choices:
        return " | ".join(str(c) for c in choices)
    bounds = []
    for meta in field.metadata:
        for attr, sign in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
            bound = getattr(meta, attr, None)
            if bound is not None:
                bounds.append(f"{sign} {bound:g}")
    return ", ".join(bounds)


def _literal_choices(annotation) -> tuple:
    if typing.get_origin(annotation) is typing.Literal:
        return typing.get_args(annotation)
    for arg in typing.get_args(annotation):  # Optional[Literal[...]]
        if typing.get_origin(arg) is typing.Literal:
            return typing.get_args(arg)
    return ()


def _shown(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_shown(v) for v in value]
    if isinstance(value, BaseModel):
        return value.model_dump()
    return value


def describe(model: BaseModel, table: dict[str, tuple[str, str]]) -> list[dict[str, Any]]:
    """One row per key of `model`: key, value, unit, range, meaning."""
    rows = []
    for key, field in type(model).model_fields.items():
        unit, meaning = table.get(key, ("", field.description or ""))
        rows.append({"key": key, "value": _shown(getattr(model, key)), "unit": unit,
                     "range": value_range(field), "meaning": meaning})
    return rows
