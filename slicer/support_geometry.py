"""Geometry helpers of the support and bridge stages: overlays that survive GEOS's nearly
coincident inputs, arrays of empty regions."""
from __future__ import annotations

import numpy as np
import shapely

from slicer.skins import OVERLAY_GRID

# Support pieces smaller than this many line widths squared print as blobs, not support.
MIN_AREA_WIDTHS2 = 1.0
# Support outlines are simplified coarser (mm); the paths are eroded by as much more, so the
# simplification never eats into the clearance.
AREA_SIMPLIFY_MM = 0.05


def robust_overlay(op, a, b):
    """op(a, b); should GEOS's floating overlay give up on a nearly coincident pair, it is
    redone on a 1 nm grid, which always succeeds (as slicer/skins.py does)."""
    try:
        return op(a, b)
    except shapely.errors.GEOSException:
        if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
            a, b = np.broadcast_arrays(np.asarray(a, dtype=object), np.asarray(b, dtype=object))
            out = np.empty(a.shape, dtype=object)
            for i, (x, y) in enumerate(zip(a, b)):
                out[i] = robust_overlay(op, x, y)
            return out
        return op(a, b, grid_size=OVERLAY_GRID)


def difference(a, b):
    return robust_overlay(shapely.difference, a, b)


def intersection(a, b):
    return robust_overlay(shapely.intersection, a, b)


def union(a, b):
    return robust_overlay(shapely.union, a, b)


def empty_regions(n: int) -> np.ndarray:
    """n empty geometries, each its own object: the region stages prepare arrays of
    geometries from two threads (slicer.workers), and one object at many places would be
    prepared by both at once."""
    return shapely.from_wkt(np.full(n, "MULTIPOLYGON EMPTY", dtype=object))
