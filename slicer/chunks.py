"""The per-layer stages in runs of layers, each run on whichever core is free (slicer/forks.py).

A run of consecutive layers goes from its sections through the region stages (walls, skins,
infill, thin walls, bridges) to its points in printing order (slicer.toolpath.layer_strokes)
and their move rows; the estimate and the G-code text are then made for the whole job at once. The runs
are cut by the job alone (about equal section vertex counts, RUNS of them), never by the
worker count, so --jobs 1 and --jobs N print the same bytes.

What a run needs from outside itself:
- the skin bands reach `top_thickness` / `bottom_thickness` mm into the layers above and below,
  so a run's walls are also made for those neighbours (its reach) and dropped after the skins;
- without support a run finds its own layers' overhangs (each layer against the one below,
  so from one layer under the run: the same per-layer result as for the whole job); with
  support the overhangs and the plan are made for the whole job before (slicer/supports.py),
  and the reach goes down a few layers more, for the support
  under a bridge (the pipeline plans jobs with support in one process for now: their plan is
  made on a thread beside the region stages, which a fork would have to wait for);
- the aligned seam's anchor is the rear-left corner of the job's sections, half a line in
  (where the outer walls' corner lies), so every run aims at the same point;
- a run's first layer starts its ordering afresh (from its first wall), not from where the
  run below ended: the travel between them gets its rows (layer change, retraction) when the runs are joined.
Repeated layers (slicer/repeats.py) are found within a run and its reach.

The region stages' results come back pickled and are unpickled only if read
(`RunPaths`): the CLI needs only the thin-wall reports, which come back on their own.
"""
from __future__ import annotations

import pickle
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import shapely

from slicer import forks
from slicer.layers import Layer
from slicer.paths import LayerPaths
from slicer.regions import plan_regions, support_run
from slicer.seam import seam_rule
from slicer.settings import MachineSpec, SliceSettings
from slicer.skins import skin_bands
from slicer.supports import SupportPlan, plan_overhangs_and_supports
from slicer.toolpath import Strokes, layer_strokes, moves_of, stroke_rows, travel_rows

# Runs per job: enough that two or four cores finish together, few enough that the layers
# done twice for the skin bands (a few per cut) stay a small share.
RUNS = 4
MIN_RUN_LAYERS = 24  # fewer layers than this per run: fewer runs
AREA_WEIGHT = 0.7  # a run's work per mm2 of section over the line width, in outline vertices


class RunPaths(Sequence):
    """The job's LayerPaths, kept pickled per run until a layer is read."""

    def __init__(self, blobs: list[bytes], sizes: list[int],
                 too_thin: list[tuple[object, Layer]]) -> None:
        self._blobs = blobs
        self._starts = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        self._runs: list[list[LayerPaths] | None] = [None] * len(blobs)
        self.too_thin = too_thin  # (geometry, layer) of every layer with a too-thin wall

    def __len__(self) -> int:
        return int(self._starts[-1])

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(i)
        run = int(np.searchsorted(self._starts, i, side="right")) - 1
        if self._runs[run] is None:
            self._runs[run] = pickle.loads(self._blobs[run])
        return self._runs[run][i - self._starts[run]]


def too_thin_pairs(layer_paths: Sequence[LayerPaths]) -> list[tuple[object, Layer]]:
    """(geometry, layer) of the walls too thin to print, layer by layer."""
    if isinstance(layer_paths, RunPaths):
        return layer_paths.too_thin
    return [(p.too_thin, p.layer) for p in layer_paths if p.too_thin is not None]


