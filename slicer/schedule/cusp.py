"""The cusp-height (slope) strategy, and the combination of it with the paper's method.

As PrusaSlicer's SlicingAdaptive and Cura's adaptive layers do: a layer's thickness is the
largest whose classic cusp height (thickness x |n_z|) stays under the allowed `max_cusp`, for the
steepest facet it may cross: t = max_cusp / max|n_z|, clamped to [Th_min, Th_max]. Walking up
from each portion's bottom, the slope is looked up over (z, z + Th_max) (PrusaSlicer's
look-ahead), so the thickness found is safe for the whole layer it makes; one step per layer,
a range-maximum query each (slicer.schedule.probe.SlopeProfile).

Ends of portions: the last layer must end on the portion's top (a feature). When one more step
would leave less than Th_min, the rest r is made one layer if r fits the allowed thickness, two
equal layers if r allows two of at least Th_min, else one layer of r (< 2 Th_min; reason
"feature": the feature spacing, not the slope, set it).

"combined": the walk also never makes a layer thicker than the paper's schedule at that height
(the thinnest paper layer the candidate overlaps), so each layer is the thinner of both and its
reason is the one that limited it (the paper layer's reason, or "cusp").
"""
from __future__ import annotations

from bisect import bisect_left, bisect_right

import numpy as np

from slicer.schedule.adaptive import SLACK, SLOPE_EPS, TOL, Portion
from slicer.schedule.probe import Probes
from slicer.layers import Layer


def allowed_thickness(portion: Portion, probes: Probes, z: float) -> tuple[float, str]:
    """The cusp strategy's thickness for a layer starting at z, and why."""
    lim = portion.limits
    window_top = min(z + lim.th_max, portion.hi)
    t_global, t_region = np.inf, np.inf
    for c in lim.criteria:
        slope = probes[c.box].one_max_slope(z + SLOPE_EPS, window_top - SLOPE_EPS)
        t = c.max_cusp / slope if slope > 0 else np.inf
        if c.region is None:
            t_global = min(t_global, t)
        else:
            t_region = min(t_region, t)
    want = min(t_global, t_region)
    t = min(max(want, lim.th_min), lim.th_max)  # np.clip's floats, without its overhead
    if want < lim.th_min * (1 - TOL):
        return t, "min"
    if t_region < t_global and t_region < lim.th_max:
        return t, "region"
    if t_global < lim.th_max * (1 - TOL):
        return t, "cusp"
    return t, "region" if lim.narrowed_max else "uniform"


class _Cap:
    """The paper's schedule as a ceiling: the thinnest paper layer over an interval (plain
    Python lists: one lookup per layer of the walk)."""

    def __init__(self, layers: list[Layer]):
        self.bottom = [layer.bottom for layer in layers]
        self.top = [layer.top for layer in layers]
        self.thick = [layer.top - layer.bottom for layer in layers]
        self.reason = [layer.reason for layer in layers]

    def over(self, lo: float, hi: float) -> tuple[float, str]:
        i0 = bisect_right(self.top, lo + SLOPE_EPS)
        i1 = bisect_left(self.bottom, hi - SLOPE_EPS)
        if i1 <= i0:
            return np.inf, ""
        k = min(range(i0, i1), key=self.thick.__getitem__)  # the first thinnest, as argmin
        return self.thick[k], self.reason[k]


def cusp_layers(portions: list[Portion], probes: Probes,
                cap: list[Layer] | None = None) -> list[Layer]:
    """The cusp strategy's schedule over the portions; with `cap`, the combined one."""
    ceiling = _Cap(cap) if cap else None
    out: list[Layer] = []
    for p in portions:
        if p.fixed:
            out.append(Layer(p.lo, p.hi, p.fixed))
            continue
        th_min = p.limits.th_min
        z = p.lo
        while p.hi - z > 1e-9:
            t, why = allowed_thickness(p, probes, z)
            if ceiling is not None:
                t_cap, cap_why = ceiling.over(z, z + t)
                if t_cap < t * (1 - TOL):
                    t, why = max(t_cap, th_min), cap_why
            rest = p.hi - z
            if z + t <= p.hi - th_min * (1 - TOL):
                out.append(Layer(z, z + t, why))
                z += t
                continue
            if rest <= t * (1 + TOL):
                out.append(Layer(z, p.hi, why if rest >= t * (1 - TOL) else "feature"))
            elif rest >= 2 * th_min - SLACK:
                mid = z + 0.5 * rest
                out += [Layer(z, mid, "feature"), Layer(mid, p.hi, "feature")]
            else:
                out.append(Layer(z, p.hi, "feature"))
            break
    return out
