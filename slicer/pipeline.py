"""The one slicing orchestrator: STL to move array to G-code, each stage's value handed on.

load -> orient (build axis, rotation, placed on the bed) -> schedule [Layer] -> sections
[MultiPolygon] -> supports (overhangs, support areas and lines) -> regions [LayerPaths] ->
toolpath (move array) -> estimate (seconds per move) -> G-code text, generated lazily by `SliceResult.gcode_lines()` or written by `write_gcode`.
No stage reaches back; the CLI, the daemon and the benchmark all run this.
"""
from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from slicer import workers
from slicer.chunks import join_runs, plan_runs, too_thin_pairs
from slicer.contours import slice_sections
from slicer.cooling import lift_waits, slow_short_layers
from slicer.errors import SliceError
from slicer.estimate import FeedPlanner
from slicer.gcode import gcode_blocks, gcode_lines
from slicer.jobstats import JobStats, job_stats
from slicer.layers import Layer
from slicer.limits import check_inside_build_volume, check_temperatures
from slicer.mesh import Mesh, load_stl, orient, place_on_bed
from slicer.paths import LayerPaths
from slicer.regions import plan_regions
from slicer.schedule import build_schedule
from slicer.settings import MachineSpec, SliceSettings
from slicer.supports import SupportPlan, no_support, plan_overhangs_and_supports
from slicer.thinwalls import thin_wall_warnings
from slicer.toolpath import plan_moves

Progress = Callable[[str, float], None]
COOLING_PASSES = 3  # minimum layer time: slow, estimate again, at most this often

# rough share of the slicing time each stage takes (measured on the shared models with
# bench/bench_slice.py), so a progress bar moves evenly
STAGE_WEIGHTS = {"load": 0.10, "orient": 0.01, "schedule": 0.09, "sections": 0.15,
                 "supports": 0.05, "regions": 0.35, "toolpath": 0.15, "estimate": 0.10}


@dataclass
class SliceResult:
    mesh: Mesh  # as sliced: oriented and placed on the bed
    settings: SliceSettings
    machine: MachineSpec
    layers: list[Layer]
    sections: list  # a shapely MultiPolygon per layer
    layer_paths: Sequence[LayerPaths]  # read lazily (slicer/chunks.py)
    moves: np.ndarray  # slicer.moves.MOVE_DTYPE rows
    layer_starts: np.ndarray  # layer i is moves[layer_starts[i]:layer_starts[i + 1]]
    move_times: np.ndarray  # seconds per move (slicer.estimate)
    stats: JobStats
    timings: dict[str, float] = field(default_factory=dict)  # seconds per stage
    source: str | None = None  # the STL's file name
    time_fit: object = None
    supports: SupportPlan | None = None  # the support areas and lines (None: support off)  # optimal strategy with a time budget: slicer.time_budget.TimeFit
    warnings: list[str] = field(default_factory=list)  # one line each: what will not print
    layer_waits: np.ndarray | None = None  # s each layer waits with the head lifted (cooling)

    def _meta(self) -> dict:
        return {"move_times": self.move_times, "stats": self.stats, "source": self.source,
                "layer_waits": self.layer_waits}

    def gcode_lines(self) -> Iterator[str]:
        """The job's G-code, a line at a time (a generator: nothing is held in memory)."""
        return gcode_lines(self.moves, self.layer_starts, self.layers, self.settings,
                           self.machine, self._meta())

    def gcode_blocks(self) -> Iterator[str]:
        """The same text in newline-terminated blocks of a layer each (fast for files)."""
        return gcode_blocks(self.moves, self.layer_starts, self.layers, self.settings,
                            self.machine, self._meta())


class _Stages:
    """Times each stage and reports progress as the share of the work done before it."""

    def __init__(self, progress: Progress | None, timings: dict[str, float]) -> None:
        self.progress = progress
        self.timings = timings
        self.done = 0.0

    def run(self, name: str, fn, *args, **kwargs):
        if self.progress:
            self.progress(name, min(self.done, 1.0))
        t0 = time.perf_counter()
        value = fn(*args, **kwargs)
        self.timings[name] = self.timings.get(name, 0.0) + time.perf_counter() - t0
        self.done += STAGE_WEIGHTS.get(name, 0.0)
        return value


def slice_file(path: str | Path, settings: SliceSettings, machine: MachineSpec,
               progress: Progress | None = None, jobs: int | None = None) -> SliceResult:
    """Read an STL and slice it (MeshError naming the file when it is broken), with `jobs`
    worker threads (None: the cores; the G-code is the same for any count)."""
    timings: dict[str, float] = {}
    stages = _Stages(progress, timings)
    with workers.using(jobs):
        mesh = stages.run("load", _load, path)
        return _slice(mesh, settings, machine, stages, source=Path(path).name)


def _load(path: str | Path) -> Mesh:
    """The mesh a preload read on the other core while the command line was parsed
    (slicer/preload.py), else the file read here."""
    from slicer import preload

    mesh = preload.take(path)
    return mesh if mesh is not None else load_stl(path)


def slice_mesh(mesh: Mesh, settings: SliceSettings, machine: MachineSpec,
               progress: Progress | None = None, jobs: int | None = None,
               source: str | None = None) -> SliceResult:
    """Slice an already loaded mesh (in its own coordinates; it is oriented and placed here)."""
    stages = _Stages(progress, {})
    stages.done = STAGE_WEIGHTS["load"]
    with workers.using(jobs):
        return _slice(mesh, settings, machine, stages, source=source)


