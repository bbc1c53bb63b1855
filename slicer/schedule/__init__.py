"""The layer schedule: where each layer lies and why (paper 4.4), apart from the stages that use it.

`build` is the entry point and the uniform schedule; `adaptive` the paper's area-deviation +
cusp-range method, `cusp` the slope strategy, `features` the heights a boundary must fall on,
`tolerance` per-region limits, `probe` the section areas and slopes the strategies ask for.
"""
from slicer.schedule.build import SchedulePlan, build_schedule, part_z_range, plan_schedule, uniform_schedule

__all__ = ["SchedulePlan", "build_schedule", "part_z_range", "plan_schedule", "uniform_schedule"]
