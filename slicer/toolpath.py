"""Toolpath: each layer's walls, skins and infill put in printing order as rows of the move array.

Per layer: a Z move to `layer.top`; on layer 0 the skirt or brim (slicer/adhesion.py); the walls island by island, nearest
island first, inner walls before the outer one (Cura's default), each loop starting where
`settings.seam` says (slicer/seam.py); the thin walls' centre lines at their own width; then the
skin, then the infill, as raster chains in boustrophedon order.
Extrusion per row is `width x layer.thickness x length / filament area x multiplier`, so a layer
of any thickness gets the right amount.

Retraction rule: a travel retracts (and lifts by `machine.retract_lift`) when it is longer than
RETRACT_MIN_TRAVEL and its straight line leaves the layer's section (crosses a hole or the
outside, where the nozzle would string); a travel that stays inside the section is left
unretracted, as Cura's combing does. Without sections every travel over RETRACT_MIN_TRAVEL
retracts.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import shapely

from slicer import moves as mv
from slicer.adhesion import adhesion_loops
from slicer.bridges import mark_hanging
from slicer.limits import bed_bounds  # noqa: F401  (re-exported for the toolpath's users)
from slicer.paths import LayerPaths, Loop
from slicer.raster_chains import Chains, raster_chains
from slicer.seam import SeamRule, job_anchor, seam_rule
from slicer.settings import MachineSpec, SliceSettings

RETRACT_MIN_TRAVEL = 2.0  # mm; shorter travels ooze too little to matter
SKIRT_GAP = SliceSettings.model_fields["skirt_distance"].default  # mm, the default skirt gap

# the rows one travel expands into, in this order (sort keys within a point)
_RETRACT, _LIFT, _MAIN, _LOWER, _UNRETRACT = range(5)


class Strokes(NamedTuple):
    """Layers' points in printing order (slicer.toolpath.layer_strokes), before the rows."""

    points: np.ndarray  # (N, 2)
    kinds: np.ndarray  # (N,) uint8: TRAVEL where a stroke begins, hanging walls marked
    widths: np.ndarray  # (N,) line width of each point's move, in line widths
    counts: np.ndarray  # (L,) points per layer


