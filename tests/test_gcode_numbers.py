"""The G-code text's number fields, two digits per division: each equals the plain Python
spelling of the number (sign, no leading zeros, trailing zeros and a bare point dropped)."""
from __future__ import annotations

import numpy as np
import pytest

from slicer.gcode import _PAD, _number_block


def _spelled(q: int, decimals: int, letter: str) -> str:
    whole, frac = divmod(abs(q), 10 ** decimals)
    fraction = f"{frac:0{decimals}d}".rstrip("0")
    return f" {letter}{'-' if q < 0 else ''}{whole}{'.' + fraction if fraction else ''}"


@pytest.mark.parametrize("decimals", [1, 3, 5])
@pytest.mark.parametrize("scale", [9, 10 ** 3, 10 ** 7, 10 ** 10])
def test_number_fields_spell_each_value(decimals, scale):
    rng = np.random.default_rng(scale + decimals)
    q = rng.integers(-scale, scale, size=600)
    q[:40] = q[:40] // 10 ** decimals * 10 ** decimals  # whole numbers
    q[40:45] = 0
    q[45:50] = -(10 ** np.arange(5))
    block = _number_block(q, decimals, "E")
    got = [bytes(row[row != _PAD]).decode("ascii") for row in block]
    assert got == [_spelled(int(v), decimals, "E") for v in q]
