"""Limits the printer sets (temperatures, build volume) and the `--set` conveniences: a typo's
nearest key, percentages for densities."""
from __future__ import annotations

import numpy as np
import pytest

from host.config import ConfigError, apply_overrides, load_preset, load_printer
from slicer import moves as mv
from slicer.errors import SliceError
from slicer.limits import check_inside_build_volume, check_temperatures
from slicer.settings import SliceSettings


def test_a_mistyped_key_suggests_the_nearest_one():
    with pytest.raises(ConfigError, match=r"infil_density: unknown key \(did you mean "
                                          r"infill_density\?\)"):
        apply_overrides(load_preset(), ["infil_density=0.2"])
    with pytest.raises(ConfigError) as err:
        apply_overrides(load_preset(), ["zzzz=1"])
    assert "did you mean" not in str(err.value) and "unknown key" in str(err.value)


def test_densities_accept_percentages():
    assert apply_overrides(load_preset(), ["infill_density=20%"]).infill_density == \
        pytest.approx(0.2)
    assert SliceSettings(infill_density="15%").infill_density == pytest.approx(0.15)
    assert apply_overrides(load_preset(), ["fan_percent=50%"]).fan_percent == 50
    with pytest.raises(ConfigError, match="infill_density"):
        apply_overrides(load_preset(), ["infill_density=120%"])


def test_first_layer_above_three_quarters_of_the_nozzle_is_one_line():
    assert apply_overrides(load_preset(), ["first_layer_height=0.3"]).first_layer == 0.3
    with pytest.raises(ConfigError) as err:
        apply_overrides(load_preset(), ["first_layer_height=0.31"])
    assert str(err.value) == ("settings: first_layer_height 0.31 mm is above 75% of the 0.4 mm "
                              "nozzle (0.3 mm)")


@pytest.mark.parametrize("key, value, limit", [
    ("hotend_temp", 270, "hotend_max_temp 260 C"),
    ("first_layer_hotend_temp", 265, "hotend_max_temp 260 C"),
    ("bed_temp", 111, "bed_max_temp 110 C"),
    ("first_layer_bed_temp", 120, "bed_max_temp 110 C")])
def test_temperatures_above_the_profile_are_refused(key, value, limit):
    machine = load_printer("generic_marlin").machine
    check_temperatures(SliceSettings(), machine)  # the defaults are fine
    with pytest.raises(SliceError) as err:
        check_temperatures(SliceSettings(**{key: value}), machine)
    assert str(err.value) == f"{key} {value} C is above the printer's {limit}"


def test_a_move_past_the_bed_names_the_value_and_the_limit():
    machine = load_printer("generic_marlin").machine
    moves = mv.empty(2)
    moves["x"], moves["y"], moves["z"] = [10, 221.5], [10, 10], [0.2, 0.2]
    with pytest.raises(SliceError, match=r"x = 221.50 mm, past the build volume's 220 mm"):
        check_inside_build_volume(moves, machine, "p")
    moves["x"] = [10, 20]
    moves["z"] = [-0.5, 0.2]
    with pytest.raises(SliceError, match=r"z = -0.50 mm, below the build volume's 0 mm"):
        check_inside_build_volume(moves, machine, "p")
    moves["z"] = np.array([0.2, 0.4])
    check_inside_build_volume(moves, machine, "p")