def _slice(mesh: Mesh, settings: SliceSettings, machine: MachineSpec, stages: _Stages,
           source: str | None) -> SliceResult:
    check_temperatures(settings, machine)
    placed = stages.run("orient", lambda: place_on_bed(
        orient(mesh, settings.axis, settings.rotate_deg), machine))
    time_fit = None
    if settings.adaptive and settings.strategy == "optimal" and settings.target_time_s:
        time_fit = stages.run("schedule", _fit_time, placed, settings, machine)
        layers = time_fit.layers
        sections, layer_paths, moves, starts, times, support = time_fit.estimated.run
    else:
        layers = stages.run("schedule", build_schedule, placed, settings)
        sections, layer_paths, moves, starts, times, support = _toolpaths(
            placed, layers, settings, machine, stages.run)
    times, waits = lift_waits(times, starts, settings, machine)
    stats = job_stats(moves, layers, settings, machine, times)
    too_thin = too_thin_pairs(layer_paths)
    warnings = thin_wall_warnings([g for g, _ in too_thin], [layer for _, layer in too_thin],
                                  settings.narrowest_wall)
    if stages.progress:
        stages.progress("sliced", 1.0)
    return SliceResult(mesh=placed, settings=settings, machine=machine, layers=list(layers),
                       sections=list(sections), layer_paths=layer_paths, moves=moves,
                       layer_starts=starts, move_times=times, stats=stats,
                       timings=stages.timings, source=source, time_fit=time_fit,
                       supports=support if settings.support != "off" else None,
                       warnings=warnings, layer_waits=waits)


def _toolpaths(placed: Mesh, layers: list[Layer], settings: SliceSettings,
               machine: MachineSpec, run):
    """sections, layer paths, moves, layer starts, move times and support plan of a
    schedule."""
    if not layers:
        raise SliceError(f"part {placed.name}: the schedule has no layers")
    sections = run("sections", slice_sections, placed,
                   np.array([layer.slice_z for layer in layers]))
    if settings.support == "off":
        # the region stages and the toolpath run by runs of layers on every core; each run
        # finds its own layers' overhangs (for the bridges) too, so the supports stage (kept
        # for the progress) has nothing to plan
        support = run("supports", no_support, len(layers))
        layer_paths, runs = run("regions", plan_runs, sections, layers, settings, machine,
                                None, support)
        moves, starts = run("toolpath", join_runs, runs, layers, sections, settings, machine)
    else:
        overhang, support = run("supports", plan_overhangs_and_supports, sections, layers,
                                settings)
        # the support plan is still being made on a thread of this process (slicer/supports.py)
        # and the region stages run beside it, until the bridges need it
        layer_paths = run("regions", plan_regions, sections, layers, settings,
                          overhang=overhang, supports=support)
        moves, starts = run("toolpath", plan_moves, layer_paths, settings, machine,
                            sections=sections)
    check_inside_build_volume(moves, machine, placed.name)
    planner, times = run("estimate", _planned, moves, machine)
    for _ in range(COOLING_PASSES if settings.min_layer_time > 0 else 0):
        slowed, factor = slow_short_layers(moves, starts, times, settings)
        if not (factor < 0.99).any():
            break
        # small layers slowed to cool; acceleration makes time not quite inverse to the feed
        # rate, so the estimate is redone and the layers still short are slowed again
        moves = slowed
        times = run("estimate", planner.times, moves["f"])
    return sections, layer_paths, moves, starts, times, support


def _planned(moves: np.ndarray, machine: MachineSpec) -> tuple[FeedPlanner, np.ndarray]:
    """The move times and the planner that re-times the same path for other feed rates
    (the minimum layer time changes nothing else)."""
    planner = FeedPlanner(moves, machine)
    return planner, planner.times(moves["f"])


def _fit_time(placed: Mesh, settings: SliceSettings, machine: MachineSpec):
    """The optimal schedule whose full estimate fits settings.target_time_s
    (slicer.time_budget), calibrated on the paper's schedule."""
    from slicer.time_budget import (Estimated, calibration_thicknesses, fit_time_budget,
                                    per_layer_seconds)

    def plain(_name, fn, *args, **kwargs):
        return fn(*args, **kwargs)

    def estimate(layers):
        run = _toolpaths(placed, layers, settings, machine, plain)
        seconds, overhead = per_layer_seconds(run[2], run[4], len(layers))
        return Estimated(seconds, overhead, float(run[4].sum()), run)

    def schedule(model_budget, model):
        return build_schedule(placed, settings.model_copy(
            update={"target_time_s": model_budget}), layer_time=model)

    def error(layers):
        return staircase_error(placed, layers).total

    from slicer.report.staircase import staircase_error

    paper = build_schedule(placed, settings.model_copy(update={"strategy": "paper"}))
    calibrations = [(t, build_schedule(placed, settings.model_copy(update={
        "adaptive": False, "layer_height": t, "first_layer_height": settings.first_layer})))
        for t in calibration_thicknesses(settings.th_min, settings.th_max)]
    return fit_time_budget(schedule, paper, estimate, error, settings.target_time_s,
                           calibrations)


def write_gcode(result: SliceResult, path: str | Path,
                progress: Callable[[float], None] | None = None) -> int:
    """Write the job's G-code to `path` and return its line count.

    The text goes to `<path>.tmp`, renamed over `path` only when complete, so a full disk or
    an interrupted run never leaves a half file that looks like a finished one. OSError
    propagates (after the partial file is removed).
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    t0 = time.perf_counter()
    lines = 0
    total = max(len(result.layers), 1)
    try:
        with open(tmp, "w", encoding="ascii", newline="\n") as fh:
            for n, block in enumerate(result.gcode_blocks()):
                fh.write(block)
                lines += block.count("\n")
                if progress:
                    progress(min(n / (total + 4), 1.0))
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    result.timings["gcode"] = time.perf_counter() - t0
    return lines