def layer_runs(sections: Sequence, line_width: float = 0.4,
               count: int = RUNS) -> list[tuple[int, int]]:
    """Consecutive layer ranges [a, b) of about equal work: the outlines' vertices (walls,
    overlays) and the area over the line width (raster lines), weighted as they cost on
    3DBenchy (a least-squares fit over 16 runs of its layers)."""
    n = len(sections)
    count = max(1, min(count, n // MIN_RUN_LAYERS, forks.MAX_TASKS))
    geoms = np.empty(n, dtype=object)
    geoms[:] = list(sections)
    work = shapely.get_num_coordinates(geoms) + AREA_WEIGHT * shapely.area(geoms) / line_width
    weight = np.cumsum(work + 16.0)  # + a layer's fixed cost
    cuts = np.searchsorted(weight, weight[-1] * np.arange(1, count) / count) if n else []
    bounds = sorted({0, n, *(int(c) for c in cuts)})
    return list(zip(bounds[:-1], bounds[1:]))


def run_reach(runs: list[tuple[int, int]], layers: Sequence[Layer],
              settings: SliceSettings) -> list[tuple[int, int]]:
    """Per run, the layers its skins (and bridges over support) need: [lo, hi)."""
    n = len(layers)
    below_lo, above_hi, _ = skin_bands(layers, settings.bottom_thickness,
                                       settings.top_thickness)
    extra = 1 + (settings.support_z_gap_layers + 1 if settings.support != "off" else 0)
    return [(max(0, int(below_lo[a]) - extra), min(n, int(above_hi[b - 1]) + 2))
            for a, b in runs]


def seam_anchor(sections: Sequence, settings: SliceSettings) -> np.ndarray | None:
    """The rear-left corner of the job's outer walls, from the sections' bounds."""
    geoms = np.empty(len(sections), dtype=object)
    geoms[:] = list(sections)
    x0, _, _, y1 = shapely.total_bounds(geoms)
    if not np.isfinite(x0):
        return None
    half = 0.5 * settings.extrusion_width
    return np.array([x0 + half, y1 - half])


def plan_runs(sections: Sequence, layers: Sequence[Layer], settings: SliceSettings,
                    machine: MachineSpec, overhang: np.ndarray | None,
                    supports: SupportPlan) -> tuple[RunPaths, list]:
    """The job's LayerPaths and each run's move rows (for join_runs), on every core.
    `overhang` None (support off only): each run finds its own."""
    if overhang is None and settings.support != "off":
        raise ValueError("a job with support needs the overhangs its plan was made from")
    n = len(layers)
    if settings.support != "off":
        supports = support_run(supports, 0, n)  # the whole plan, made before any fork
    runs = layer_runs(sections, settings.extrusion_width)
    reach = run_reach(runs, layers, settings)
    seam = seam_rule(settings.seam, seam_anchor(sections, settings)
                     if settings.seam == "aligned" else None)

    def run(k: int):
        (a, b), (lo, hi) = runs[k], reach[k]
        over = overhang[lo:hi] if overhang is not None else run_overhangs(
            sections, layers, settings, lo, hi)
        paths = plan_regions(sections[lo:hi], layers[lo:hi], settings,
                             overhang=over, supports=support_run(supports, lo, hi),
                             keep=(a - lo, b - lo), first=lo)
        strokes = layer_strokes(paths, settings, machine, seam, bottom=a == 0)
        rows, row_layer = stroke_rows(strokes, layers[a:b], range(a, b), sections[a:b],
                                      settings, machine, cumulative=False)
        thin = [(p.too_thin, p.layer) for p in paths if p.too_thin is not None]
        return (pickle.dumps(paths, protocol=pickle.HIGHEST_PROTOCOL),
                _RunRows(rows, row_layer + a, _ends(strokes, a)), thin)

    done = forks.run_tasks(run, len(runs))
    paths = RunPaths([d[0] for d in done], [b - a for a, b in runs],
                     [pair for d in done for pair in d[2]])
    return paths, [d[1] for d in done]


def run_overhangs(sections: Sequence, layers: Sequence[Layer], settings: SliceSettings,
                  lo: int, hi: int) -> np.ndarray:
    """The overhangs of layers lo..hi-1, each against the layer below (from lo - 1); for a
    job without support (with support, plan_overhangs_and_supports would start its plan)."""
    start = max(lo - 1, 0)
    overhang, _ = plan_overhangs_and_supports(sections[start:hi], layers[start:hi], settings)
    return overhang[lo - start:]


class _RunRows(NamedTuple):
    rows: np.ndarray  # the run's move rows, e holding each row's own extrusion
    row_layer: np.ndarray  # the job's layer index of each row
    ends: tuple | None  # (first, last) point of the run: (xy, kind, layer); None: no points


def _ends(strokes: Strokes, a: int) -> tuple | None:
    if not len(strokes.points):
        return None
    layer_of = np.repeat(np.arange(len(strokes.counts)), strokes.counts)
    return ((strokes.points[0], strokes.kinds[0], a + int(layer_of[0])),
            (strokes.points[-1], strokes.kinds[-1], a + int(layer_of[-1])))


def join_runs(parts: list[_RunRows], layers: Sequence[Layer], sections: Sequence,
            settings: SliceSettings, machine: MachineSpec) -> tuple[np.ndarray, np.ndarray]:
    """The job's moves and layer starts from its runs' rows. A run's first point came from
    itself (one travel row); here it gets the rows the whole job would give it, the travel
    from where the run below ended (layer change, retraction where the rule says)."""
    pieces, owners, last = [], [], None
    for part in parts:
        if part.ends is None:
            continue
        rows, row_layer = part.rows, part.row_layer
        first = part.ends[0]
        if last is not None:
            pair = [last, first]
            two, pos = travel_rows(np.stack([p[0] for p in pair]),
                                   np.array([p[1] for p in pair], np.uint8),
                                   [layers[p[2]] for p in pair], [p[2] for p in pair],
                                   [sections[p[2]] for p in pair], settings, machine)
            travel = two[pos == 1]
            rows = np.concatenate([travel, rows[1:]])
            row_layer = np.concatenate([np.full(len(travel), first[2]), row_layer[1:]])
        pieces.append(rows)
        owners.append(row_layer)
        last = part.ends[1]
    if not pieces:
        return moves_of(Strokes(np.zeros((0, 2)), np.zeros(0, np.uint8), np.zeros(0),
                                np.zeros(len(layers), np.int64)), layers, range(len(layers)),
                        sections, settings, machine)
    moves = np.concatenate(pieces)
    moves["e"] = np.cumsum(moves["e"])
    starts = np.searchsorted(np.concatenate(owners), np.arange(len(layers) + 1))
    return moves, starts.astype(np.int64)
