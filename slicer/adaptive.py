"""The paper's adaptive schedule: area deviation + cusp range, refined by halving (section 4.4).

Within each portion between feature heights, layers start as thick as Th_max allows. A layer
[Z_k, Z_k+1] passes when

- (Eq. 2) its relative area deviation |S_i - S_i+1| / S_i+1 <= delta, where S_i is the section
  area just above its bottom (Z_k + 0.1 µm) and S_i+1 just below its top (Z_k+1 - 0.1 µm): the
  part as the layer contains it, never the ambiguous section exactly on a flat face. Where
  S_i+1 = 0 the deviation is 0 if S_i = 0 too, infinite otherwise (the part ends inside the
  layer); and
- its cusp height, thickness x max |n_z| of the non-flat facets it crosses, is at most C_max.
  The cusp range's lower end C_min cannot be reached by halving (a thinner layer has a smaller
  cusp), so a cusp below C_min is accepted: C_min is the floor under which cusps are not worth
  refining. With the paper's range [Th_min, Th_max] the cusp check never binds (cusp <= Th <=
  Th_max) and the area deviation drives the schedule; set cusp_max lower to make it bind.

A failing layer is halved (Eq. 3: Th = (Z_k+1 - Z_k) / 2^n) and both halves are evaluated again,
all layers of one halving level in a single vectorised section_areas call. A layer that fails
and cannot be halved without going under Th_min stays, with reason "min".

Halving lands exactly on Th_min only when thicknesses are whole multiples of it, so each portion
is tiled on a grid of Th_min units: blocks of M = floor(Th_max / Th_min) units, halved as
floor(m/2) + ceil(m/2) units (exact halves for the paper's 0.2 -> 0.1 -> 0.05). A portion's
length is rarely a whole number of units; the leftover (< Th_min) joins one block of the
portion, the one layer per portion whose thickness is set by the feature spacing (reason
"feature"). It goes on top; if it then fails where it cannot be halved, the portion is tiled
again with the leftover beside blocks that passed at Th_max, and the better tiling is kept.
Every layer stays within [Th_min, Th_max], to 1 µm (SLACK: STL coordinates are float32, so a
length that should be a whole number of units may miss it by a fraction of a µm).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slicer.layer_probe import Probes
from slicer.layers import Layer
from slicer.tolerance import Limits

AREA_EPS = 1e-4  # mm inside a layer where its bottom and top sections are taken
SLOPE_EPS = 1e-6  # mm: facets touching a layer's boundary only do not cross it
TOL = 1e-9  # relative slack in comparisons, so float noise never flips a verdict
# A part 52.8 mm tall in a float32 STL is 52.79999924 mm: lengths within SLACK of a whole number
# of Th_min units count as that number, so a layer may be up to 1 µm under Th_min.
SLACK = 1e-3 * 1e-3


@dataclass(frozen=True, slots=True)
class Portion:
    """A stretch of Z between two boundaries that must be on layer boundaries."""

    lo: float
    hi: float
    limits: Limits
    fixed: str | None = None  # "first": one layer, never split


def area_deviation(s_lo: np.ndarray, s_hi: np.ndarray) -> np.ndarray:
    """Eq. 2, |S_i - S_i+1| / S_i+1, guarded where S_i+1 is (numerically) zero."""
    s_lo, s_hi = np.asarray(s_lo, dtype=float), np.asarray(s_hi, dtype=float)
    tiny = 1e-12 * max(1.0, float(np.max(np.abs(np.r_[s_lo, s_hi, 0.0]))))
    dev = np.abs(s_lo - s_hi) / np.where(s_hi > tiny, s_hi, 1.0)
    return np.where(s_hi > tiny, dev, np.where(s_lo > tiny, np.inf, 0.0))


def layer_cusp(probe, bottom: np.ndarray, top: np.ndarray) -> np.ndarray:
    """Classic cusp height of each layer: thickness x the steepest |n_z| it crosses."""
    return (top - bottom) * probe.max_slope(bottom + SLOPE_EPS, top - SLOPE_EPS)


def _blocks(p: Portion, odd_at: int | None = None) -> list[tuple[float, float, int, str, bool]]:
    """The initial layers of a portion: (bottom, top, units, reason, holds the leftover).

    The block holding the leftover goes after `odd_at` full blocks (default: on top).
    """
    lim = p.limits
    length = p.hi - p.lo
    if p.fixed:
        return [(p.lo, p.hi, 1, p.fixed, False)]
    unit = lim.th_min
    m_full = int(np.floor(lim.th_max / unit + TOL))
    n_units = int(np.floor((length + SLACK) / unit + TOL))
    full_reason = "region" if lim.narrowed_max else "uniform"
    if m_full < 2 or n_units == 0:
        # no room to halve: equal layers as thick as th_max allows
        n = max(1, int(np.ceil(length / lim.th_max - TOL)))
        z = p.lo + length * np.arange(n + 1) / n
        reason = full_reason if abs(length / n - lim.th_max) < 1e-9 else "feature"
        return [(float(a), float(b), 1, reason, False) for a, b in zip(z[:-1], z[1:])]
    n_full, rest_units = divmod(n_units, m_full)
    leftover = length - n_units * unit  # in [-SLACK, unit - SLACK)
    if rest_units:
        odd = [(rest_units, leftover)]
    elif leftover > 1e-9:
        # a full block plus the leftover is thicker than th_max: that block starts halved
        n_full -= 1
        odd = [(m_full // 2, 0.0), (m_full - m_full // 2, leftover)]
    else:
        odd = []
    at = n_full if odd_at is None else min(odd_at, n_full)
    sizes = [(m_full, 0.0, full_reason)] * at + [(m, extra, "feature") for m, extra in odd] \
        + [(m_full, 0.0, full_reason)] * (n_full - at)
    out = []
    z = p.lo
    for m, extra, reason in sizes:
        out.append((z, z + (m * unit + extra), m, reason, extra != 0.0))
        z = out[-1][1]
    out[-1] = (out[-1][0], p.hi, *out[-1][2:])
    return out


def paper_layers(portions: list[Portion], probes: Probes) -> list[Layer]:
    """The paper's schedule over the given portions.

    Where a portion's leftover layer ends up failing (it cannot be halved), the portion is
    tiled again with the leftover moved next to blocks that passed at Th_max, and the better
    tiling kept (fewer failing layers, then fewer layers).
    """
    result = _refine(portions, probes, {})
    retry: dict[int, list[int]] = {}
    for i in result.odd_failing:
        passed = [k for k, ok in enumerate(result.coarse[i]) if ok]
        retry[i] = list(dict.fromkeys([0] + passed[:1] + passed[-1:]))
    for attempt in range(max((len(v) for v in retry.values()), default=0)):
        odd_at = {i: spots[attempt] for i, spots in retry.items() if attempt < len(spots)}
        other = _refine(portions, probes, odd_at, only=set(odd_at))
        for i in odd_at:
            if _score(other.layers[i], other.failing[i]) < _score(result.layers[i],
                                                                  result.failing[i]):
                result.layers[i], result.failing[i] = other.layers[i], other.failing[i]
    return [layer for i in range(len(portions)) for layer in result.layers[i]]


def _score(layers: list[Layer], failing: int) -> tuple[int, int]:
    return failing, len(layers)


@dataclass
class _Refined:
    layers: dict[int, list[Layer]]  # per portion, bottom to top
    failing: dict[int, int]  # per portion: failing layers thicker than th_min
    odd_failing: set[int]  # portions whose leftover layer fails
    coarse: dict[int, list[bool]]  # per portion: which initial blocks passed


def _refine(portions: list[Portion], probes: Probes, odd_at: dict[int, int],
            only: set[int] | None = None) -> _Refined:
    """Halve failing layers level by level, every portion's layers of a level at once."""
    rows = [(*block, i) for i, p in enumerate(portions) if only is None or i in only
            for block in _blocks(p, odd_at.get(i))]
    bottom = np.array([r[0] for r in rows])
    top = np.array([r[1] for r in rows])
    units = np.array([r[2] for r in rows], dtype=int)
    reason = np.array([r[3] for r in rows], dtype=object)
    odd = np.array([r[4] for r in rows], dtype=bool)
    owner = np.array([r[5] for r in rows], dtype=int)
    fixed = np.array([portions[i].fixed is not None for i in owner], dtype=bool)
    out = _Refined({i: [] for i in set(owner.tolist())}, {i: 0 for i in set(owner.tolist())},
                   set(), {})
    level = 0
    while len(bottom):
        cause = failure_cause(portions, probes, bottom, top, owner)
        failing = cause != ""
        if level == 0:
            for i in out.layers:
                out.coarse[i] = (~failing[owner == i]).tolist()
        split = failing & (units >= 2) & ~fixed
        for k in np.flatnonzero(~split):
            i = int(owner[k])
            b, t, r = float(bottom[k]), float(top[k]), reason[k]
            out.layers[i].append(Layer(b, t, "min" if failing[k] and r != "first" else r))
            if failing[k] and not fixed[k] and t - b > portions[i].limits.th_min + SLACK:
                out.failing[i] += 1
                if odd[k]:
                    out.odd_failing.add(i)
        if not split.any():
            break
        b, t, m, o = bottom[split], top[split], units[split], owner[split]
        unit = np.array([portions[i].limits.th_min for i in o])
        mid = b + (m // 2) * unit
        bottom = np.concatenate([b, mid])
        top = np.concatenate([mid, t])
        units = np.concatenate([m // 2, m - m // 2])
        reason = np.concatenate([cause[split], cause[split]])
        odd = np.concatenate([np.zeros(len(b), dtype=bool), odd[split]])  # the top half keeps it
        owner = np.concatenate([o, o])
        fixed = np.zeros(len(bottom), dtype=bool)
        level += 1
    for layers in out.layers.values():
        layers.sort(key=lambda layer: layer.bottom)
    return out


def failure_cause(portions: list[Portion], probes: Probes, bottom: np.ndarray, top: np.ndarray,
                  owner: np.ndarray) -> np.ndarray:
    """Per layer, why it fails the paper's criteria: "area", "cusp", "region" or "" (passes).

    The global criteria name the cause when they fail; "region" only when a region's tighter
    criteria alone fail the layer.
    """
    n = len(bottom)
    area_bad, cusp_bad, region_bad = (np.zeros(n, dtype=bool) for _ in range(3))
    by_box: dict[object, dict[object, list[int]]] = {}
    for i, p in enumerate(portions):
        for c in p.limits.criteria:
            by_box.setdefault(c.box, {}).setdefault(c, []).append(i)
    for box, by_criteria in by_box.items():
        members = sorted({i for ids in by_criteria.values() for i in ids})
        sel = np.flatnonzero(np.isin(owner, members))
        if not len(sel):
            continue
        probe = probes[box]
        b, t = bottom[sel], top[sel]
        areas = probe.areas(np.concatenate([b + AREA_EPS, t - AREA_EPS]))
        dev = area_deviation(areas[: len(sel)], areas[len(sel):])
        cusp = layer_cusp(probe, b, t)
        for c, ids in by_criteria.items():
            mine = np.isin(owner[sel], ids)
            bad_a = mine & (dev > c.delta * (1 + TOL))
            bad_c = mine & (cusp > c.cusp_max * (1 + TOL))
            if c.region is None:
                area_bad[sel[bad_a]] = True
                cusp_bad[sel[bad_c]] = True
            else:
                region_bad[sel[bad_a | bad_c]] = True
    return np.where(area_bad, "area", np.where(cusp_bad, "cusp",
                                               np.where(region_bad, "region", ""))).astype(object)
