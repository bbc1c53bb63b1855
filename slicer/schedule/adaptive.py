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
all layers of one halving level in a single vectorised section_areas call (a half's outer
section is its parent's and is not cut again). A layer that fails and cannot be halved without
going under Th_min stays, with reason "min". A cusp check that cannot bind (C_max at or above
the thickest layer) does not look at the facets at all.

Halving lands exactly on Th_min only when thicknesses are whole multiples of it, so each portion
is tiled on a grid of Th_min units: blocks of M = floor(Th_max / Th_min) units, halved as
floor(m/2) + ceil(m/2) units (exact halves for the paper's 0.2 -> 0.1 -> 0.05). A portion's
length is rarely a whole number of units; the leftover (< Th_min) joins one block of the
portion, the one layer per portion whose thickness is set by the feature spacing (reason
"feature"). It goes on top; where that block fails at its first evaluation, variants of the
portion with the leftover at the bottom or beside blocks that passed are refined in the same
passes, and the tiling with fewer failing layers (then fewer layers) is kept.
Every layer stays within [Th_min, Th_max], to 1 µm (SLACK: STL coordinates are float32, so a
length that should be a whole number of units may miss it by a fraction of a µm).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from slicer.distinct import sorted_distinct
from slicer.schedule.probe import Probes
from slicer.layers import Layer
from slicer.schedule.tolerance import Limits

AREA_EPS = 1e-4  # mm inside a layer where its bottom and top sections are taken
SLOPE_EPS = 1e-6  # mm: facets touching a layer's boundary only do not cross it
TOL = 1e-9  # relative slack in comparisons, so float noise never flips a verdict
# A part 52.8 mm tall in a float32 STL is 52.79999924 mm: lengths within SLACK of a whole number
# of Th_min units count as that number, so a layer may be up to 1 µm under Th_min.
SLACK = 1e-3 * 1e-3


class Portion(NamedTuple):  # a NamedTuple, not a frozen dataclass: see tolerance.Criteria
    """A stretch of Z between two boundaries that must be on layer boundaries."""

    lo: float
    hi: float
    limits: Limits
    fixed: str | None = None  # "first": one layer, never split


def area_deviation(s_lo: np.ndarray, s_hi: np.ndarray) -> np.ndarray:
    """Eq. 2, |S_i - S_i+1| / S_i+1, guarded where S_i+1 is (numerically) zero."""
    s_lo, s_hi = np.asarray(s_lo, dtype=float), np.asarray(s_hi, dtype=float)
    tiny = 1e-12 * max(1.0, float(np.max(np.abs(np.concatenate((s_lo, s_hi, [0.0]))))))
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

    Halving runs level by level, all layers of a level in one evaluation. Where a portion's
    leftover block fails at its initial thickness, variants of the portion with the leftover
    moved beside blocks that passed (or to the bottom) join the next levels, and at the end the
    better tiling of each portion is kept (fewer failing layers thicker than Th_min, then fewer
    layers).
    """
    work = list(portions)  # the real portions, then the variants
    variant_of: dict[int, int] = {}
    layers: dict[int, list[Layer]] = {i: [] for i in range(len(portions))}
    failing = dict.fromkeys(range(len(portions)), 0)
    c = _Candidates.of([(*block, i) for i, p in enumerate(portions) for block in _blocks(p)])
    initial = np.ones(len(c.bottom), dtype=bool)
    while len(c.bottom):
        cause = failure_cause(work, probes, c.bottom, c.top, c.owner)
        fails = cause != ""
        rows = []
        for i in sorted_distinct(c.owner[initial & c.odd & fails]):
            mine = initial & (c.owner == i)
            n_full = int(np.sum(c.reason[mine] != "feature"))
            passed = np.flatnonzero(~fails[mine])
            for spot in dict.fromkeys([0, *passed[:1], *passed[-1:]]):
                if spot < n_full:
                    v = len(work)
                    work.append(portions[i])
                    variant_of[v], layers[v], failing[v] = int(i), [], 0
                    rows += [(*block, v) for block in _blocks(portions[i], int(spot))]
        split = fails & (c.units >= 2) & ~c.fixed
        done = ~split  # the layers kept at this level, read as Python lists (per-element
        # numpy indexing was most of this loop's time)
        for i, b, t, r, bad, fixed in zip(c.owner[done].tolist(), c.bottom[done].tolist(),
                                          c.top[done].tolist(), c.reason[done].tolist(),
                                          fails[done].tolist(), c.fixed[done].tolist()):
            layers[i].append(Layer(b, t, "min" if bad and r != "first" else r))
            if bad and not fixed and t - b > work[i].limits.th_min + SLACK:
                failing[i] += 1
        c = c.halved(split, cause, work)
        initial = np.zeros(len(c.bottom), dtype=bool)
        if rows:
            c = c.joined(_Candidates.of(rows))
            initial = np.concatenate((initial, np.zeros(len(rows), dtype=bool)))
    for v, i in variant_of.items():
        if (failing[v], len(layers[v])) < (failing[i], len(layers[i])):
            layers[i], failing[i] = layers[v], failing[v]
    return sorted((layer for i in range(len(portions)) for layer in layers[i]),
                  key=lambda layer: layer.bottom)


class _Candidates:
    """The layers of one halving level, as parallel arrays."""

    __slots__ = ("bottom", "top", "units", "reason", "odd", "owner", "fixed")

    def __init__(self, bottom: np.ndarray, top: np.ndarray, units: np.ndarray,
                 reason: np.ndarray, odd: np.ndarray, owner: np.ndarray, fixed: np.ndarray):
        self.bottom, self.top = bottom, top
        self.units = units  # whole Th_min units in the layer (the leftover not counted)
        self.reason = reason
        self.odd = odd  # holds its portion's leftover
        self.owner = owner  # index of its portion
        self.fixed = fixed  # never split (the first layer)

    @classmethod
    def of(cls, rows) -> "_Candidates":
        fixed = np.array([r[3] == "first" for r in rows], dtype=bool)
        return cls(np.array([r[0] for r in rows], dtype=float),
                   np.array([r[1] for r in rows], dtype=float),
                   np.array([r[2] for r in rows], dtype=int),
                   np.array([r[3] for r in rows], dtype=object),
                   np.array([r[4] for r in rows], dtype=bool),
                   np.array([r[5] for r in rows], dtype=int), fixed)

    def halved(self, split: np.ndarray, cause: np.ndarray, work: list[Portion]) -> "_Candidates":
        """Both halves of every split layer; each half's reason is why its parent split."""
        b, t, m, o = self.bottom[split], self.top[split], self.units[split], self.owner[split]
        unit = np.array([work[i].limits.th_min for i in o], dtype=float)
        mid = b + (m // 2) * unit
        why = cause[split]
        cat = np.concatenate  # not np.r_: ~30 us a call, 30 calls a schedule
        return _Candidates(cat((b, mid)), cat((mid, t)), cat((m // 2, m - m // 2)),
                           cat((why, why)).astype(object),
                           cat((np.zeros(len(b), dtype=bool), self.odd[split])),  # top half
                           cat((o, o)), np.zeros(2 * len(b), dtype=bool))

    def joined(self, other: "_Candidates") -> "_Candidates":
        return _Candidates(*(np.concatenate([getattr(self, f), getattr(other, f)])
                             for f in ("bottom", "top", "units", "reason", "odd", "owner",
                                       "fixed")))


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
    everyone = np.arange(n)
    for box, by_criteria in by_box.items():
        members = sorted({i for ids in by_criteria.values() for i in ids})
        # every portion has the global criteria: with no region, no isin is needed
        sel = everyone if len(members) == len(portions) else np.flatnonzero(
            np.isin(owner, members))
        if not len(sel):
            continue
        probe = probes[box]
        b, t = bottom[sel], top[sel]
        areas = probe.areas(np.concatenate([b + AREA_EPS, t - AREA_EPS]))
        dev = area_deviation(areas[: len(sel)], areas[len(sel):])
        # cusp <= thickness, so a C_max at or above every thickness cannot fail a layer (the
        # paper's default range): then the facet slopes are not even looked at. With the same
        # slack as the verdict: a Th_max layer is Th_max plus float noise
        if any(c.cusp_max * (1 + TOL) < float((t - b).max()) for c in by_criteria):
            cusp = layer_cusp(probe, b, t)
        else:
            cusp = np.zeros(len(sel))
        for c, ids in by_criteria.items():
            mine = True if len(ids) == len(members) else np.isin(owner[sel], ids)
            bad_a = mine & (dev > c.delta * (1 + TOL))
            bad_c = mine & (cusp > c.cusp_max * (1 + TOL))
            if c.region is None:
                area_bad[sel[bad_a]] = True
                cusp_bad[sel[bad_c]] = True
            else:
                region_bad[sel[bad_a | bad_c]] = True
    return np.where(area_bad, "area", np.where(cusp_bad, "cusp",
                                               np.where(region_bad, "region", ""))).astype(object)
