"""The paper's cost model against its Tables 5 and 8."""
from __future__ import annotations

import pytest

from slicer import moves as M
from slicer.report.cost import filament_from_length, filament_used, machine_cost_per_hour, part_cost
from slicer.settings import SliceSettings


def hms(h: int, m: int, s: int = 0) -> float:
    return h * 3600 + m * 60 + s


# part: (equipment cost, printing time from Table 5, filament g from Table 5,
#        Table 8's Cr, Cm, Cp)
TABLE_8 = {
    "A1": (6795, hms(2, 22, 20), 22.11, 1.726, 2.182, 3.908),
    "A2": (6795, hms(2, 29, 53), 18.54, 1.448, 2.297, 3.745),
    "B1": (6804, hms(3, 20), 78.9, 6.161, 3.069, 9.230),
    "B2": (6804, hms(5, 54), 81.2, 6.340, 5.433, 11.773),
}


def test_machine_cost_per_hour_is_table_8s():
    assert round(machine_cost_per_hour(6795, 2400), 3) == 0.920
    assert round(machine_cost_per_hour(6804, 2400), 3) == 0.921


def test_defaults_are_the_papers_inputs():
    s = SliceSettings()
    assert (s.equipment_cost, s.yearly_hours, s.filament_cost_per_kg) == (6795.0, 2400.0, 78.08)
    assert (s.labour_cost_per_hour, s.setup_minutes) == (0.363, 14.52)


@pytest.mark.parametrize("part", sorted(TABLE_8))
def test_table_8_costs_from_table_5_times_and_weights(part):
    equipment, seconds, grams, cr, cm, cp = TABLE_8[part]
    cost = part_cost(seconds, grams, SliceSettings(equipment_cost=equipment))
    assert round(cost.material, 3) == pytest.approx(cr, abs=1e-3)
    # Table 8's Cm run 0.03-0.07 % below Cmh x time (B2: 5.9 h x 0.92138 = 5.436, printed
    # 5.433), as if computed from slightly different times; 0.1 % separates that from a wrong
    # formula (Ce/5 alone would be 38 % off).
    assert cost.machine == pytest.approx(cm, rel=1e-3)
    assert cost.printing == pytest.approx(cp, rel=1e-3)
    assert cost.printing == pytest.approx(cost.material + cost.machine)


def test_labour_is_rate_times_setup_time_and_total_adds_it():
    cost = part_cost(hms(2, 22, 20), 22.11, SliceSettings())
    assert cost.labour == pytest.approx(0.363 * 14.52 / 60)
    assert cost.total == pytest.approx(cost.printing + cost.labour)
    # The paper's Ct - Cp is 0.363 (one hour of labour) for A2, B1, B2 and its A1 Ct repeats
    # B1's 9.593: we follow the stated formula, so A1's Ct is 3.996, not Table 8's figure.
    assert cost.total == pytest.approx(3.996, abs=2e-3)
    assert cost.total != pytest.approx(9.593, abs=0.1)


def test_adaptive_a2_is_cheaper_to_print_than_a1_by_the_papers_four_percent():
    a1 = part_cost(hms(2, 22, 20), 22.11, SliceSettings())
    a2 = part_cost(hms(2, 29, 53), 18.54, SliceSettings())
    assert 1 - a2.printing / a1.printing == pytest.approx(0.043, abs=2e-3)


def test_filament_grams_from_length_diameter_density():
    f = filament_from_length(1000.0, 1.75, 1.24)  # one metre of 1.75 mm PLA
    assert f.volume_cm3 == pytest.approx(2.405, abs=1e-3)
    assert f.grams == pytest.approx(2.982, abs=1e-3)


def test_filament_used_ignores_retract_and_unretract():
    arr = M.empty(5)
    arr["x"] = [0, 10, 10, 20, 20]
    arr["e"] = [0, 2, 1, 1, 2]  # extrude 2, retract 1, travel, unretract 1
    f = filament_used(arr, 1.75, 1.24)
    assert f.length_mm == pytest.approx(2.0)
