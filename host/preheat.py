"""Heat while slicing: the printer warms up during the seconds (on a Pi, minutes) slicing takes.

Before an STL is sliced for printing, the session is connected and told the preset's bed and
hotend targets (M140 then M104: neither waits, so the bed, the slower of the two, starts first);
the start G-code's own M190/M109 then find the heaters at or near their targets. Both commands go
as a small job of their own, so they are line-numbered, acknowledged and on the printer before
slicing starts. Should slicing fail or be interrupted, the heaters are switched off the same way
before the port closes: a printer is never left heating for a job that will not come.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")

# a job of two lines that has not ended in this long means the printer is not listening
_SMALL_JOB_S = 30.0


def heat_commands(hotend: float, bed: float) -> list[str]:
    """The non-waiting heater commands for the targets, bed first; none for a target of 0."""
    commands = [f"M140 S{bed:g}"] if bed > 0 else []
    return commands + ([f"M104 S{hotend:g}"] if hotend > 0 else [])


OFF_COMMANDS = ("M104 S0", "M140 S0")


def run_small_job(session, commands) -> bool:
    """Stream a few commands as a job and wait for their oks; True when all were confirmed."""
    if not commands:
        return True
    job = session.start_job(list(commands), total_lines=len(commands))
    outcome = job.wait(_SMALL_JOB_S)
    if outcome is None:
        job.cancel()
        return False
    return outcome.state == "done"


def heat_targets(settings) -> tuple[float, float]:
    """(hotend, bed) the start G-code waits for: the first layer's, where the preset has them."""
    hotend, bed = settings.first_layer_hotend_temp, settings.first_layer_bed_temp
    return (settings.hotend_temp if hotend is None else hotend,
            settings.bed_temp if bed is None else bed)


def preset_targets(preset: str, overrides=()) -> tuple[float, float]:
    """heat_targets of a preset with its key=value overrides; (0, 0), no preheating, when they
    do not load: the slicer will say why in its own words."""
    from host.config import apply_overrides, load_preset

    try:
        settings = apply_overrides(load_preset(preset), list(overrides))
    except Exception:
        return 0.0, 0.0
    return heat_targets(settings)


def heat_while(session, hotend: float, bed: float, work: Callable[[], T]) -> T:
    """Start heating, run `work` (the slicing), and switch the heaters off again if it fails or
    is interrupted (the exception is raised on). Without a session `work` just runs."""
    if session is None:
        return work()
    run_small_job(session, heat_commands(hotend, bed))
    try:
        return work()
    except BaseException:
        run_small_job(session, OFF_COMMANDS)
        raise
