"""The distinct values of an integer array, sorted: what `np.unique(values)` returns.

numpy 2.3+ takes np.unique's plain path through a hash table after asking
`np.ma.is_masked(values)`, and that first question imports numpy.ma (~11 ms of CPU on the
2-core test machine, paid by every `adahost slice`), which nothing in the slicer uses. A sort
and one comparison give the same values for integer arrays, without it, and measured 2-3x
faster than the hash table for 100 to 2 million layer indices (sorted or not). Integers only:
unlike np.unique, NaNs would not be merged.
"""
from __future__ import annotations

import numpy as np


def sorted_distinct(values) -> np.ndarray:
    """The distinct values of an integer array (flattened), in increasing order."""
    ordered = np.sort(np.asarray(values).ravel())
    new = np.empty(len(ordered), dtype=bool)
    new[:1] = True
    np.not_equal(ordered[1:], ordered[:-1], out=new[1:])
    return ordered[new]