def plan_moves(layer_paths: Sequence[LayerPaths], settings: SliceSettings, machine: MachineSpec,
               sections: Sequence | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The move array of the whole job and where each layer starts in it.

    `sections` (a shapely geometry per layer, aligned with `layer_paths`) lets travels that stay
    inside the part skip retraction. Returns `(moves, layer_starts)`: `layer_starts` has one
    entry per layer plus a final `len(moves)`, so layer i is `moves[starts[i]:starts[i + 1]]`.
    """
    if sections is not None and len(sections) != len(layer_paths):
        raise ValueError(f"{len(sections)} sections for {len(layer_paths)} layers")
    seam = seam_rule(settings.seam, job_anchor([p.walls for p in layer_paths])
                     if settings.seam == "aligned" else None)
    strokes = layer_strokes(layer_paths, settings, machine, seam, bottom=True)
    return moves_of(strokes, [p.layer for p in layer_paths], [p.index for p in layer_paths],
                    sections, settings, machine)


def layer_strokes(layer_paths: Sequence[LayerPaths], settings: SliceSettings,
                  machine: MachineSpec, seam: SeamRule | None, bottom: bool,
                  start: np.ndarray | None = None) -> Strokes:
    """The points of a run of consecutive layers in printing order, each layer starting where
    the one before ended (the first at `start`); `bottom`: the run starts with the job's first
    layer (the skirt goes there)."""
    pos = start
    points, kinds, counts, widths = [], [], [], []
    chains = raster_chains([s for p in layer_paths for s in _raster_sets(p)])
    for n, paths in enumerate(layer_paths):
        pts, k, wf = _ordered_strokes(paths, settings, machine, pos, skirt=bottom and n == 0,
                                      seam=seam,
                                      chains=chains[n * _RASTER_SETS:(n + 1) * _RASTER_SETS])
        points.append(pts)
        kinds.append(k)
        widths.append(wf)
        counts.append(len(pts))
        if len(pts):
            pos = pts[-1]
    counts = np.array(counts, dtype=np.int64)
    if not counts.sum():
        return Strokes(np.zeros((0, 2)), np.zeros(0, np.uint8), np.zeros(0), counts)
    pts = np.concatenate(points)
    layer_of = np.repeat(np.arange(len(layer_paths)), counts)
    return Strokes(pts, mark_hanging(pts, np.concatenate(kinds), layer_of, layer_paths),
                   np.concatenate(widths), counts)


def stroke_rows(strokes: Strokes, layers: Sequence, indices: Sequence[int],
                sections: Sequence | None, settings: SliceSettings, machine: MachineSpec,
                cumulative: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The rows of `strokes` (see _rows) and each row's position in `layers`."""
    order = np.repeat(np.arange(len(layers)), strokes.counts)  # layer position of each point
    return _rows(strokes.points, strokes.kinds, order, layers, indices, sections, settings,
                 machine, strokes.widths, cumulative=cumulative)


def travel_rows(points: np.ndarray, kinds: np.ndarray, layers: Sequence, indices: Sequence[int],
                sections: Sequence | None, settings: SliceSettings,
                machine: MachineSpec) -> tuple[np.ndarray, np.ndarray]:
    """The rows of a few points, one per layer of `layers` (e: each row's own extrusion), and
    each row's position in `layers`: the travel between two runs of layers."""
    return _rows(points, kinds, np.arange(len(points)), layers, indices, sections, settings,
                 machine, cumulative=False)


def moves_of(strokes: Strokes, layers: Sequence, indices: Sequence[int],
             sections: Sequence | None, settings: SliceSettings,
             machine: MachineSpec) -> tuple[np.ndarray, np.ndarray]:
    """The move array and layer starts (see plan_moves) of the job's strokes; `layers` and
    their job `indices` are aligned with `strokes.counts`."""
    n_layers = len(layers)
    if not n_layers or not strokes.counts.sum():
        return mv.empty(), np.zeros(n_layers + 1, dtype=np.int64)
    moves, row_layer = stroke_rows(strokes, layers, indices, sections, settings, machine)
    starts = np.searchsorted(row_layer, np.arange(n_layers + 1))
    return moves, starts.astype(np.int64)


_RASTER_SETS = 5  # raster sets per layer, in `_raster_sets` order


def _raster_sets(paths: LayerPaths) -> tuple[np.ndarray, ...]:
    return paths.bridges, paths.skin, paths.infill, paths.support, paths.support_interface


def _ordered_strokes(paths: LayerPaths, settings: SliceSettings, machine: MachineSpec,
                     start: np.ndarray | None, skirt: bool, seam: SeamRule | None = None,
                     chains: Sequence[Chains | None] | None = None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All points of the layer in printing order; kinds[i] is TRAVEL where a stroke begins;
    the line width of each point's move in line widths (thin walls are not one wide).
    `chains`: the raster chains of the layer's `_raster_sets` when already found."""
    chains = list(chains) if chains is not None else raster_chains(_raster_sets(paths))
    pos = start
    parts: list[tuple[np.ndarray, np.ndarray]] = []
    if skirt:
        for loop in adhesion_loops(paths, settings, machine):
            pts = _closed_from(loop, _nearest(loop, pos))
            parts.append((pts, _stroke_kinds(len(pts), mv.SKIRT)))
            pos = pts[-1]
    walls = _wall_order(paths.walls, pos, seam)
    if walls:
        parts.append(_closed_loops(walls))
        pos = parts[-1][0][-1]
    thin_at = len(parts)
    thin_widths = []
    for pts, width in _thin_wall_order(paths.thin_walls, paths.thin_widths, pos):
        parts.append((pts, _stroke_kinds(len(pts), mv.WALL_OUTER)))
        thin_widths.append(np.full(len(pts), width / settings.extrusion_width))
        pos = pts[-1]
    for found, kind in zip(chains[:3], (mv.BRIDGE, mv.SKIN, mv.INFILL)):
        pts = order_raster(None, pos, found) if found is not None else ()
        if len(pts):
            parts.append((pts, np.tile(np.array([mv.TRAVEL, kind], np.uint8), len(pts) // 2)))
            pos = pts[-1]
    for loops, found, kind in (
            (paths.support_loops, chains[3], mv.SUPPORT),
            (paths.support_interface_loops, chains[4], mv.SUPPORT_INTERFACE)):
        for loop in loops:
            pts = _closed_from(loop, _nearest(loop, pos))
            parts.append((pts, _stroke_kinds(len(pts), kind)))
            pos = pts[-1]
        pts = order_raster(None, pos, found) if found is not None else ()
        if len(pts):
            parts.append((pts, np.tile(np.array([mv.TRAVEL, kind], np.uint8), len(pts) // 2)))
            pos = pts[-1]
    if not parts:
        return np.zeros((0, 2)), np.zeros(0, np.uint8), np.zeros(0)
    widths = [np.ones(len(p)) for p, _ in parts]
    widths[thin_at:thin_at + len(thin_widths)] = thin_widths
    return (np.concatenate([p for p, _ in parts]),
            np.concatenate([k for _, k in parts]), np.concatenate(widths))


def _thin_wall_order(lines: Sequence[np.ndarray], widths: np.ndarray,
                     pos: np.ndarray | None) -> list[tuple[np.ndarray, float]]:
    """Thin walls' centre lines nearest end first, each run from that end."""
    left = list(range(len(lines)))
    out = []
    while left:
        here = np.zeros(2) if pos is None else pos
        d = [min(np.hypot(*(lines[i][0] - here)), np.hypot(*(lines[i][-1] - here)))
             for i in left]
        i = left.pop(int(np.argmin(d)))
        line = np.asarray(lines[i], float)
        if np.hypot(*(line[-1] - here)) < np.hypot(*(line[0] - here)):
            line = line[::-1]
        out.append((line, float(widths[i])))
        pos = line[-1]
    return out


def _stroke_kinds(n: int, kind: int) -> np.ndarray:
    kinds = np.full(n, kind, np.uint8)
    kinds[0] = mv.TRAVEL
    return kinds


def _nearest(points: np.ndarray, pos: np.ndarray | None) -> int:
    return 0 if pos is None else int(np.argmin(((points - pos) ** 2).sum(axis=1)))


def _closed_from(points: np.ndarray, first: int) -> np.ndarray:
    """The loop starting at vertex `first` and closed (that vertex repeated at the end)."""
    points = np.asarray(points, dtype=float)
    return np.concatenate([points[first:], points[:first + 1]])


def _closed_loops(ordered: list[tuple[Loop, int]]) -> tuple[np.ndarray, np.ndarray]:
    """The points and kinds of loops printed one after another, each from its first vertex
    round to it again (`_closed_from` for all of them in one gather)."""
    points = np.concatenate([np.asarray(loop.points, float) for loop, _ in ordered])
    sizes = np.array([len(loop.points) for loop, _ in ordered])
    firsts = np.array([first for _, first in ordered])
    base = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    rows = sizes + 1
    row_start = np.concatenate([[0], np.cumsum(rows)[:-1]])
    which = np.repeat(np.arange(len(ordered)), rows)
    step = np.arange(int(rows.sum())) - row_start[which]
    pts = points[base[which] + (firsts[which] + step) % sizes[which]]
    kinds = np.repeat(np.array([loop.kind for loop, _ in ordered], np.uint8), rows)
    kinds[row_start] = mv.TRAVEL
    return pts, kinds


def _wall_order(walls: Sequence[Loop], start: np.ndarray | None,
                seam: SeamRule | None = None) -> list[tuple[Loop, int]]:
    """Islands nearest first; in each, deeper (inner) loops first, nearest first among equals.
    Each loop comes with the vertex to start it at: the one nearest the nozzle, or the one
    the `seam` rule (slicer/seam.py) picks."""
    loops = [w for w in walls if len(w.points) >= 2]
    if not loops:
        return []
    pts = np.concatenate([np.asarray(w.points, float) for w in loops])
    px, py = pts[:, 0].copy(), pts[:, 1].copy()
    sizes = np.array([len(w.points) for w in loops])
    offset = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    owner = np.repeat(np.arange(len(loops)), sizes)
    starts_at = offset.tolist()
    # the bookkeeping of a layer's ten or so loops in plain Python: numpy's per-call cost
    # was most of this function; numpy only measures distances
    island = [w.island for w in loops]
    depth = [w.depth for w in loops]
    alive = [True] * len(loops)
    alive_points = np.ones(len(loops), bool)
    pos = pts[0] if start is None else np.asarray(start, float)
    fixed = seam.starts(px, py, offset, owner).tolist() if hasattr(seam, "starts") else None
    order: list[tuple[Loop, int]] = []

    def nearest_of(candidates: np.ndarray) -> int:
        d2 = (px[candidates] - pos[0]) ** 2 + (py[candidates] - pos[1]) ** 2
        return int(candidates[int(np.argmin(d2))])

    left = len(loops)
    while left:
        islands_left = {island[i] for i in range(len(loops)) if alive[i]}
        if len(islands_left) == 1:
            here = islands_left.pop()  # one island left: no need to look for the nearest
        else:
            here = island[int(owner[nearest_of(np.flatnonzero(alive_points[owner]))])]
        members = [i for i in range(len(loops)) if alive[i] and island[i] == here]
        for level in sorted({depth[i] for i in members}, reverse=True):
            group = [i for i in members if depth[i] == level]
            while group:
                if len(group) == 1 and seam is not None:
                    chosen = group[0]  # the seam rule picks its start vertex anyway
                else:
                    at = nearest_of(np.concatenate([
                        np.arange(starts_at[g], starts_at[g] + len(loops[g].points))
                        for g in group]))
                    chosen = int(owner[at])
                group.remove(chosen)
                alive[chosen] = False
                alive_points[chosen] = False
                left -= 1
                if fixed is not None:
                    at = starts_at[chosen] + fixed[chosen]
                elif seam is not None:
                    at = starts_at[chosen] + seam(loops[chosen].points, pos)
                order.append((loops[chosen], at - starts_at[chosen]))
                pos = pts[at]  # the loop starts and ends here
    return order


def order_raster(segments: np.ndarray, start: np.ndarray | None,
                 chains: Chains | None = None) -> np.ndarray:
    """Raster segments (M, 2, 2) as 2M points in printing order: pairs (start, end).

    Segments are grouped into chains (slicer/raster_chains.py: the k-th segment of
    consecutive scan lines, overlapping along the line; `chains` when already found),
    printed back and forth; chains are visited nearest entry first.
    """
    if chains is None:
        chains = raster_chains([segments])[0]
        if chains is None:
            return np.zeros((0, 2))
    segs, seq, bounds = chains.segs, chains.seq, chains.bounds
    entries, exits = chains.entries, chains.exits
    m = len(segs)
    pos = segs[0, 0] if start is None else np.asarray(start, float)
    entry_x, entry_y = entries[..., 0], entries[..., 1]
    n_chains = len(bounds) - 1
    alive = np.ones(n_chains, bool)
    picked = np.empty(n_chains, np.int64)
    options = np.empty(n_chains, np.int64)
    for k in range(n_chains):
        d2 = (entry_x - pos[0]) ** 2 + (entry_y - pos[1]) ** 2
        d2[~alive] = np.inf
        c, option = divmod(int(np.argmin(d2)), 4)
        alive[c] = False
        picked[k], options[k] = c, option
        pos = exits[c, option]
    # each picked chain's segments in turn (reversed for options 2 and 3), every other one
    # printed from its end 1
    lo, hi = bounds[picked], bounds[picked + 1]
    sizes = hi - lo
    which = np.repeat(np.arange(n_chains), sizes)
    step = np.arange(m) - np.repeat(np.cumsum(sizes) - sizes, sizes)
    ids = seq[np.where(options[which] >= 2, hi[which] - 1 - step, lo[which] + step)]
    flip = (step + options[which]) % 2 == 1
    ordered = segs[ids]
    ordered[flip] = ordered[flip][:, ::-1]
    return ordered.reshape(-1, 2)


def extrusion_per_mm(settings: SliceSettings, machine: MachineSpec, thickness: float) -> float:
    """mm of filament per mm of path for a line of the layer's thickness."""
    filament_area = math.pi * machine.filament_diameter ** 2 / 4
    return (settings.extrusion_width * thickness / filament_area
            * settings.extrusion_multiplier)


def _rows(pts: np.ndarray, kinds: np.ndarray, layer_of: np.ndarray,
          layers: Sequence, indices: Sequence[int], sections: Sequence | None,
          settings: SliceSettings, machine: MachineSpec,
          line_widths: np.ndarray | None = None,
          cumulative: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The move rows of the whole job from its points in order, and each row's layer position.

    A row per point, travels expanded with the layer change's Z move and, where the rule says,
    retraction and lift; all layers at once. `cumulative=False`: the e column holds each
    row's own extrusion, not the running total (runs of layers joined later: slicer/chunks.py).
    """
    n = len(pts)
    tops = np.array([layer.top for layer in layers])
    per_mm = np.array([extrusion_per_mm(settings, machine, layer.thickness) for layer in layers])
    z = tops[layer_of]
    prev_xy = np.concatenate([pts[:1], pts[:-1]])
    prev_z = np.concatenate([z[:1], z[:-1]])
    new_layer = np.concatenate([[False], layer_of[1:] != layer_of[:-1]])
    length = np.hypot(*(pts - prev_xy).T)
    travel = kinds == mv.TRAVEL
    event = travel & (length > RETRACT_MIN_TRAVEL)
    if sections is not None and event.any():
        at = np.flatnonzero(event)
        geoms = np.asarray(list(sections) + [None], dtype=object)[:-1]
        shapely.prepare(geoms)
        lines = shapely.linestrings(np.stack([prev_xy[at], pts[at]], axis=1))
        event[at[shapely.covers(geoms[layer_of[at]], lines)]] = False
    lift, retract = machine.retract_lift, machine.retract_length
    lifted = event & (lift > 0)
    z_speed = min(settings.travel_speed, machine.max_feedrate[2])
    speed = np.where(np.asarray(indices)[layer_of] == 0, settings.first_layer_speed,
                     settings.print_speed)  # the job's first layer
    speed = np.where(kinds == mv.BRIDGE, settings.bridge_speed, speed)
    speed = np.where(kinds == mv.OVERHANG, np.minimum(speed, settings.overhang_speed), speed)
    flow = np.where(kinds == mv.BRIDGE, settings.bridge_flow, 1.0)
    if line_widths is not None:
        flow = flow * line_widths
    idx = np.arange(n)
    keys, cols = [], []

    def add(sub, where, xy, zz, de, f, kind):
        keys.append(idx[where] * 5 + sub)
        cols.append((xy[where], np.broadcast_to(zz, n)[where], np.broadcast_to(de, n)[where],
                     np.broadcast_to(f, n)[where], np.broadcast_to(kind, n)[where]))

    add(_MAIN, np.ones(n, bool), pts, np.where(lifted, z + lift, z),
        np.where(travel, 0.0, length * per_mm[layer_of] * flow),
        np.where(travel, settings.travel_speed, speed), kinds)
    if retract > 0:
        add(_RETRACT, event, prev_xy, prev_z, -retract, machine.retract_speed, mv.RETRACT)
        add(_UNRETRACT, event, pts, z, retract, machine.retract_speed, mv.UNRETRACT)
    if lift > 0:
        add(_LIFT, lifted, prev_xy, np.maximum(prev_z, z) + lift, 0.0, z_speed, mv.TRAVEL)
        add(_LOWER, lifted, pts, z, 0.0, z_speed, mv.TRAVEL)
    add(_LIFT, new_layer & ~lifted, prev_xy, z, 0.0, z_speed, mv.TRAVEL)  # the layer change

    key = np.concatenate(keys)
    order = np.argsort(key, kind="stable")
    rows = mv.empty(len(order))
    rows["x"] = np.concatenate([c[0][:, 0] for c in cols])[order]
    rows["y"] = np.concatenate([c[0][:, 1] for c in cols])[order]
    rows["z"] = np.concatenate([c[1] for c in cols])[order]
    de = np.concatenate([c[2] for c in cols])[order]
    rows["e"] = np.cumsum(de) if cumulative else de
    rows["f"] = np.concatenate([c[3] for c in cols])[order]
    rows["kind"] = np.concatenate([c[4] for c in cols])[order]
    row_layer = layer_of[key[order] // 5]
    rows["layer"] = np.asarray(indices)[row_layer]
    return rows, row_layer
